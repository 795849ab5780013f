# Profile `default`: the embedded default; the whole pipeline in minutes on 2 cores.
# Apply with `multinav profile default` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:
    - {vehicles: 1, obstacles: 0, scenarios: 4}
    - {vehicles: 1, obstacles: 1, scenarios: 4}
    - {vehicles: 1, obstacles: 2, scenarios: 4}
    - {vehicles: 1, obstacles: 3, scenarios: 4}
    - {vehicles: 1, obstacles: 4, scenarios: 4}
    - {vehicles: 2, obstacles: 0, scenarios: 4}
    - {vehicles: 2, obstacles: 1, scenarios: 4}
    - {vehicles: 2, obstacles: 2, scenarios: 4}
    - {vehicles: 2, obstacles: 3, scenarios: 4}
    - {vehicles: 2, obstacles: 4, scenarios: 4}
    - {vehicles: 3, obstacles: 0, scenarios: 4}
  test:
    - {vehicles: 1, obstacles: 0, scenarios: 20}
    - {vehicles: 1, obstacles: 1, scenarios: 20}
    - {vehicles: 1, obstacles: 2, scenarios: 20}
    - {vehicles: 1, obstacles: 3, scenarios: 20}
    - {vehicles: 1, obstacles: 4, scenarios: 20}
    - {vehicles: 2, obstacles: 0, scenarios: 20}
    - {vehicles: 2, obstacles: 1, scenarios: 20}
    - {vehicles: 2, obstacles: 2, scenarios: 20}
    - {vehicles: 2, obstacles: 3, scenarios: 20}
    - {vehicles: 2, obstacles: 4, scenarios: 20}
    - {vehicles: 3, obstacles: 0, scenarios: 20}
    - {vehicles: 3, obstacles: 1, scenarios: 20}
    - {vehicles: 3, obstacles: 2, scenarios: 20}
    - {vehicles: 3, obstacles: 3, scenarios: 20}
    - {vehicles: 3, obstacles: 4, scenarios: 20}
    - {vehicles: 4, obstacles: 0, scenarios: 20}
    - {vehicles: 4, obstacles: 1, scenarios: 20}
    - {vehicles: 4, obstacles: 2, scenarios: 20}
    - {vehicles: 4, obstacles: 3, scenarios: 20}
    - {vehicles: 5, obstacles: 0, scenarios: 20}
    - {vehicles: 5, obstacles: 1, scenarios: 20}
    - {vehicles: 5, obstacles: 2, scenarios: 20}
    - {vehicles: 6, obstacles: 0, scenarios: 20}
    - {vehicles: 6, obstacles: 1, scenarios: 20}
    - {vehicles: 6, obstacles: 2, scenarios: 20}

label:
  steps: 60
  trajectories_per_shard: 16

train:
  max_epochs: 30
  batch_size: 256
  lr_patience: 5
  early_stop: 10

evaluate:
  scenarios_per_combination: null

runtime:
  scenarios_per_combination: 2
  steps: 20

scale:
  scenarios_per_combination: 4
