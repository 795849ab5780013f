"""Atomic file writes: a reader, or a run killed halfway, sees the old file or the new one, never
part of one. The content goes to a temporary name beside the target, which is then renamed."""

from __future__ import annotations

import json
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


def write_json(path: str | Path, content: Any) -> Path:
    """``content`` as indented JSON with a final newline, atomically."""
    text = json.dumps(content, indent=2) + "\n"
    return atomic_write(path, lambda tmp: tmp.write_text(text))
