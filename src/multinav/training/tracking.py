"""MLflow helpers: one tracking store, flattened params, provenance tags.

The store defaults to ``sqlite:///mlflow.db`` in the working directory (the repository root when
run by DVC); ``MLFLOW_TRACKING_URI`` overrides it. Browse with ``mlflow ui --host 127.0.0.1``.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

MAX_PARAM_CHARS = 500


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings to dotted keys: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def split_params(tree: Mapping[str, Any]) -> tuple[dict[str, str], dict[str, Any]]:
    """Flattened params as strings for ``log_params``, and the too-long ones to log as artifacts."""
    short, long = {}, {}
    for key, value in flatten(tree).items():
        text = json.dumps(value) if isinstance(value, list | tuple) else str(value)
        if len(text) <= MAX_PARAM_CHARS:
            short[key] = text
        else:
            long[key] = value
    return short, long


def log_params(mlflow, tree: Mapping[str, Any]) -> None:
    """Log every param; values over 500 characters go to ``params/<key>.json`` artifacts."""
    short, long = split_params(tree)
    mlflow.log_params(short)
    if long:
        with tempfile.TemporaryDirectory() as tmp:
            for key, value in long.items():
                (Path(tmp) / f"{key}.json").write_text(json.dumps(value, indent=1))
            mlflow.log_artifacts(tmp, artifact_path="params")


def git_commit(cwd: str | Path = ".") -> str:
    """The checked-out commit (with ``-dirty`` if the work tree differs), or ``unknown``."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd, capture_output=True, text=True
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def dvc_out_hash(path: str, lock: str | Path = "dvc.lock") -> str:
    """The md5 DVC recorded for output ``path`` in ``dvc.lock``, or ``unknown``."""
    try:
        import yaml

        stages = yaml.safe_load(Path(lock).read_text()).get("stages", {})
    except (OSError, AttributeError, ValueError):
        return "unknown"
    for stage in stages.values():
        for out in stage.get("outs", []):
            if out.get("path", "").rstrip("/") == path.rstrip("/"):
                return str(out.get("md5", "unknown"))
    return "unknown"
