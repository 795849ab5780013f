"""A fresh git + DVC repository for tests that drive the real ``dvc`` CLI."""

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path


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
