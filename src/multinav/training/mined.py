"""The mined samples as training data: what ``train@{arch}`` reads of ``mine@{source}``'s folder.

Kept apart from :mod:`multinav.mining`, which runs the rounds (closed loop, expert): the
``train`` stages depend on this module and not on the code that produced the samples.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from multinav.files import write_json
from multinav.params import MineParams

if TYPE_CHECKING:
    from multinav.training.dataset import ImitationSet

SUMMARY = "summary.json"


def write_unmined(directory: str | Path) -> dict:
    """The summary of a ``mine@{arch}`` that is off: no rounds. Imports no torch, so a stage that
    is off costs its start-up alone."""
    summary = {"mined": False, "rounds": []}
    write_json(Path(directory) / SUMMARY, summary)
    return summary


def mined_samples(directory: str | Path, seed: int, *, teacher: str, bounds: tuple[float, float]
                  ) -> tuple[ImitationSet | None, str]:  # fmt: skip
    """The samples of every round ``mine@{arch}`` completed in ``directory`` (its summary lists
    them) as one imitation set with ``teacher``'s targets (:func:`mined_set`), and their content
    hash; ``(None, "")`` when there are none."""
    directory = Path(directory)
    summary = directory / SUMMARY
    rounds = json.loads(summary.read_text()).get("rounds", []) if summary.is_file() else []
    return mined_set([directory / entry["file"] for entry in rounds], seed, teacher=teacher, bounds=bounds)


def mined_set(files: list[Path], seed: int, *, teacher: str, bounds: tuple[float, float]
              ) -> tuple[ImitationSet | None, str]:  # fmt: skip
    """The samples of the round files ``files`` as one imitation set, and their content hash.

    Their targets are ``teacher``'s (``train.teacher``, :func:`~multinav.training.imitation_set.with_teacher`),
    as the labels' are: with ``original`` the mined states, too, are imitated with the released
    checkpoint's controls (the distillation test at the states near the learner's own contacts).
    The hash is the files'; the teacher is in the labels' hash it is joined with."""
    from multinav.training.imitation_set import imitation_set_from_table, with_teacher

    if not files:
        return None, ""
    digest = hashlib.sha256(b"".join(hashlib.sha256(f.read_bytes()).digest() for f in files)).hexdigest()
    tables = [t for t in map(pq.read_table, files) if t.num_rows]
    if not tables:  # rounds without a single contact
        return None, digest
    extra, _ = imitation_set_from_table(pa.concat_tables(tables), seed=seed + len(files))
    return with_teacher(extra, teacher, bounds), digest


def mined_source(mine: MineParams, arch: str) -> str | None:
    """The architecture whose mined samples ``train@{arch}`` adds: its own, or None when mining is
    off or that architecture does not mine (``mine.architectures``)."""
    return arch if mine.enabled and arch in mine.architectures else None


def combined_hash(data_hash: str, mined_hash: str) -> str:
    """The training data's hash: the labels' alone, or the labels' with the mined samples'."""
    return data_hash if not mined_hash else hashlib.sha256(f"{data_hash}+{mined_hash}".encode()).hexdigest()
