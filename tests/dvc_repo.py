"""A fresh git + DVC repository for tests that drive the real ``dvc`` CLI."""

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import yaml
from default_params import REPO, default_params_raw


def git_dvc_repo(root: Path) -> tuple[Callable[..., str], str]:
    """Initialise git and DVC in ``root``; returns ``(sh, dvc)``: ``sh(*cmd)`` runs a command there
    (this interpreter's scripts first on PATH, no MLFLOW_TRACKING_URI), asserts it succeeded and
    returns its stdout; ``dvc`` is the path of the dvc executable."""
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env["PATH"] = f"{os.path.dirname(sys.executable)}:{env['PATH']}"
    dvc = shutil.which("dvc", path=env["PATH"])

    def sh(*cmd: str) -> str:
        out = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
        assert out.returncode == 0, out.stdout + out.stderr
        return out.stdout

    sh("git", "init", "-q")
    sh("git", "config", "user.email", "test@example.org")
    sh("git", "config", "user.name", "test")
    sh(dvc, "init", "-q")
    return sh, dvc


def pipeline_project(root: Path) -> tuple[Callable[..., str], str]:
    """A repository holding the real pipeline (dvc.yaml, src/, pipeline/, profiles/) at tiny params."""
    root.mkdir()
    sh, dvc = git_dvc_repo(root)
    for name in ("src", "pipeline", "profiles"):
        shutil.copytree(REPO / name, root / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("dvc.yaml", ".gitignore", ".dvcignore"):  # .dvcignore: bytecode leaves source hashes alone
        shutil.copy(REPO / name, root / name)
    raw = default_params_raw(root)
    two = [{"vehicles": 1, "obstacles": 0, "scenarios": 2}, {"vehicles": 2, "obstacles": 1, "scenarios": 2}]
    raw["sample"]["train"], raw["sample"]["test"] = two, two
    raw["expert"].update(horizon=6)
    raw["label"].update(steps=8, n_jobs=1)
    raw["label"]["noise"]["noise_free_steps"] = 2
    raw["train"].update(max_epochs=2, batch_size=8)
    raw["evaluate"].update(max_steps=20, n_jobs=1, step_efficiency=False)
    raw["report"].update(figure_combination="v2_o1", attention_combination="v2_o1")
    (root / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    return sh, dvc


MODELS = ("agnn", "gain", "transformer", "edgeconv", "mlp", "agnn_no_concat", "agnn_no_unet", "original", "pursuit")
STAND_IN_EVALUATE = f"""
import json, os, yaml
p = yaml.safe_load(open("params.yaml"))
t = p["train"]
os.makedirs("reports/summary", exist_ok=True)
for i, arch in enumerate({MODELS!r}):
    trained = arch not in ("original", "pursuit")  # the released weights and the analytic baseline
    s = round(0.1 * i + trained * (t["lr"] + p["sample"]["train"]["v1_o0"] / 1e4 + t["data_fraction"] / 1e3), 6)
    json.dump({{"success": s, "success_3plus": s / 2, "all_success": s / 3, "collisions_per_m": 0.01,
               "step_efficiency": 1.5, "rows": 25}}, open(f"reports/summary/{{arch}}.json", "w"))
"""


def experiment_project(root: Path) -> tuple[Callable[..., str], str]:
    """A repository of the real params, metrics and ``headline`` stage, whose evaluation is a
    stand-in that takes seconds: every controller's summary, a known function of ``train.lr``,
    ``train.data_fraction`` and ``sample.train.v1_o0`` (the i-th of ``MODELS`` at 0.1 i, plus
    lr + v1_o0 / 1e4 + data_fraction / 1e3 if trained). Its run is committed."""
    root.mkdir(exist_ok=True)
    sh, dvc = git_dvc_repo(root)
    shutil.copytree(REPO / "src", root / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    shutil.copytree(REPO / "reports" / "variants", root / "reports" / "variants")
    (root / "pipeline").mkdir()
    shutil.copy(REPO / "pipeline" / "headline.py", root / "pipeline")
    shutil.copy(REPO / "params.yaml", root / "params.yaml")
    (root / "evaluate.py").write_text(STAND_IN_EVALUATE)
    real = yaml.safe_load((REPO / "dvc.yaml").read_text())
    stages = {"evaluate": {"cmd": f"{sys.executable} evaluate.py", "deps": ["evaluate.py"],
                           "params": ["sample", "train"], "outs": [{"reports/summary": {"cache": False}}]},
              "headline": real["stages"]["headline"]}  # fmt: skip
    (root / "dvc.yaml").write_text(yaml.safe_dump({"stages": stages, "metrics": real["metrics"]}))
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a run")
    sh(dvc, "repro", "-q")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "its results")
    return sh, dvc
