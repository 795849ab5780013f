# Profile `default`: the embedded default; the whole pipeline in minutes on 2 cores.
# Apply with `multinav profile default` (rewrites the keys below in params.yaml), then `dvc repro`.
# Every profile sets the same keys, so any profile can be switched back.

sample:
  train:         # mostly single vehicles, whose runs are cheap: every model learns to reach a goal
    v1_o0: 80    # 40 left two of the six models below 0.8 alone without obstacles at any schedule tried
    v1_o1: 24    # 16, 10, 6, 6 (at 50 epochs, early stop 12) left no U-Net at 0.3 alone without obstacles
    v1_o2: 16
    v1_o3: 8
    v1_o4: 8
    v2_o0: 2     # a 2-vehicle step costs about 5x a single vehicle's, a 3-vehicle step 13x
    v2_o1: 1
    v2_o2: 1
    v2_o3: 1
    v2_o4: 1
    v3_o0: 1
  test:
    v1_o0: 10
    v1_o1: 10
    v1_o2: 10
    v1_o3: 10
    v1_o4: 10
    v2_o0: 10
    v2_o1: 10
    v2_o2: 10
    v2_o3: 10
    v2_o4: 10
    v3_o0: 10
    v3_o1: 10
    v3_o2: 10
    v3_o3: 10
    v3_o4: 10
    v4_o0: 10
    v4_o1: 10
    v4_o2: 10
    v4_o3: 10
    v5_o0: 10
    v5_o1: 10
    v5_o2: 10
    v6_o0: 10
    v6_o1: 10
    v6_o2: 10

label:
  steps: 120      # 60 left half the runs short of their goal: no model learnt to stop
  trajectories_per_shard: 16

train:           # batch 128 steps 1.5x the samples per second of 64; patience 4 lets the learning rate drop
  max_epochs: 60 # within the budget (GAIN's first drop lifts it), where 5 left it at 1e-2 at epoch 45
  batch_size: 128
  lr_patience: 4
  early_stop: 15

evaluate:
  scenarios_per_combination: null

runtime:
  scenarios_per_combination: 1
  steps: 10

scale:
  scenarios_per_combination: 1

report:
  shift_scenarios: 2
