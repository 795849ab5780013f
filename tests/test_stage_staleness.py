"""What DVC reruns, through the real ``dvc`` CLI on the real dvc.yaml: a change to the code that
builds a model marks every training stale, and a key that changes how the work runs (the
evaluation's worker count) marks nothing stale."""

import yaml
from dvc_repo import pipeline_project

STAGES = ("train@mlp", "train@gain", "evaluate@mlp")


def _placeholders(root):
    """Each dependency and output of STAGES that an earlier stage would have made, as one small file."""
    for path in ("data/labels", "data/mined/mlp", "data/mined/gain", "data/models/mlp", "data/models/gain",
                 "data/eval/mlp"):  # fmt: skip
        (root / path).mkdir(parents=True)
        (root / path / "placeholder").write_text(path)
    for path in ("reports/metrics/mlp.json", "reports/summary/mlp.json"):
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text("{}")


def _stale(sh, dvc) -> str:
    return sh(dvc, "status", *STAGES)


def test_a_model_logic_change_reruns_the_trainings_and_a_worker_count_reruns_nothing(tmp_path):
    sh, dvc = pipeline_project(tmp_path / "p")
    root = tmp_path / "p"
    sh(dvc, "repro", "-q", "sample")  # validate and the scenarios, for real
    _placeholders(root)
    sh(dvc, "commit", "-q", "-f", *STAGES)
    assert "up to date" in _stale(sh, dvc)

    raw = yaml.safe_load((root / "params.yaml").read_text())
    raw["evaluate"]["n_jobs"], raw["evaluate"]["batch_size"], raw["evaluate"]["chunk_scenes"] = 2, 7, 3
    (root / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    sh(dvc, "repro", "-q", "validate")  # its stamp is the same for any valid params
    assert "up to date" in _stale(sh, dvc), _stale(sh, dvc)

    raw["evaluate"]["max_steps"] += 1  # a key that decides episodes: the evaluation only
    (root / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    shown = _stale(sh, dvc)
    assert "evaluate@mlp" in shown and "evaluate.max_steps" in shown and "train@" not in shown, shown

    backbone = root / "src" / "multinav" / "models" / "backbone.py"
    backbone.write_text(backbone.read_text() + "\nDEFAULT_WIDTH = 80  # a logic change\n")
    shown = _stale(sh, dvc)
    assert "train@mlp" in shown and "train@gain" in shown and "src/multinav/models" in shown, shown
    assert "evaluate@mlp" in shown  # the evaluation builds the model too
