stages:
  validate:       # every stage depends on it: bad params stop `dvc repro` before any output is removed
    cmd: PYTHONPATH=src python -m multinav validate --params params.yaml --stamp data/params.valid
    deps:
      - src/multinav/params
      - src/multinav/cli.py
      - src/multinav/__main__.py
    params:
      - profile
      - world
      - sample
      - expert
      - label
      - train
      - model
      - architectures
      - mine
      - evaluate
      - runtime
      - report
      - scale
    outs:
      - data/params.valid:
          persist: true   # a failed validation keeps the stamp: nothing downstream sees a change

  sample:
    cmd: PYTHONPATH=src python pipeline/sample.py --params params.yaml --out data/scenarios
    deps:
      - data/params.valid
      - pipeline/sample.py
      - src/multinav/world/scenarios.py
      - src/multinav/data/scenario_sets.py
      - src/multinav/params
      - src/multinav/world/arena.py
      - src/multinav/world/combinations.py
    params:
      - sample
    outs:
      - data/scenarios/train.parquet
      - data/scenarios/test.parquet

  label:          # resumable: complete shards survive a kill and a rerun (`persist`)
    cmd: PYTHONPATH=src python pipeline/label.py --params params.yaml --scenarios data/scenarios/train.parquet --out data/labels --timing reports/timing/labels.json
    deps:
      - data/params.valid
      - pipeline/label.py
      - src/multinav/expert
      - src/multinav/models          # the policy expert (expert.solver policy) runs a controller
      - src/multinav/data/labels.py
      - src/multinav/data/scenario_sets.py
      - src/multinav/world/batch.py
      - src/multinav/world/dynamics.py
      - src/multinav/world/scenarios.py
      - src/multinav/world/stopping.py   # when an expert run stops
      - data/scenarios/train.parquet
      - src/multinav/params
      - src/multinav/world/arena.py
      - src/multinav/world/combinations.py
      - src/multinav/data/trajectories.py
    params:
      - world
      - expert
      - label
    outs:
      - data/labels:   # wall times go to reports/timing/labels.json, not an output: equal labels, equal bytes
          persist: true

  mine:           # collision mining rounds, off unless mine.enabled: `dvc repro mine@agnn`
    foreach: ${architectures}   # the architectures params.yaml lists (every trainable one: validate)
    do:
      cmd: PYTHONPATH=src python pipeline/mine.py --arch ${key} --params params.yaml --labels data/labels --out data/mined/${key}
      deps:
        - data/params.valid
        - pipeline/mine.py
        - src/multinav/training
        - src/multinav/models
        - src/multinav/expert
        - src/multinav/evaluation
        - src/multinav/world
        - src/multinav/data
        - src/multinav/params   # the schema: mine.arena's layouts
        - data/labels
        - src/multinav/mining.py
      params:
        - mine
        - sample.seed       # the mined scenes (not the test set: a new one keeps the rounds)
        - sample.collision_mode
        - sample.layout
        - sample.train
        - world
        - expert
        - label
        - train
        - model
        - architectures.${key}
        - evaluate.max_steps      # the mined episodes (not the workers or step efficiency)
        - evaluate.stop_window
        - evaluate.stop_tolerance
        - scale.fixed       # mine.arena's geometry
        - scale.growing
      outs:
        - data/mined/${key}:
            persist: true   # finished rounds survive a kill and a rerun

  train:          # one stage per architecture (`dvc repro train@agnn`), with its own mined samples
    foreach: ${architectures}
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/train.py --arch ${key} --params params.yaml --labels data/labels
        --mined data/mined/${key} --out data/models/${key}
      deps:
        - data/params.valid
        - pipeline/train.py
        - src/multinav/training
        - src/multinav/models
        - src/multinav/data/labels.py
        - src/multinav/expert/statuses.py   # which labels count
        - src/multinav/world/batch.py
        - src/multinav/world/dynamics.py
        - src/multinav/world/scenarios.py
        - data/labels
        - data/mined/${key}
        - src/multinav/params
        - src/multinav/world/arena.py
        - src/multinav/world/combinations.py
        - src/multinav/data/trajectories.py
      params:
        - train
        - model
        - architectures.${key}
        - world.pedal_max
        - world.steer_max
        - mine.enabled
        - mine.architectures
      outs:
        - data/models/${key}:
            persist: true   # last.pt lets an interrupted run resume

  evaluate:       # one stage per trained architecture: `dvc repro evaluate@agnn`
    foreach: ${architectures}
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/evaluate.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/test.parquet --model data/models/${key}
        --out data/eval/${key} --metrics reports/metrics/${key}.json
        --summary reports/summary/${key}.json
      deps:
        - data/params.valid
        - pipeline/evaluate.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - src/multinav/data/scenario_sets.py
        - data/scenarios/test.parquet
        - data/models/${key}
        - src/multinav/params
      params:
        - evaluate.max_steps   # not n_jobs, batch_size, chunk_scenes: they change how, not what
        - evaluate.stop_window
        - evaluate.stop_tolerance
        - evaluate.position_tolerance
        - evaluate.angle_tolerance
        - evaluate.combinations
        - evaluate.scenarios_per_combination
        - evaluate.step_efficiency
        - world
      outs:
        - data/eval/${key}
        - reports/metrics/${key}.json:   # one entry per combination, for the report
            cache: false
        - reports/summary/${key}.json:   # the means over the rows (stage headline gathers them)
            cache: false

  evaluate_reference:   # the two controllers that are not trained: `dvc repro evaluate_reference@original`
    foreach:
      original:   # the authors' released checkpoint, evaluated, never trained
        model: src/multinav/models/weights/original_IterGNN_UAttentionConv.pth
      pursuit:    # analytic goal-seeking baseline: no weights, its "model" is its code
        model: src/multinav/evaluation/policies.py
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/evaluate.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/test.parquet --model ${item.model}
        --out data/eval/${key} --metrics reports/metrics/${key}.json
        --summary reports/summary/${key}.json
      deps:
        - data/params.valid
        - pipeline/evaluate.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - src/multinav/data/scenario_sets.py
        - data/scenarios/test.parquet
        - ${item.model}
        - src/multinav/params
      params:
        - evaluate.max_steps   # not n_jobs, batch_size, chunk_scenes: they change how, not what
        - evaluate.stop_window
        - evaluate.stop_tolerance
        - evaluate.position_tolerance
        - evaluate.angle_tolerance
        - evaluate.combinations
        - evaluate.scenarios_per_combination
        - evaluate.step_efficiency
        - world
      outs:
        - data/eval/${key}
        - reports/metrics/${key}.json:   # one entry per combination, for the report
            cache: false
        - reports/summary/${key}.json:   # the means over the rows (stage headline gathers them)
            cache: false

  headline:       # every controller's summary in one metrics file: `dvc metrics show`, `dvc exp show`
    cmd: PYTHONPATH=src python pipeline/headline.py --summary reports/summary --out reports/headline.json
    deps:
      - pipeline/headline.py
      - src/multinav/reporting/dvc_metrics.py
      - reports/summary
    metrics:
      - reports/headline.json:
          cache: false

  curve:          # closed-loop success of every training snapshot (train.snapshot_every; none: {})
    foreach: ${architectures}
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/curve.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/test.parquet --models data/models/${key} --out reports/metrics/curve/${key}.json
      deps:
        - data/params.valid
        - pipeline/curve.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - src/multinav/data/scenario_sets.py
        - data/scenarios/test.parquet
        - data/models/${key}
        - src/multinav/params
      params:
        - evaluate.max_steps
        - evaluate.stop_window
        - evaluate.stop_tolerance
        - evaluate.position_tolerance
        - evaluate.angle_tolerance
        - evaluate.combinations
        - evaluate.scenarios_per_combination
        - evaluate.step_efficiency
        - world
      outs:
        - reports/metrics/curve/${key}.json:
            cache: false
            persist: true   # evaluated snapshots are kept: a training that goes on adds its new ones

  sample_scale:   # beyond the paper: the scale grid's layouts, 8 to 50 vehicles (scale.fixed, scale.growing)
    cmd: PYTHONPATH=src python pipeline/sample_scale.py --params params.yaml --out data/scenarios/scale.parquet
    deps:
      - data/params.valid
      - pipeline/sample_scale.py
      - src/multinav/world/scenarios.py
      - src/multinav/data/scenario_sets.py
      - src/multinav/params   # the schema: each arena's layout at each count
      - src/multinav/world/arena.py
      - src/multinav/world/combinations.py
    params:
      - sample.seed
      - sample.layout
      - scale
    outs:
      - data/scenarios/scale.parquet

  scale:          # the scale grid in closed loop, for the architectures in scale.controllers
    foreach: ${architectures}
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/scale.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/scale.parquet --model data/models/${key} --metrics reports/metrics/scale/${key}.json
        --filtered reports/metrics/scale/${key}_filtered.json
      deps:
        - data/params.valid
        - pipeline/scale.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - src/multinav/data/scenario_sets.py
        - src/multinav/params   # the schema: each arena's step budget
        - data/scenarios/scale.parquet
        - data/models/${key}
      params:
        - scale
        - evaluate.stop_window   # the grid sets the step budget, the scenes and batches itself
        - evaluate.stop_tolerance
        - evaluate.position_tolerance
        - evaluate.angle_tolerance
        - world
      outs:
        - reports/metrics/scale/${key}.json:
            cache: false
        - reports/metrics/scale/${key}_filtered.json:   # behind the safety filter ({} unless scale.safety_filter.enabled)
            cache: false

  scale_reference:   # the same for the released checkpoint and pursuit
    foreach:
      original: {model: src/multinav/models/weights/original_IterGNN_UAttentionConv.pth}
      pursuit: {model: src/multinav/evaluation/policies.py}
    do:
      cmd: >-
        PYTHONPATH=src python pipeline/scale.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/scale.parquet --model ${item.model} --metrics reports/metrics/scale/${key}.json
        --filtered reports/metrics/scale/${key}_filtered.json
      deps:
        - data/params.valid
        - pipeline/scale.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - src/multinav/data/scenario_sets.py
        - src/multinav/params   # the schema: each arena's step budget
        - data/scenarios/scale.parquet
        - ${item.model}
      params:
        - scale
        - evaluate.stop_window   # the grid sets the step budget, the scenes and batches itself
        - evaluate.stop_tolerance
        - evaluate.position_tolerance
        - evaluate.angle_tolerance
        - world
      outs:
        - reports/metrics/scale/${key}.json:
            cache: false
        - reports/metrics/scale/${key}_filtered.json:   # behind the safety filter ({} unless scale.safety_filter.enabled)
            cache: false

  runtime:        # per-step wall time of the expert and every model, one run, batch 1
    cmd: PYTHONPATH=src python pipeline/runtime.py --params params.yaml --scenarios data/scenarios/test.parquet --models data/models --out reports/timing
    deps:
      - data/params.valid
      - pipeline/runtime.py
      - src/multinav/evaluation
      - src/multinav/reporting/tables.py   # the table of runtime.md
      - src/multinav/reporting/paper.py
      - src/multinav/expert
      - src/multinav/models
      - src/multinav/world
      - src/multinav/data/scenario_sets.py
      - data/scenarios/test.parquet
      - data/models   # every trained architecture's (train@{arch})
      - src/multinav/params
      - src/multinav/data/trajectories.py
    params:
      - runtime
      - expert
      - world
    # no outs: it writes wall times, reports/timing/runtime.{json,md}, which differ on every run

  report:         # reports/README.md: our tables beside the paper's, and the figures
    cmd: PYTHONPATH=src python pipeline/report.py --params params.yaml --metrics reports/metrics --eval data/eval --models data/models --labels data/labels --out reports
    deps:
      - data/params.valid
      - pipeline/report.py
      - src/multinav/reporting
      - src/multinav/evaluation   # videos and attention maps: closed loop, models, the imitation fit
      - src/multinav/models
      - src/multinav/training
      - src/multinav/world
      - src/multinav/data
      - src/multinav/expert
      - reports/metrics
      - data/eval
      - data/labels
      - data/models
      - reports/variants
      - src/multinav/params
    params:
      - report
      - train
      - model
      - architectures
      - world
      - sample.train
      - label.steps
      - expert.horizon
      - expert.solver
      - evaluate.max_steps
    outs:
      - reports/README.md:
          cache: false
      - reports/imitation.json:   # validation losses (multinav variant keeps them beside a variant)
          cache: false
      - reports/models:           # the run's weights, shipped in git: multinav evaluate reports/models/agnn.pt
          cache: false
    plots:
      - reports/figures/trajectories.png:
          cache: false
      - reports/figures/attention.png:
          cache: false
      - reports/figures/episode.gif:
          cache: false

  explorer:       # reports/explorer.html: the figure scenarios' episodes of every shipped model, in one page
    cmd: PYTHONPATH=src python pipeline/explorer.py --params params.yaml --root . --out reports/explorer.html
    deps:
      - data/params.valid
      - pipeline/explorer.py
      - src/multinav/explorer
      - src/multinav/evaluation
      - src/multinav/models
      - src/multinav/world
      - src/multinav/data
      - src/multinav/params
      - src/multinav/reporting/attention.py
      - src/multinav/reporting/paper.py
      - src/multinav/reporting/paper_results.json   # the claim's baselines are ours; read by paper.py
      - data/scenarios/test.parquet
      - reports/models
    params:
      - report.figure_combination
      - report.figure_index
      - report.attention_combination
      - report.attention_index
      - evaluate.max_steps
      - evaluate.stop_window
      - evaluate.stop_tolerance
      - evaluate.position_tolerance
      - evaluate.angle_tolerance
      - world
    outs:
      - reports/explorer.html:
          cache: false

  study:          # why the A-GNN as published falls short at this scale: the committed variants' points
    cmd: PYTHONPATH=src python pipeline/study.py --params params.yaml --variants reports/variants --summary reports/summary --metrics reports/metrics --released src/multinav/models/weights/original_IterGNN_UAttentionConv.pth --models reports/models --scenarios data/scenarios/test.parquet --out reports/study/README.md --figure reports/figures/training_gap.png
    deps:
      - pipeline/study.py
      - src/multinav/reporting/training_gap.py
      - src/multinav/reporting/gap_points.py
      - src/multinav/reporting/gap_findings.py
      - src/multinav/reporting/gap_weights.py
      - src/multinav/reporting/gap_shift.py
      - src/multinav/reporting/claims.py
      - src/multinav/reporting/paper.py
      - src/multinav/reporting/paper_results.json   # the claim's baselines are ours; read by paper.py
      - data/scenarios/test.parquet   # where the released checkpoint's students err: their test scenes
      - reports/variants
      - reports/summary
      - reports/metrics
      - src/multinav/models/weights/original_IterGNN_UAttentionConv.pth
      - reports/models    # the shipped A-GNN's weights (their footprint)
      - src/multinav/params
      - src/multinav/world
      - src/multinav/evaluation   # the students' rollouts beside the released checkpoint
      - src/multinav/models
      - src/multinav/data/scenario_sets.py
    params:
      - sample.train      # the committed run's training: its scenes, kept states and schedule
      - label.keep_every
      - train
      - report.shift_scenarios
    outs:
      - reports/study/README.md:
          cache: false
    plots:
      - reports/figures/training_gap.png:
          cache: false

