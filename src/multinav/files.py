"""Atomic file writes: a reader, or a run killed halfway, sees the old file or the new one, never
part of one. The content goes to a temporary name beside the target, which is then renamed."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` fills a temporary file that then replaces ``path`` (folders are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(path: str | Path, content: Any, significant: int | None = None) -> Path:
    """``content`` as indented JSON with a final newline, atomically; with ``significant``, every
    float rounded to that many significant digits (metrics: the precision they mean, so that float
    noise in the last bits on another machine leaves the file as it was)."""
    if significant is not None:
        content = rounded(content, significant)
    text = json.dumps(content, indent=2) + "\n"
    return atomic_write(path, lambda tmp: tmp.write_text(text))


METRIC_DIGITS = 6
"""Significant digits of every stored metric."""


def rounded(content: Any, significant: int) -> Any:
    """``content`` with every float (in any nesting of dicts and lists) rounded to ``significant``
    significant digits; ints, bools, strings and None unchanged."""
    if isinstance(content, float):
        return float(f"{content:.{significant}g}") if math.isfinite(content) else content
    if isinstance(content, dict):
        return {key: rounded(value, significant) for key, value in content.items()}
    if isinstance(content, list | tuple):
        return [rounded(value, significant) for value in content]
    return content
