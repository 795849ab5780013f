# Profile `paper`: the paper's scale (20,961 expert trajectories of 120 steps,
# 4000 test scenarios per combination, up to 500 epochs with plateau patience 15 and early stop 50).
# Apply with `multinav profile paper` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:
    - {vehicles: 1, obstacles: 0, scenarios: 1000}
    - {vehicles: 1, obstacles: 1, scenarios: 1200}
    - {vehicles: 1, obstacles: 2, scenarios: 1800}
    - {vehicles: 1, obstacles: 3, scenarios: 2699}
    - {vehicles: 1, obstacles: 4, scenarios: 3289}
    - {vehicles: 2, obstacles: 0, scenarios: 2000}
    - {vehicles: 2, obstacles: 1, scenarios: 600}
    - {vehicles: 2, obstacles: 2, scenarios: 1199}
    - {vehicles: 2, obstacles: 3, scenarios: 1794}
    - {vehicles: 2, obstacles: 4, scenarios: 2380}
    - {vehicles: 3, obstacles: 0, scenarios: 3000}
  test:
    - {vehicles: 1, obstacles: 0, scenarios: 4000}
    - {vehicles: 1, obstacles: 1, scenarios: 4000}
    - {vehicles: 1, obstacles: 2, scenarios: 4000}
    - {vehicles: 1, obstacles: 3, scenarios: 4000}
    - {vehicles: 1, obstacles: 4, scenarios: 4000}
    - {vehicles: 2, obstacles: 0, scenarios: 4000}
    - {vehicles: 2, obstacles: 1, scenarios: 4000}
    - {vehicles: 2, obstacles: 2, scenarios: 4000}
    - {vehicles: 2, obstacles: 3, scenarios: 4000}
    - {vehicles: 2, obstacles: 4, scenarios: 4000}
    - {vehicles: 3, obstacles: 0, scenarios: 4000}
    - {vehicles: 3, obstacles: 1, scenarios: 4000}
    - {vehicles: 3, obstacles: 2, scenarios: 4000}
    - {vehicles: 3, obstacles: 3, scenarios: 4000}
    - {vehicles: 3, obstacles: 4, scenarios: 4000}
    - {vehicles: 4, obstacles: 0, scenarios: 4000}
    - {vehicles: 4, obstacles: 1, scenarios: 4000}
    - {vehicles: 4, obstacles: 2, scenarios: 4000}
    - {vehicles: 4, obstacles: 3, scenarios: 4000}
    - {vehicles: 5, obstacles: 0, scenarios: 4000}
    - {vehicles: 5, obstacles: 1, scenarios: 4000}
    - {vehicles: 5, obstacles: 2, scenarios: 4000}
    - {vehicles: 6, obstacles: 0, scenarios: 4000}
    - {vehicles: 6, obstacles: 1, scenarios: 4000}
    - {vehicles: 6, obstacles: 2, scenarios: 4000}

label:
  steps: 120
  trajectories_per_shard: 64

train:
  max_epochs: 500
  batch_size: 4096
  lr_patience: 15
  early_stop: 50

evaluate:
  scenarios_per_combination: null

runtime:
  scenarios_per_combination: 100
  steps: 30

scale:
  scenarios_per_combination: 500
