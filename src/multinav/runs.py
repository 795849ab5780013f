"""A profile's run in a checkout of its own, ``runs/{profile}/``, so the committed run stays put.

The repository's root holds the committed run: its ``params.yaml``, ``dvc.lock``, ``reports/`` and
shipped models. ``make repro`` (``multinav checkout PROFILE``, then ``dvc repro`` there) runs a
profile in ``runs/{profile}/``, a git worktree that the repository ignores:

- it holds the current commit and the work tree's changes to tracked files (``git stash create``),
  with the profile applied to its ``params.yaml``;
- its DVC cache is the root's, and its MLflow runs go to the root's store
  (:func:`multinav.training.tracking.repository_root` looks through ``runs/``);
- a second checkout brings it to the current commit and keeps its ``data/`` and ``dvc.lock``, so
  ``dvc repro`` there reruns only what the new commit changes.

``git -C runs/medium status`` after ``make repro PROFILE=medium`` lists what the rerun of the
committed profile did not reproduce byte for byte.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from multinav.config import ConfigError
from multinav.profiles import apply_profile
from multinav.training.tracking import RUNS


def _git(root: Path, *args: str) -> str:
    out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
    if out.returncode:
        raise ConfigError(f"git {' '.join(args)} failed in {root}: {out.stderr.strip() or out.stdout.strip()}")
    return out.stdout.strip()


def _common_dir(where: Path) -> Path:
    """The repository (``.git``) a checkout belongs to; a worktree's and its repository's are one."""
    return (where / _git(where, "rev-parse", "--git-common-dir")).resolve()


def checkout(profile: str, root: str | Path = ".") -> Path:
    """Create or update ``runs/{profile}`` in the repository at ``root``; returns its path.

    Raises ``ConfigError`` (before anything is written) for an unknown profile, a root that is not
    a git checkout with a ``dvc.yaml``, or a ``runs/{profile}`` that is not a worktree of it."""
    root = Path(root).resolve()
    if not (root / "dvc.yaml").is_file():
        raise ConfigError(f"{root} holds no dvc.yaml: run multinav checkout in the repository's root")
    if not (root / "profiles" / f"{profile}.yaml").is_file():
        known = sorted(p.stem for p in (root / "profiles").glob("*.yaml"))
        raise ConfigError(f"unknown profile {profile!r}; available: {', '.join(known) or 'none'}")
    rev = _git(root, "stash", "create") or _git(root, "rev-parse", "HEAD")
    path = root / RUNS / profile
    if (path / ".git").is_file():
        if _common_dir(path) != _common_dir(root):
            raise ConfigError(f"{path} is a checkout of another repository: move it away")
        lock = path / "dvc.lock"
        kept = lock.read_bytes() if lock.is_file() else None
        _git(path, "checkout", "--quiet", "--detach", "--force", rev)
        if kept is not None:
            lock.write_bytes(kept)  # what was run there: dvc repro reruns only what changed
    elif path.exists() and any(path.iterdir()):
        raise ConfigError(f"{path} exists and is not a worktree of this repository: move it away")
    else:
        _git(root, "worktree", "prune")
        _git(root, "worktree", "add", "--quiet", "--detach", str(path), rev)
    subprocess.run([sys.executable, "-m", "dvc", "cache", "dir", "--local", str(root / ".dvc" / "cache")],
                   cwd=path, check=True, capture_output=True)  # fmt: skip
    apply_profile(profile, path / "params.yaml", path / "profiles")
    return path
