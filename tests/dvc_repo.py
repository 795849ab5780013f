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
