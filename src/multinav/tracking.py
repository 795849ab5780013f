"""MLflow helpers: one tracking store per repository, flattened params, provenance tags.

The store is ``sqlite:///{root}/mlflow.db`` with artifacts under ``{root}/mlruns/{experiment}``,
where ``root`` is the checkout the command runs in, wherever its working directory is, and the
repository behind DVC's temporary experiment copies (``dvc exp run --temp``, queued runs), so their
runs land beside the others. ``MLFLOW_TRACKING_URI`` overrides the store (a sqlite file keeps its
artifacts in ``mlruns/`` beside it). A store whose checkout moved is re-pointed at its new
``mlruns/`` when opened. Browse with ``mlflow ui --backend-store-uri sqlite:///mlflow.db``.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import tempfile
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

MAX_PARAM_CHARS = 500
RUNS = "runs"
"""The folder of the profiles' checkouts (:mod:`multinav.runs`), in the repository's ``.gitignore``."""
EXPERIMENT_COPIES = (".dvc", "tmp", "exps")
"""Where DVC runs ``--temp`` and queued experiments: inside the repository's own ``.dvc/``."""


def repository_root(start: str | Path | None = None) -> Path:
    """The checkout at or above ``start`` (default: the working directory) that holds a
    ``dvc.yaml``, looking through DVC's experiment copies to the repository that made them, and
    through a profile's checkout ``runs/{profile}/`` (:mod:`multinav.runs`) to the repository
    it belongs to: one store for every run of a repository."""
    here = Path(start or Path.cwd()).resolve()
    parts = here.parts
    for i in range(len(parts) - len(EXPERIMENT_COPIES) + 1):
        if parts[i : i + len(EXPERIMENT_COPIES)] == EXPERIMENT_COPIES:
            here = Path(*parts[:i])
            break
    root = next((d for d in (here, *here.parents) if (d / "dvc.yaml").is_file()), here)
    outer = root.parent.parent
    if root.parent.name == RUNS and (outer / "dvc.yaml").is_file():
        return outer
    return root


def repository_store(start: str | Path | None = None) -> str:
    """The MLflow store of the repository at or above ``start`` (:func:`repository_root`)."""
    return f"sqlite:///{repository_root(start) / 'mlflow.db'}"


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or repository_store()


def _sqlite_file(uri: str) -> Path | None:
    return Path(uri.removeprefix("sqlite:///")) if uri.startswith("sqlite:///") else None


def open_experiment(mlflow, name: str) -> str:
    """Point ``mlflow`` at the store and make ``name`` the active experiment, created with its
    artifacts in the store's ``mlruns/{name}``; returns its id.

    Every experiment of the store whose artifacts lie outside the store's ``mlruns/`` (the checkout
    moved, or MLflow made its Default experiment where the store was first opened) is moved there,
    with its runs, so no experiment points outside the repository."""
    uri = tracking_uri()
    mlflow.set_tracking_uri(uri)
    db = _sqlite_file(uri)
    if db is None:
        return mlflow.set_experiment(name).experiment_id
    home = db.parent / "mlruns" / name
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(name)
    experiment_id = (client.create_experiment(name, artifact_location=str(home)) if experiment is None
                     else experiment.experiment_id)  # fmt: skip
    for other in client.search_experiments(view_type=mlflow.entities.ViewType.ALL):  # Default and deleted ones too
        old = other.artifact_location.removeprefix("file://")
        if not old.startswith(str(db.parent / "mlruns") + "/"):
            # Default was made wherever the store was first opened (a runs/ checkout, say): its home is here
            tail = old.rsplit("/mlruns/", 1)[1] if "/mlruns/" in old else other.experiment_id
            _relocate(db, other.experiment_id, old, str(db.parent / "mlruns" / tail))
    mlflow.set_experiment(experiment_id=experiment_id)
    return experiment_id


@contextmanager
def tracked_run_status(mlflow) -> Iterator[None]:
    """End the active MLflow run, if any, when the block ends: ``FINISHED`` if it completed,
    ``KILLED`` if it was interrupted (Ctrl-C, or SIGTERM, which the block turns into
    ``SystemExit(143)`` in the main thread instead of an exit that skips all cleanup), ``FAILED``
    on any other exception. Without it a killed process leaves its run ``RUNNING`` for good.

    A SIGTERM that arrives during a write that must not be cut (:data:`WRITE_CODE`) waits until the
    write is done (checked again every 50 ms by SIGALRM): an exit raised inside a SQLite write
    leaves its transaction holding the database lock, and the run could not then be ended; one
    raised inside ``torch.save`` makes its zip writer fail on closing, and that error, not the exit,
    is what the process would end with."""
    pending: list[int] = []

    def terminate(signum, frame):
        if in_write(frame):
            pending[:] = [signum]
            signal.setitimer(signal.ITIMER_REAL, 0.05)
            return
        raise SystemExit(128 + signum)

    def again(_signum, frame):
        terminate(pending[0], frame)

    main = threading.current_thread() is threading.main_thread()
    previous = (signal.signal(signal.SIGTERM, terminate), signal.signal(signal.SIGALRM, again)) if main else None
    status = "FAILED"
    try:
        yield
        status = "FINISHED"
    except (KeyboardInterrupt, SystemExit):
        status = "KILLED"
        raise
    finally:
        if main:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGTERM, previous[0])
            signal.signal(signal.SIGALRM, previous[1])
        if mlflow.active_run():
            mlflow.end_run(status=status)


