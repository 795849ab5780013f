# multinav parameters of one run; `profile` names the scale profile last applied (profiles/, README).
# At the repository root: the committed run. `make repro` applies a profile in runs/PROFILE/ instead.
# Every block is validated by src/multinav/params/: unknown keys and bad values are errors.

profile: medium   # the scale profile last applied (`multinav profile NAME`, see profiles/)

world:            # vehicle dynamics and footprint, shared by every stage
  dt: 0.2
  velocity_decay: 0.99
  pedal_gain: 1.0
  wheelbase: 2.0
  pedal_max: 1.0
  steer_max: 0.8
  vehicle_length: 2.5
  vehicle_width: 1.0

sample:
  seed: 0
  collision_mode: true
  layout:         # the samplers' geometry (ORIGINAL_IMPLEMENTATION.md section 4)
    start_half_width: 15.0      # collision sampler: starts ~ U([-w, w]^2)
    target_reach: 20.0          # ... targets up to this far past the starts' centre
    target_lateral_sigma: 3.0
    scene_shift: 10.0           # the whole scene shifted by U([-s, s]^2)
    normal_half_width: 25.0     # independent sampler: starts and targets ~ U([-w, w]^2)
    min_separation: 5.0         # between starts, and between targets (m)
    obstacle_clearance: 5.0     # obstacle edge to every start and target (m)
    obstacle_radius: {low: 1.0, high: 3.0}
    obstacle_lateral: 7.0       # beside the start-target route
    obstacle_longitudinal_margin: 7.0
    widen_every: 100            # rejection rounds per metre of widening
    widen_step: 3.0
    obstacle_widening: batch    # batch (the original's shared counter) | scenario
    widening_batch: 4000
    repair_after: 100           # failed rounds before only the offending vehicles are redrawn; null: pure rejection
  train:          # paper: the 11 combinations of Table IV (20,961 trajectories)
    v1_o0: 1000
    v1_o1: 1200
    v1_o2: 1800
    v1_o3: 2699
    v1_o4: 3289
    v2_o0: 2000
    v2_o1: 600
    v2_o2: 1199
    v2_o3: 1794
    v2_o4: 2380
    v3_o0: 3000
  test:           # paper: 25 combinations x 4000 scenarios
    v1_o0: 500
    v1_o1: 500
    v1_o2: 500
    v1_o3: 500
    v1_o4: 500
    v2_o0: 500
    v2_o1: 500
    v2_o2: 500
    v2_o3: 500
    v2_o4: 500
    v3_o0: 500
    v3_o1: 500
    v3_o2: 500
    v3_o3: 500
    v3_o4: 500
    v4_o0: 500
    v4_o1: 500
    v4_o2: 500
    v4_o3: 500
    v5_o0: 500
    v5_o1: 500
    v5_o2: 500
    v6_o0: 500
    v6_o1: 500
    v6_o2: 500

expert:
  horizon: 20
  solver: policy
  policy: original    # solver policy: no MPC; this controller's own controls label its run (original | a checkpoint)
  smoothness_form: linear
  pair_counting: ordered
  control_lower: null   # the control box; null: the world's [-pedal_max, -steer_max] .. [pedal_max, steer_max]
  control_upper: null
  scope: scene    # scene: one problem over every plan (the original); local: each vehicle's own (crowds)
  local:          # scope local: pair terms with the vehicles it can meet (radius null) or within radius m now;
    radius: null  # passes per step; gauss_seidel (J never rises) or jacobi
    sweeps: 2
    update: gauss_seidel
    group: 1      # after each pass, vehicles engaged in pair terms (up to this many) solved as one block
  tol: 1.0e-5     # SLSQP's (slsqp_fd, slsqp, legacy, best): ftol and iteration limit
  maxiter: 100
  ipopt:          # IPOPT's (ipopt, best): tol, iteration limit, initial barrier
    tol: 1.0e-6
    max_iter: 500
    mu_init: 0.1
  weights:
    distance: 1.0
    heading: 0.5
    obstacle: 200.0
    obstacle_margin: 3.0
    vehicle: 200.0
    vehicle_margin: 5.0
    smoothness: 0.1

label:
  seed: 0
  steps: 120      # paper: 120
  n_jobs: -1
  backend: joblib
  trajectories_per_shard: 32
  keep_every: 1             # keep every k-th state of a run as a sample (1: all, the original)
  max_failure_share: 0.05   # a shard with more failed solves stops the stage, unwritten
  scheduler_address: null   # the Dask scheduler, for backend dask
  stop_window: 10           # a run stops once every vehicle moved < stop_tolerance m over this many states
  stop_tolerance: 0.05
  position_tolerance: 1.0   # a run succeeds within this many m and rad of every target
  angle_tolerance: 0.2
  noise:
    enabled: true
    sigma: [0.25, 0.25, 0.17453292519943295, 0.25]
    noise_free_steps: 10
    base_offsets: [1.0, 1.001]

