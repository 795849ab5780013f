"""Label shards: the expert's closed-loop trajectories as Parquet, one row per sample.

Layout of ``data/labels/``:

- ``v{N}_o{M}-{chunk:04d}.parquet``: the samples of the training scenarios
  ``chunk * P .. (chunk + 1) * P - 1`` of combination (N, M), P = ``label.trajectories_per_shard``;
- ``v{N}_o{M}-{chunk:04d}.json``: that shard's receipt, written after the Parquet file: its
  fingerprint, the sha256 of the Parquet file, its scenarios and per-trajectory statistics;
- ``summary.json``: the stage's summary (:func:`summarise`).

Every file there is a pure function of the scenarios and params, so a repeated or resumed run
that computes the same samples leaves the directory, and DVC's hash of it, unchanged. Wall times
are kept beside it, in ``{labels}.times/{shard}.json`` (not a stage output), and summed into the
stage's timing metrics (:func:`timing_summary`).

Shard schema (``LABEL_SCHEMA``), rows ordered by trajectory, then step:

===========  ==============================  ===============================================
column       type                            meaning
===========  ==============================  ===============================================
scenario_id  string                          the training scenario (data/scenarios/train.parquet)
step         int32                           t = 0..T'-1 within the trajectory (every k-th: ``label.keep_every``)
n_vehicles   int32                           N
n_obstacles  int32                           M
states       list<list<float64>[4]>          N rows [x, y, psi, v]: the state the expert saw
targets      list<list<float64>[3]>          N rows [x*, y*, psi*]
obstacles    list<list<float64>[3]>          M rows [x, y, r]
controls     list<list<list<float64>[2]>>    (H, N, 2): the whole plan; controls[0] is applied
status       string                          converged | acceptable | iteration_limit | failed | error
iterations   int32                           solver iterations
cost         float64                         J of the stored plan
message      string                          the solver's message where the solve failed, else ""
===========  ==============================  ===============================================

Chunking by combination and scenario index means a larger profile keeps a smaller one's complete
shards: scenario seeds depend only on (seed, split, N, M, index) (:mod:`multinav.data.scenarios`).
A shard is complete when its receipt exists, its fingerprint (the label-relevant params, the
labelling code's fingerprint and the shard's scenario ids and seeds) matches and the Parquet
file's sha256 is the one the receipt recorded: a truncated or altered file, or one that other
code labelled, is relabelled. Both files are written to a temporary name,
then renamed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from multinav.data.trajectories import ExpertTrajectory
from multinav.files import atomic_write
from multinav.world.scenarios import Scenario

LABEL_SCHEMA = pa.schema(
    [
        ("scenario_id", pa.string()),
        ("step", pa.int32()),
        ("n_vehicles", pa.int32()),
        ("n_obstacles", pa.int32()),
        ("states", pa.list_(pa.list_(pa.float64(), 4))),
        ("targets", pa.list_(pa.list_(pa.float64(), 3))),
        ("obstacles", pa.list_(pa.list_(pa.float64(), 3))),
        ("controls", pa.list_(pa.list_(pa.list_(pa.float64(), 2)))),
        ("status", pa.string()),
        ("iterations", pa.int32()),
        ("cost", pa.float64()),
        ("message", pa.string()),
    ]
)
SHARD_FORMAT = "multinav.labels/2"


@dataclass(frozen=True)
class ShardPlan:
    """One shard to write: its name, its scenarios ``(id, seed, Scenario)`` and fingerprint."""

    name: str
    combination: str
    scenarios: tuple[tuple[str, int, Scenario], ...]
    fingerprint: str

    @property
    def parquet(self) -> str:
        return f"{self.name}.parquet"

    @property
    def receipt(self) -> str:
        return f"{self.name}.json"


def plan_shards(
    scenarios: list[tuple[str, int, Scenario]], per_shard: int, settings: dict
) -> list[ShardPlan]:
    """Group scenarios by combination (in file order) and chunk each group into shards.

    ``settings`` is everything besides the scenarios that determines the labels (world, expert and
    the label block's rollout fields); it enters every shard's fingerprint.
    """
    settings_digest = json.dumps(settings, sort_keys=True, default=str)
    groups: dict[str, list[tuple[str, int, Scenario]]] = {}
    for row in scenarios:
        groups.setdefault(row[2].key, []).append(row)
    plans = []
    for key, rows in groups.items():
        for chunk, start in enumerate(range(0, len(rows), per_shard)):
            members = tuple(rows[start : start + per_shard])
            ident = json.dumps([[sid, int(seed)] for sid, seed, _ in members])
            digest = hashlib.sha256(f"{SHARD_FORMAT}\n{settings_digest}\n{ident}".encode()).hexdigest()
            plans.append(ShardPlan(f"{key}-{chunk:04d}", key, members, digest[:32]))
    return plans


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_receipt(directory: Path, plan: ShardPlan) -> dict | None:
    """The shard's receipt if the shard is complete, current and intact, else ``None``."""
    receipt, parquet = directory / plan.receipt, directory / plan.parquet
    if not (receipt.exists() and parquet.exists()):
        return None
    try:
        data = json.loads(receipt.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if data.get("fingerprint") != plan.fingerprint:
        return None
    return data if data.get("sha256") == file_sha256(parquet) else None


def trajectories_to_table(trajectories: list[ExpertTrajectory]) -> pa.Table:
    cols: dict[str, list] = {name: [] for name in LABEL_SCHEMA.names}
    for traj in trajectories:
        s = traj.n_samples
        n, m = traj.states.shape[1], traj.obstacles.shape[0]
        cols["scenario_id"] += [traj.scenario_id] * s
        steps = range(0, s * traj.stride, traj.stride)  # label.keep_every: the steps kept
        cols["step"] += list(steps)
        cols["n_vehicles"] += [n] * s
        cols["n_obstacles"] += [m] * s
        cols["states"] += traj.states.tolist()
        cols["targets"] += [traj.targets.tolist()] * s
        cols["obstacles"] += [traj.obstacles.tolist()] * s
        cols["controls"] += traj.controls.tolist()
        cols["status"] += list(traj.status)
        cols["iterations"] += traj.iterations.tolist()
        cols["cost"] += traj.cost.tolist()
        errors = dict(_split_message(msg) for msg in traj.messages)
        cols["message"] += [errors.get(t, "") for t in steps]
    return pa.table(cols, schema=LABEL_SCHEMA)


def _split_message(message: str) -> tuple[int, str]:
    """``"step 7: text"`` (as :func:`rollout_expert` records errors) -> ``(7, "text")``."""
    head, _, text = message.partition(": ")
    return int(head.removeprefix("step ")), text


def trajectory_stats(traj: ExpertTrajectory) -> dict:
    failures = sum(status in ("failed", "error") for status in traj.status)
    return {
        "scenario_id": traj.scenario_id,
        "samples": traj.n_samples,
        "failures": failures,
        "iteration_limit": sum(status == "iteration_limit" for status in traj.status),
        "success": traj.success,
        "stopped_early": traj.stopped_early,
        "mean_cost": float(traj.cost.mean()),
    }


def times_dir(directory: Path) -> Path:
    """Where the wall times of the shards in ``directory`` are kept: beside it, not in it."""
    return directory.with_name(f"{directory.name}.times")


def write_shard(directory: Path, plan: ShardPlan, trajectories: list[ExpertTrajectory]) -> dict:
    """Write the shard's Parquet file, its wall times, then its receipt (the completion marker);
    returns the receipt."""
    table = trajectories_to_table(trajectories)
    parquet = directory / plan.parquet
    atomic_write(parquet, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    sha = file_sha256(parquet)
    timing = {"sha256": sha, "samples": [t.n_samples for t in trajectories],
              "seconds": [float(t.seconds.sum()) for t in trajectories]}
    times = times_dir(directory)
    times.mkdir(parents=True, exist_ok=True)
    atomic_write(times / plan.receipt, lambda tmp: tmp.write_text(json.dumps(timing)))
    receipt = {
        "format": SHARD_FORMAT,
        "fingerprint": plan.fingerprint,
        "sha256": sha,
        "combination": plan.combination,
        "rows": table.num_rows,
        "scenarios": [sid for sid, _, _ in plan.scenarios],
        "trajectories": [trajectory_stats(t) for t in trajectories],
    }
    text = json.dumps(receipt, indent=1)
    atomic_write(directory / plan.receipt, lambda tmp: tmp.write_text(text))
    return receipt


def summarise(receipts: list[dict], solver: str) -> dict:
    """Per combination and in total: trajectories, samples, the shares of failed and
    iteration-limited solves and the expert's own goal-reaching rate.

    A function of the receipts alone, so a rerun that finds every shard complete rewrites the same
    summary (and DVC sees an unchanged output)."""

    def block(trajs: list[dict]) -> dict:
        samples = sum(t["samples"] for t in trajs)
        return {
            "trajectories": len(trajs),
            "samples": samples,
            "failure_share": sum(t["failures"] for t in trajs) / max(samples, 1),
            "iteration_limit_share": sum(t["iteration_limit"] for t in trajs) / max(samples, 1),
            "goal_rate": sum(t["success"] for t in trajs) / max(len(trajs), 1),
        }

    by_combo: dict[str, list[dict]] = {}
    for receipt in receipts:
        by_combo.setdefault(receipt["combination"], []).extend(receipt["trajectories"])
    everything = [t for trajs in by_combo.values() for t in trajs]
    total = block(everything)
    total["solver"] = solver
    return {"total": total, "combinations": {k: block(v) for k, v in sorted(by_combo.items())}}


def timing_summary(directory: Path, receipts: list[dict], names: list[str], n_jobs: int) -> dict:
    """Solver ms per step, per combination and in total, from the wall times kept beside the
    shards (those of shards whose current file they timed); the total also gives the throughput
    on ``n_jobs`` workers, independent of how much of the set a run resumed."""
    spent: dict[str, list[float]] = {}
    for name, receipt in zip(names, receipts):
        try:
            timing = json.loads((times_dir(directory) / f"{name}.json").read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if timing.get("sha256") == receipt["sha256"]:
            totals = spent.setdefault(receipt["combination"], [0.0, 0.0])
            totals[0] += sum(timing["seconds"])
            totals[1] += sum(timing["samples"])

    def block(seconds: float, samples: float) -> dict:
        return {"ms_per_step": 1e3 * seconds / max(samples, 1), "solver_seconds": seconds,
                "timed_samples": int(samples)}

    seconds = sum(s for s, _ in spent.values())
    samples = sum(n for _, n in spent.values())
    total = {**block(seconds, samples), "n_jobs": n_jobs}
    if seconds > 0:
        total["samples_per_hour"] = 3600 * samples / seconds * n_jobs
    return {"total": total, "combinations": {k: block(*v) for k, v in sorted(spent.items())}}


def label_files(directory: Path) -> list[Path]:
    """The shard Parquet files of a label directory, in name order."""
    return sorted(Path(directory).glob("v*_o*-*.parquet"))


def labels_digest(directory: Path) -> str:
    """sha256 over the shard files' names and bytes: the identity of a label set."""
    digest = hashlib.sha256()
    for path in label_files(directory):
        digest.update(path.name.encode())
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


class LabelError(ValueError):
    """A label folder that cannot be read: the message names the file and the remedy."""


def read_label_table(directory: Path) -> pa.Table:
    files = label_files(directory)
    if not files:
        raise LabelError(f"{directory}: no label shards (v*_o*-*.parquet); run `dvc repro label`")
    tables = []
    for path in files:
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowInvalid) as err:
            raise LabelError(f"{path}: unreadable label shard ({err}); `dvc repro label` relabels "
                             "it") from err
        if not table.schema.equals(LABEL_SCHEMA, check_metadata=False):
            raise LabelError(f"{path}: not a label shard (schema differs from LABEL_SCHEMA); `dvc repro "
                             "label` relabels it")
        tables.append(table)
    return pa.concat_tables(tables)


def fixed_lists(column: pa.ChunkedArray, rows: int, shape: tuple[int, ...]) -> np.ndarray:
    """A nested list column whose rows all have ``shape`` -> float array (rows, *shape)."""
    flat = column
    for _ in shape:
        flat = pc.list_flatten(flat)
    return np.asarray(flat.to_numpy(), dtype=float).reshape(rows, *shape)
