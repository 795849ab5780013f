"""An experiment reads at a terminal's width, through the real ``dvc`` CLI: ``dvc exp show`` with the
README's options fits 120 columns and names the changed params and every model's success;
``dvc params diff`` and ``multinav sweep`` print no line over 200 characters, whatever the grids."""

import re
import shutil
import sys

import yaml
from default_params import REPO
from dvc_repo import git_dvc_repo

from multinav.reporting.dvc_metrics import short_name

MODELS = ("agnn", "gain", "transformer", "edgeconv", "mlp", "agnn_no_concat", "agnn_no_unet", "original", "pursuit")
EVALUATE = f"""
import json, os, yaml
p = yaml.safe_load(open("params.yaml"))
os.makedirs("reports/summary", exist_ok=True)
for i, arch in enumerate({MODELS!r}):
    trained = arch not in ("original", "pursuit")  # the released weights and the analytic baseline
    s = round(0.1 * i + trained * (p["train"]["lr"] + p["sample"]["train"]["v1_o0"] / 1e4), 6)
    json.dump({{"success": s, "success_3plus": s / 2, "all_success": s / 3, "collisions_per_m": 0.01,
               "step_efficiency": 1.5, "rows": 25}}, open(f"reports/summary/{{arch}}.json", "w"))
"""


def _readme_command(name: str) -> list[str]:
    """The README's documented ``dvc exp show`` line, as its words."""
    import shlex

    line = next(ln for ln in (REPO / "README.md").read_text().splitlines() if ln.startswith(f"dvc exp {name} "))
    return shlex.split(line.split("  #")[0])


def test_an_experiment_of_two_keys_reads_in_120_columns(tmp_path):
    sh, dvc = git_dvc_repo(tmp_path)
    shutil.copytree(REPO / "src", tmp_path / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    shutil.copytree(REPO / "reports" / "variants", tmp_path / "reports" / "variants")
    (tmp_path / "pipeline").mkdir()
    shutil.copy(REPO / "pipeline" / "headline.py", tmp_path / "pipeline")
    shutil.copy(REPO / "params.yaml", tmp_path / "params.yaml")
    (tmp_path / "evaluate.py").write_text(EVALUATE)
    real = yaml.safe_load((REPO / "dvc.yaml").read_text())
    stages = {"evaluate": {"cmd": f"{sys.executable} evaluate.py", "deps": ["evaluate.py"],
                           "params": ["sample", "train"], "outs": [{"reports/summary": {"cache": False}}]},
              "headline": real["stages"]["headline"]}  # fmt: skip
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": stages, "metrics": real["metrics"]}))
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a run")
    sh(dvc, "repro", "-q")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "its results")

    sh(dvc, "exp", "run", "-q", "-n", "two-keys", "-S", "train.lr=0.02", "-S", "sample.train.v1_o0=250")
    words = _readme_command("show")
    shown = sh(dvc, *words[1:])  # piped: DVC prints the whole table, at its natural width
    lines = shown.splitlines()
    assert max(map(len, lines)) <= 120, shown
    head = next(ln for ln in lines if "Experiment" in ln)
    assert {"train.lr", "sample.train.v1_o0"} <= set(head.split())
    assert {short_name(m) for m in MODELS[:7]} <= set(head.split())  # every trained model
    assert "…" not in shown and "two-keys" in shown

    changed = sh(dvc, "params", "diff")
    assert "sample.train.v1_o0" in changed and "train.lr" in changed
    assert max(map(len, changed.splitlines())) <= 200, changed
    sh(dvc, "exp", "run", "-q", "-n", "other-lr", "-S", "train.lr=0.05")
    table = sh(sys.executable, "-m", "multinav", "sweep", "train.lr", "--metric", "success_3plus")
    # success_3plus of the A-GNN (i = 0): (0.05 + 250 / 1e4) / 2, read from the experiment's commit
    assert re.search(r"\| 0\.05 \| .* \| other-lr \| 0\.037 \| ", table), table
    assert max(map(len, table.splitlines())) <= 200, table