train:            # imitation training, one run per architecture (train@{arch})
  seed: 0
  max_epochs: 28  # paper: 500
  batch_size: 1024 # samples per step (paper code: 4096)
  lr: 0.01
  weight_decay: 1.0e-6
  lr_factor: 0.2
  lr_patience: 10 # paper: 15
  min_lr: 1.0e-8
  early_stop: 15  # paper: 50
  obstacle_weight: 0.1
  val_fraction: 0.2
  split: step         # trajectory (no leakage) | step (the original's leaky split)
  device: auto        # auto | cpu | cuda
  data_fraction: 1.0  # share of training trajectories kept (learning curves; the schedule scales by 1/f)
  proximity_weight: 0.0   # deviation, off: extra loss weight while another vehicle is within proximity_radius m
  proximity_radius: 10.0
  augment: false      # deviation, off: random rigid motion of every training scene
  teacher: expert     # expert (the labels) | original (the distillation test: the released checkpoint's controls)
  snapshot_every: 4   # keep every k-th epoch's weights in snapshots/ (the curve stage evaluates them); 0: none
  init: null          # fine-tuning: start from these weights (original | a checkpoint of the same model); null: from scratch

architectures:    # per-architecture overrides of `model`, e.g. gain: {hidden: 64}; each retrains only its own
                  # {} everywhere: the paper's models as published; the edge-geometry variant (a deviation)
                  # sets {edge_geometry: true} on agnn, transformer, agnn_no_concat, agnn_no_unet
  agnn: {}
  gain: {}
  transformer: {}
  edgeconv: {}
  mlp: {}
  agnn_no_concat: {}
  agnn_no_unet: {}

model:            # graph controllers; `original` (the released checkpoint) keeps its own shape
  hidden: 80      # node width d (blocks widen to 2d)
  blocks: 2       # residual blocks of two graph layers (paper: L = 4 layers)
  latent: null    # U-Attention latent width K; null = layer output width (the checkpoint)
  norm: batch     # batch (faithful) | layer | none
  radius: null    # distance gate in m; null = the paper's dense graph
  edge_geometry: false  # deviation, off: pair geometry on every edge (U-Attention and TransformerConv only)

mine:             # collision mining (mine@{arch}); a deviation, off: the paper trains on the expert's runs only
  enabled: false  # true: train@{arch} also trains on the samples mine@{arch} found, for the architectures below
  architectures: [agnn]
  rounds: 1                     # round r mines with the model of the labels + rounds 1..r-1
  scenarios_per_combination: 300   # fresh scenarios per training combination and round (split `mine`)
  steps_before_contact: 10      # a new start is the scene this many steps before the first contact
  expert_steps: 40              # the expert's noise-free run from each new start
  combinations: null            # which v{N}_o{M} to mine (null: the training ones); crowds: [v10_o0, v20_o0]
  arena: null                   # null: the training layout; fixed / growing: that scale arena (and its step budget)
  expert:                       # overrides of `expert` for the mined labels (null: as `expert`)
    solver: null                # crowds: slsqp
    scope: null                 # crowds: local
    local: null
  n_jobs: -1

evaluate:         # closed-loop rollouts on data/scenarios/test.parquet (paper: 25 x 4000)
  max_steps: 200
  stop_window: 10           # an episode ends once every vehicle was still over 10 states
  stop_tolerance: 0.05      # still: path < 0.05 m and summed |d psi| < 0.1 rad over the window
  position_tolerance: 1.25  # success: final state within 1.25 m ...
  angle_tolerance: 0.2      # ... and 0.2 rad of the target, never in collision
  batch_size: 2048          # scenes stepped together
  combinations: null        # v{N}_o{M} keys; null = every combination in the test file
  scenarios_per_combination: 200   # first K of each; null = all (sample.test sets the count)
  step_efficiency: false    # also run each model without vehicle-vehicle edges
  chunk_scenes: 32          # scenes per policy call (same controls; small graphs stay in cache); null = whole batch
  n_jobs: -1                # worker processes for batches (joblib; -1 = every CPU); same results, same order

runtime:          # per-step wall time of the expert and every model (batch 1)
  scenarios_per_combination: 10
  steps: 30
  warmup: 5
  expert_max_vehicles: 3
  threads: 1

report:           # which test episodes the figures show
  figure_combination: v6_o2
  figure_index: 0
  attention_combination: v3_o2
  attention_index: 0
  shift_scenarios: 100  # scenes per combination the study rolls each student of the released checkpoint out on
  gif_every: 2

scale:            # beyond the paper: 8 to 50 vehicles (sample_scale, scale@{arch}); multinav.evaluation.scale_grid
  controllers: [original]   # which scale@{arch} evaluate; the others write {} (the edge-geometry A-GNN: reports/variants)
  scenarios_per_combination: 200
  fixed:          # a 50 m start square at every count, no scene shift
    start_half_width: 25.0
    target_reach: 20.0
    grows_from: null
    combinations: [v8_o0, v10_o0, v12_o0, v15_o0, v20_o0]
  growing:        # both lengths x sqrt(N / 6): the density of the 6-vehicle test layouts
    start_half_width: 15.0
    target_reach: 20.0
    grows_from: 6
    combinations: [v10_o0, v20_o0, v50_o0, v50_o25]
  radius: null    # a distance gate (m) for every model's graph here; null: each model's own (the released one: dense)
  safety_filter:  # beyond the paper: each controller again with a run-time safety filter (the policy alone is kept)
    enabled: false
    horizon: 5      # steps each vehicle's held control is looked ahead
    margin: 0.0     # m of predicted clearance below which a vehicle's control is replaced
    passes: 5       # rounds of checks, each against the others' controls of the round before
    max_speed: null # m/s: each pedal clipped so the next speed stays within it (null: no cap)
    goal_horizon: null  # m: the policy behind the filter sees each target at most this far ahead
