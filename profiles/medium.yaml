# Profile `medium`: a tenth of the paper's training mix, 500 test scenarios per
# combination, 25 epochs. Measured here for the committed run (2 cores): labels 2 h 13 min for
# 251,520 samples (`slsqp_fd`, 2 workers), training of the seven models 1 h 4 min (two one-thread
# processes side by side), evaluation of the nine controllers 36 min, the scale grid of the
# released checkpoint 54 min (dense graph, 2 workers), runtime 6 min, report 3 min.
# Apply with `multinav profile medium` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:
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
  test:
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

label:
  steps: 120
  trajectories_per_shard: 32

train:
  max_epochs: 25
  batch_size: 1024
  lr_patience: 3
  early_stop: 6

evaluate:
  scenarios_per_combination: null

runtime:
  scenarios_per_combination: 10
  steps: 30

scale:
  scenarios_per_combination: 200
