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
