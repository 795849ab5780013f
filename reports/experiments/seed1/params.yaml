profile: medium
world:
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
  train:
  - vehicles: 1
    obstacles: 0
    scenarios: 100
  - vehicles: 1
    obstacles: 1
    scenarios: 120
  - vehicles: 1
    obstacles: 2
    scenarios: 180
  - vehicles: 1
    obstacles: 3
    scenarios: 270
  - vehicles: 1
    obstacles: 4
    scenarios: 329
  - vehicles: 2
    obstacles: 0
    scenarios: 200
  - vehicles: 2
    obstacles: 1
    scenarios: 60
  - vehicles: 2
    obstacles: 2
    scenarios: 120
  - vehicles: 2
    obstacles: 3
    scenarios: 179
  - vehicles: 2
    obstacles: 4
    scenarios: 238
  - vehicles: 3
    obstacles: 0
    scenarios: 300
  test:
  - vehicles: 1
    obstacles: 0
    scenarios: 500
  - vehicles: 1
    obstacles: 1
    scenarios: 500
  - vehicles: 1
    obstacles: 2
    scenarios: 500
  - vehicles: 1
    obstacles: 3
    scenarios: 500
  - vehicles: 1
    obstacles: 4
    scenarios: 500
  - vehicles: 2
    obstacles: 0
    scenarios: 500
  - vehicles: 2
    obstacles: 1
    scenarios: 500
  - vehicles: 2
    obstacles: 2
    scenarios: 500
  - vehicles: 2
    obstacles: 3
    scenarios: 500
  - vehicles: 2
    obstacles: 4
    scenarios: 500
  - vehicles: 3
    obstacles: 0
    scenarios: 500
  - vehicles: 3
    obstacles: 1
    scenarios: 500
  - vehicles: 3
    obstacles: 2
    scenarios: 500
  - vehicles: 3
    obstacles: 3
    scenarios: 500
  - vehicles: 3
    obstacles: 4
    scenarios: 500
  - vehicles: 4
    obstacles: 0
    scenarios: 500
  - vehicles: 4
    obstacles: 1
    scenarios: 500
  - vehicles: 4
    obstacles: 2
    scenarios: 500
  - vehicles: 4
    obstacles: 3
    scenarios: 500
  - vehicles: 5
    obstacles: 0
    scenarios: 500
  - vehicles: 5
    obstacles: 1
    scenarios: 500
  - vehicles: 5
    obstacles: 2
    scenarios: 500
  - vehicles: 6
    obstacles: 0
    scenarios: 500
  - vehicles: 6
    obstacles: 1
    scenarios: 500
  - vehicles: 6
    obstacles: 2
    scenarios: 500
expert:
  horizon: 20
  solver: ipopt
  smoothness_form: linear
  pair_counting: ordered
  tol: 1.0e-05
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
  steps: 120
  n_jobs: -1
  backend: joblib
  trajectories_per_shard: 32
  noise:
    enabled: true
    sigma:
    - 0.25
    - 0.25
    - 0.17453292519943295
    - 0.25
    noise_free_steps: 10
    base_offsets:
    - 1.0
    - 1.001
train:
  seed: 1
  max_epochs: 10
  batch_size: 1024
  lr: 0.01
  weight_decay: 1.0e-06
  lr_factor: 0.2
  lr_patience: 3
  min_lr: 1.0e-08
  early_stop: 6
  obstacle_weight: 0.1
  val_fraction: 0.2
  split: trajectory
  device: auto
architectures:
  agnn: {}
  gain: {}
  transformer: {}
  edgeconv: {}
  mlp: {}
  agnn_no_concat: {}
  agnn_no_unet: {}
model:
  hidden: 80
  blocks: 2
  latent: null
  norm: batch
  radius: null
evaluate:
  max_steps: 200
  stop_window: 10
  stop_tolerance: 0.05
  position_tolerance: 1.25
  angle_tolerance: 0.2
  batch_size: 2048
  combinations: null
  scenarios_per_combination: null
  step_efficiency: true
  chunk_scenes: 32
  n_jobs: -1
runtime:
  scenarios_per_combination: 10
  steps: 30
  warmup: 5
  expert_max_vehicles: 3
  threads: 1
report:
  figure_combination: v6_o2
  figure_index: 0
  attention_combination: v3_o2
  attention_index: 0
  gif_every: 2
