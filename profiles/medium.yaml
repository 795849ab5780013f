# Profile `medium`: a tenth of the paper's training mix, 500 test scenarios per
# combination, 25 epochs. Measured here for the committed run (2 cores): labels 2 h 13 min for
# 251,520 samples (`slsqp_fd`, 2 workers), training of the seven models 1 h 4 min (two one-thread
# processes side by side), evaluation of the nine controllers 36 min, the scale grid of the
# released checkpoint 54 min (dense graph, 2 workers), runtime 6 min, report 3 min.
# Apply with `multinav profile medium` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:
    v1_o0: 100
    v1_o1: 120
    v1_o2: 180
    v1_o3: 270
    v1_o4: 329
    v2_o0: 200
    v2_o1: 60
    v2_o2: 120
    v2_o3: 179
    v2_o4: 238
    v3_o0: 300
  test:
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

report:
  shift_scenarios: 100