WRITE_CODE = ("/sqlalchemy/", "/mlflow/store/", "/sqlite3/", "/torch/serialization.py")
"""Where writes run that a SIGTERM must not cut (the tracking store's, a checkpoint's): the exit
waits until no frame is in these files."""


def in_write(frame) -> bool:
    """Whether ``frame`` or one of its callers runs code of :data:`WRITE_CODE`."""
    while frame is not None:
        if any(part in frame.f_code.co_filename.replace("\\", "/") for part in WRITE_CODE):
            return True
        frame = frame.f_back
    return False


def run_exists(mlflow, run_id: str) -> bool:
    try:
        mlflow.MlflowClient().get_run(run_id)
    except mlflow.exceptions.MlflowException:
        return False
    return True


def _relocate(db: Path, experiment_id: str, old: str, new: str) -> None:
    """Re-point an experiment and its runs from artifact folder ``old`` to ``new``."""
    with sqlite3.connect(db) as con:
        con.execute("UPDATE experiments SET artifact_location = ? WHERE experiment_id = ?", (new, int(experiment_id)))
        for prefix in (old, "file://" + old):
            con.execute(
                "UPDATE runs SET artifact_uri = ? || substr(artifact_uri, ?) "
                "WHERE experiment_id = ? AND substr(artifact_uri, 1, ?) = ?",
                (new, len(prefix) + 1, int(experiment_id), len(prefix), prefix),
            )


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
    """The checked-out commit, or ``unknown``; with ``-dirty`` if a tracked file differs from it
    other than what running the pipeline writes (``dvc.lock`` and the outputs it lists): a
    ``dvc repro`` whose earlier stages rewrote committed results still runs the commit's code."""
    try:
        top = Path(_git_out(cwd, "rev-parse", "--show-toplevel"))
        sha = _git_out(cwd, "rev-parse", "HEAD")
        changed = _git_out(cwd, "diff", "--name-only", "HEAD").splitlines()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    written = pipeline_outputs(top)
    own = [p for p in changed if p not in written and not any(p.startswith(w + "/") for w in written)]
    return sha + ("-dirty" if own else "")


def _git_out(cwd: str | Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def pipeline_outputs(root: str | Path) -> set[str]:
    """``dvc.lock`` and every output path it lists, relative to the checkout ``root``."""
    import yaml

    lock = Path(root) / "dvc.lock"
    try:
        stages = (yaml.safe_load(lock.read_text()) or {}).get("stages", {})
    except (OSError, yaml.YAMLError):
        return {"dvc.lock"}
    return {"dvc.lock", *(o["path"].rstrip("/") for stage in stages.values() for o in stage.get("outs", []))}


def experiment_tags(cwd: str | Path = ".") -> dict[str, str]:
    """What ties a run to the DVC experiment that made it: ``dvc_experiment`` (the name ``dvc exp
    run`` gives it, or ``workspace`` for a plain ``dvc repro``), ``dvc_baseline`` (the commit the
    experiment starts from; the checkout's commit otherwise) and ``git_commit`` (that commit, with
    ``-dirty`` only outside an experiment: inside one, the changes are the experiment's params)."""
    baseline = os.environ.get("DVC_EXP_BASELINE_REV")
    commit = baseline or git_commit(cwd)
    return {"dvc_experiment": os.environ.get("DVC_EXP_NAME") or ("unnamed" if baseline else "workspace"),
            "dvc_baseline": commit.removesuffix("-dirty"), "git_commit": commit}  # fmt: skip


def run_name(base: str, tags: dict[str, str]) -> str:
    """``{base} @ {experiment}``, or ``{base} @ {commit}`` in the workspace: runs of one architecture
    in different experiments have different names."""
    where = tags["dvc_experiment"] if tags["dvc_experiment"] != "workspace" else tags["git_commit"][:12]
    return f"{base} @ {where}"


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
