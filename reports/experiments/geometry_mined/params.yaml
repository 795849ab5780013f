# multinav parameters: the embedded default profile (whole pipeline in minutes on 2 cores).
# Profiles with the paper's numbers live in profiles/; see the README.
# Every block is validated by src/multinav/config.py: unknown keys and bad values are errors.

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
  train:          # paper: the 11 combinations of Table IV (20,961 trajectories)
    - {vehicles: 1, obstacles: 0, scenarios: 100}
    - {vehicles: 1, obstacles: 1, scenarios: 120}
    - {vehicles: 1, obstacles: 2, scenarios: 180}
    - {vehicles: 1, obstacles: 3, scenarios: 270}
    - {vehicles: 1, obstacles: 4, scenarios: 329}
    - {vehicles: 2, obstacles: 0, scenarios: 200}
    - {vehicles: 2, obstacles: 1, scenarios: 60}
    - {vehicles: 2, obstacles: 2, scenarios: 120}
    - {vehicles: 2, obstacles: 3, scenarios: 179}
    - {vehicles: 2, obstacles: 4, scenarios: 238}
    - {vehicles: 3, obstacles: 0, scenarios: 300}
  test:           # paper: 25 combinations x 4000 scenarios
    - {vehicles: 1, obstacles: 0, scenarios: 500}
    - {vehicles: 1, obstacles: 1, scenarios: 500}
    - {vehicles: 1, obstacles: 2, scenarios: 500}
    - {vehicles: 1, obstacles: 3, scenarios: 500}
    - {vehicles: 1, obstacles: 4, scenarios: 500}
    - {vehicles: 2, obstacles: 0, scenarios: 500}
    - {vehicles: 2, obstacles: 1, scenarios: 500}
    - {vehicles: 2, obstacles: 2, scenarios: 500}
    - {vehicles: 2, obstacles: 3, scenarios: 500}
    - {vehicles: 2, obstacles: 4, scenarios: 500}
    - {vehicles: 3, obstacles: 0, scenarios: 500}
    - {vehicles: 3, obstacles: 1, scenarios: 500}
    - {vehicles: 3, obstacles: 2, scenarios: 500}
    - {vehicles: 3, obstacles: 3, scenarios: 500}
    - {vehicles: 3, obstacles: 4, scenarios: 500}
    - {vehicles: 4, obstacles: 0, scenarios: 500}
    - {vehicles: 4, obstacles: 1, scenarios: 500}
    - {vehicles: 4, obstacles: 2, scenarios: 500}
    - {vehicles: 4, obstacles: 3, scenarios: 500}
    - {vehicles: 5, obstacles: 0, scenarios: 500}
    - {vehicles: 5, obstacles: 1, scenarios: 500}
    - {vehicles: 5, obstacles: 2, scenarios: 500}
    - {vehicles: 6, obstacles: 0, scenarios: 500}
    - {vehicles: 6, obstacles: 1, scenarios: 500}
    - {vehicles: 6, obstacles: 2, scenarios: 500}

expert:
  horizon: 20
  solver: ipopt
  smoothness_form: linear
  pair_counting: ordered
  tol: 1.0e-5
  maxiter: 100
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
  noise:
    enabled: true
    sigma: [0.25, 0.25, 0.17453292519943295, 0.25]
    noise_free_steps: 10
    base_offsets: [1.0, 1.001]

train:            # imitation training, one run per architecture (train@{arch})
  seed: 0
  max_epochs: 10  # paper: 500
  batch_size: 1024 # samples per step (paper code: 4096)
  lr: 0.01
  weight_decay: 1.0e-6
  lr_factor: 0.2
  lr_patience: 3  # paper: 15
  min_lr: 1.0e-8
  early_stop: 6   # paper: 50
  obstacle_weight: 0.1
  val_fraction: 0.2
  split: trajectory   # trajectory (no leakage) | step (the original's leaky split)
  device: auto        # auto | cpu | cuda

architectures:    # per-architecture overrides of `model`, e.g. gain: {hidden: 64}; each retrains only its own
  agnn: {edge_geometry: true}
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

evaluate:         # closed-loop rollouts on data/scenarios/test.parquet (paper: 25 x 4000)
  max_steps: 200
  stop_window: 10           # an episode ends once every vehicle was still over 10 states
  stop_tolerance: 0.05      # still: path < 0.05 m and summed |d psi| < 0.1 rad over the window
  position_tolerance: 1.25  # success: final state within 1.25 m ...
  angle_tolerance: 0.2      # ... and 0.2 rad of the target, never in collision
  batch_size: 2048          # scenes stepped together
  combinations: null        # v{N}_o{M} keys; null = every combination in the test file
  scenarios_per_combination: null   # first K of each; null = all (sample.test sets the count)
  step_efficiency: true     # also run each model without vehicle-vehicle edges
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
  gif_every: 2
