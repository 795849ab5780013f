"""Combinations of vehicles and obstacles: the one home of their ``v{N}_o{M}`` keys.

Params, file names and metrics name a combination by its key; :func:`combination_key` builds it,
:func:`combination_counts` parses it and :func:`combination_order` sorts by it (vehicles, then
obstacles). Nothing else spells or splits a key.
"""

from __future__ import annotations

import re


def combination_key(vehicles: int, obstacles: int) -> str:
    """The ``v{N}_o{M}`` name of a combination, as params, file names and metrics keys spell it."""
    return f"v{vehicles}_o{obstacles}"


COMBINATION_KEY = re.compile(r"v([0-9]+)_o([0-9]+)")


def is_combination_key(key: object) -> bool:
    """Whether ``key`` spells a combination, ``v{N}_o{M}``."""
    return COMBINATION_KEY.fullmatch(str(key)) is not None


def combination_counts(key: str) -> tuple[int, int]:
    """(vehicles, obstacles) of a ``v{N}_o{M}`` key; its sort order (vehicles, then obstacles)."""
    match = COMBINATION_KEY.fullmatch(key)
    if match is None:
        raise ValueError(f"{key!r} is not a combination key v{{vehicles}}_o{{obstacles}}")
    return int(match.group(1)), int(match.group(2))


def combination_order(keys) -> list[str]:
    """``v{N}_o{M}`` keys sorted by vehicles, then obstacles."""
    return sorted(keys, key=combination_counts)
