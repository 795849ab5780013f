stages:
  sample:
    cmd: python pipeline/sample.py --params params.yaml --out data/scenarios
    deps:
      - pipeline/sample.py
      - src/multinav/world/scenarios.py
      - src/multinav/data/scenarios.py
    params:
      - sample
    outs:
      - data/scenarios/train.parquet
      - data/scenarios/test.parquet

  evaluate:       # one stage per controller: `dvc repro evaluate@original`
    foreach:
      original:   # the authors' released checkpoint, evaluated, never trained
        model: src/multinav/models/weights/original_IterGNN_UAttentionConv.pth
      pursuit:    # analytic goal-seeking baseline: no weights, its "model" is its code
        model: src/multinav/evaluation/policies.py
    do:
      cmd: >-
        python pipeline/evaluate.py --arch ${key} --params params.yaml
        --scenarios data/scenarios/test.parquet --model ${item.model}
        --out data/eval/${key} --metrics reports/metrics/${key}.json
      deps:
        - pipeline/evaluate.py
        - src/multinav/evaluation
        - src/multinav/models
        - src/multinav/world
        - data/scenarios/test.parquet
        - ${item.model}
      params:
        - evaluate
        - world
      outs:
        - data/eval/${key}
      metrics:
        - reports/metrics/${key}.json:
            cache: false
