# Profile `paper`: the paper's scale (20,961 expert trajectories of 120 steps,
# 4000 test scenarios per combination, up to 500 epochs with plateau patience 15 and early stop 50).
# Apply with `multinav profile paper` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:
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
  test:
    v1_o0: 4000
    v1_o1: 4000
    v1_o2: 4000
    v1_o3: 4000
    v1_o4: 4000
    v2_o0: 4000
    v2_o1: 4000
    v2_o2: 4000
    v2_o3: 4000
    v2_o4: 4000
    v3_o0: 4000
    v3_o1: 4000
    v3_o2: 4000
    v3_o3: 4000
    v3_o4: 4000
    v4_o0: 4000
    v4_o1: 4000
    v4_o2: 4000
    v4_o3: 4000
    v5_o0: 4000
    v5_o1: 4000
    v5_o2: 4000
    v6_o0: 4000
    v6_o1: 4000
    v6_o2: 4000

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

report:
  shift_scenarios: 200
