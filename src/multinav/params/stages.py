"""The stage contract: the params keys each stage reads, and the view that lets it read no other.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from multinav.params.base import Block, ConfigError
from multinav.params.loading import load_params
from multinav.params.model import ModelParams
from multinav.params.root import Params

BLOCKS = tuple(Params.model_fields)

EXECUTION_KEYS = ("evaluate.n_jobs", "evaluate.batch_size", "evaluate.chunk_scenes", "label.n_jobs",
                  "label.backend", "label.scheduler_address", "mine.n_jobs")  # fmt: skip
"""Keys that decide how a stage's work runs (worker processes, scenes stepped together, scenes
per policy call), never its result (the tests compare results across them): any stage reads them
without declaring them, so changing one reruns nothing."""

EVALUATION = ("evaluate.max_steps", "evaluate.stop_window", "evaluate.stop_tolerance",
              "evaluate.position_tolerance", "evaluate.angle_tolerance")  # fmt: skip
"""The evaluate keys that decide an episode and its outcome."""
SELECTION = ("evaluate.combinations", "evaluate.scenarios_per_combination", "evaluate.step_efficiency")
"""The evaluate keys that choose which episodes run."""

STAGE_PARAMS: dict[str, tuple[str, ...]] = {
    "validate": BLOCKS,
    "sample": ("sample",),
    "label": ("world", "expert", "label"),
    "mine": ("mine", "sample.seed", "sample.collision_mode", "sample.layout", "sample.train", "world", "expert",
             "label", "train", "model", "architectures.{arch}", "evaluate.max_steps", "evaluate.stop_window",
             "evaluate.stop_tolerance", "scale.fixed", "scale.growing"),
    "train": ("train", "model", "architectures.{arch}", "world.pedal_max", "world.steer_max", "mine.enabled",
              "mine.architectures"),
    "evaluate": (*EVALUATION, *SELECTION, "world"),
    "evaluate_reference": (*EVALUATION, *SELECTION, "world"),  # the same script for the released checkpoint and pursuit
    "curve": (*EVALUATION, *SELECTION, "world"),
    "study": ("sample.train", "label.keep_every", "train", "report.shift_scenarios"),
    "headline": (),
    "runtime": ("runtime", "expert", "world"),
    "sample_scale": ("sample.seed", "sample.layout", "scale"),
    "scale": ("scale", *EVALUATION[1:], "world"),  # the grid sets the step budget and the selection itself
    "scale_reference": ("scale", *EVALUATION[1:], "world"),
    "report": ("report", "train", "model", "architectures", "world", "sample.train", "label.steps",
               "expert.horizon", "expert.solver", "evaluate.max_steps"),
    "explorer": ("report.figure_combination", "report.figure_index", "report.attention_combination",
                 "report.attention_index", *EVALUATION, "world"),
}  # fmt: skip
"""The dotted params keys each stage reads: what dvc.yaml declares for it (a test compares the
two), and all :func:`load_stage_params` lets it read."""


class UndeclaredParamsError(AttributeError):
    """A stage read a params key that dvc.yaml does not declare for it (a change would not rerun it)."""


def _covered(key: str, declared: tuple[str, ...]) -> bool:
    return any(key == d or key.startswith(d + ".") for d in declared)


def _whole(block: BaseModel, key: str, readable: tuple[str, ...]) -> bool:
    """Whether every field of ``block`` (at dotted ``key``) is readable: the block itself is then."""
    return all(_covered(f"{key}.{name}", readable)
               or (isinstance(value, BaseModel) and _whole(value, f"{key}.{name}", readable))
               for name, value in block)  # fmt: skip


class StageParams:
    """A read-only view of :class:`Params` through which a stage reads only its declared keys
    (:data:`STAGE_PARAMS`) and the :data:`EXECUTION_KEYS`: reading any other raises
    :class:`UndeclaredParamsError`, so a stage cannot depend on a key whose change DVC would not
    see. A block all of whose keys are readable is itself (its methods included); a method of a
    block read in part (``model_dump()``) counts as reading the whole block. A key that the stage
    replaces (:meth:`model_copy`) is readable in the copy: its value no longer comes from the file."""

    def __init__(self, value: Block, stage: str, declared: tuple[str, ...], path: str = ""):
        self._value, self._stage, self._declared, self._path = value, stage, declared, path

    def _readable(self, key: str) -> bool:
        return _covered(key, self._declared) or _covered(key, EXECUTION_KEYS)

    def _undeclared(self, key: str, verb: str = "reads") -> UndeclaredParamsError:
        return UndeclaredParamsError(
            f"stage {self._stage} {verb} params key {key}, which it does not declare "
            f"(multinav.params.stages.STAGE_PARAMS and dvc.yaml: {', '.join(self._declared)})"
        )

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        value = getattr(self._value, name)
        key = f"{self._path}.{name}" if self._path else name
        whole = isinstance(value, BaseModel) and _whole(value, key, self._declared + EXECUTION_KEYS)
        if self._readable(key) or whole:
            return value
        if isinstance(value, BaseModel | dict) and any(d.startswith(key + ".") for d in self._declared):
            return StageParams(value, self._stage, self._declared, key)
        raise self._undeclared(key)

    def __getitem__(self, name: str):
        """An entry of a dict-valued key (``architectures.gain``), under the same rule."""
        if not isinstance(self._value, dict):
            raise TypeError(f"params key {self._path} is not a mapping")
        key = f"{self._path}.{name}"
        if not self._readable(key):
            raise self._undeclared(key)
        return self._value[name]

    # Params' own helpers, reading through the view (so the keys they read must be declared)
    mine_expert = Params.mine_expert
    mine_arena = Params.mine_arena
    mine_layout = Params.mine_layout

    def model_for(self, arch: str) -> ModelParams:
        for key in ("model", f"architectures.{arch}"):
            if not self._readable(key):
                raise self._undeclared(key)
        return self._value.model_for(arch)

    def model_copy(self, *, update: dict[str, Any]):
        """A copy with the keys in ``update`` replaced, seen through a view in which they are
        readable; the block itself when that makes every key of it readable."""
        replaced = tuple(f"{self._path}.{key}" if self._path else key for key in update)
        copy = self._value.model_copy(update=update)
        declared = self._declared + replaced
        if self._path and _whole(copy, self._path, declared + EXECUTION_KEYS):
            return copy
        return StageParams(copy, self._stage, declared, self._path)


def load_stage_params(path: str | Path, stage: str, **names: str) -> Params:
    """:func:`load_params` for a stage entry point, seen through :class:`StageParams` (``names``
    fill the templates of :data:`STAGE_PARAMS`, e.g. ``arch``): on bad params, one line on stderr
    naming the stage and every problem, and exit code 2, before the stage touches anything. The
    process then computes on ``OMP_NUM_THREADS`` threads, 1 unless set (:mod:`multinav.threads`)."""
    from multinav.threads import hold_threads

    try:
        hold_threads()
        params = load_params(path, complete=True)
    except (ConfigError, ValueError) as err:
        print(f"{stage}: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    declared = tuple(key.format(**names) for key in STAGE_PARAMS[stage])
    return StageParams(params, stage, declared)  # type: ignore[return-value]