plots:     # the trainings' loss curves: `dvc plots diff EXP1 EXP2` shows both experiments' curves
  - training loss:
      x: epoch
      y:
        data/models/agnn/losses.csv: [train, val]
        data/models/gain/losses.csv: [train, val]
        data/models/transformer/losses.csv: [train, val]
        data/models/edgeconv/losses.csv: [train, val]
        data/models/mlp/losses.csv: [train, val]
        data/models/agnn_no_concat/losses.csv: [train, val]
        data/models/agnn_no_unet/losses.csv: [train, val]
      y_label: imitation loss

metrics:   # committed variants (multinav variant), beside the main run in `dvc metrics show`
  - reports/variants/ipopt_edge_geometry/summary
  - reports/variants/ipopt_paper_models_e10/summary
  - reports/variants/slsqp_fd_distilled/summary
  - reports/variants/slsqp_fd_edge_geometry/summary
  - reports/variants/slsqp_fd_edge_geometry_crowd/summary
  - reports/variants/teacher_scenes10x_keep10/summary
  - reports/variants/teacher_scenes1x/summary
  - reports/variants/teacher_scenes1x_paper_schedule/summary
  - reports/variants/teacher_scenes3x/summary
  - reports/variants/teacher_v1_scenes3x_paper_schedule/summary
  - reports/variants/teacher_v1_scenes10x_paper_schedule_36ep/summary
  - reports/variants/teacher_scenes10x_paper_schedule_20ep/summary
  - reports/variants/teacher_scenes10x_lr_drop_from_20ep/summary
  - reports/variants/teacher_scenes10x_paper_schedule_28ep/summary
