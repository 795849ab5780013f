# Profile `default`: the embedded default; the whole pipeline in minutes on 2 cores.
# Apply with `multinav profile default` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:         # mostly single vehicles: enough for every model to learn to reach a goal
    v1_o0: 40
    v1_o1: 24
    v1_o2: 16
    v1_o3: 8
    v1_o4: 8
    v2_o0: 12
    v2_o1: 4
    v2_o2: 4
    v2_o3: 4
    v2_o4: 4
    v3_o0: 8
  test:
    v1_o0: 20
    v1_o1: 20
    v1_o2: 20
    v1_o3: 20
    v1_o4: 20
    v2_o0: 20
    v2_o1: 20
    v2_o2: 20
    v2_o3: 20
    v2_o4: 20
    v3_o0: 20
    v3_o1: 20
    v3_o2: 20
    v3_o3: 20
    v3_o4: 20
    v4_o0: 20
    v4_o1: 20
    v4_o2: 20
    v4_o3: 20
    v5_o0: 20
    v5_o1: 20
    v5_o2: 20
    v6_o0: 20
    v6_o1: 20
    v6_o2: 20

label:
  steps: 60
  trajectories_per_shard: 16

train:
  max_epochs: 20
  batch_size: 128
  lr_patience: 5
  early_stop: 10

evaluate:
  scenarios_per_combination: null

runtime:
  scenarios_per_combination: 2
  steps: 20

scale:
  scenarios_per_combination: 4
