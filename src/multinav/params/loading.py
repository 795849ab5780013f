"""Reading ``params.yaml``: strict YAML, validation into :class:`~multinav.params.root.Params`, and
one error naming every bad key.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from multinav.params.base import ConfigError
from multinav.params.root import Params


def _format(err: ValidationError, source: str) -> str:
    lines = [f"{source}: invalid parameters"]
    for e in err.errors():
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        if e["loc"]:
            lines.append(f"  {'.'.join(str(p) for p in e['loc'])}: {msg}")
        else:  # the checks across blocks: each problem names its own keys
            lines.extend(f"  {problem}" for problem in msg.split("\n"))
    return "\n".join(lines)


def parse_params(raw: dict[str, Any], source: str = "params") -> Params:
    """Validate a parsed ``params.yaml`` mapping; raises :class:`ConfigError`."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of blocks, got {type(raw).__name__}")
    try:
        # JSON mode: YAML lists may fill tuple fields, while strict typing still rejects
        # "20" for an int or 1 for a bool.
        return Params.model_validate_json(json.dumps(raw))
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None


OVERRIDE_MAPS = ("architectures",)
"""Blocks of per-entry overrides, in which an unstated key means "inherit", not "the default"."""


def unstated_keys(raw: dict[str, Any], params: Params) -> dict[str, Any]:
    """The keys of ``params`` that ``raw`` leaves to their defaults (dotted paths; inside
    :data:`OVERRIDE_MAPS` only the entries themselves count), with those defaults."""

    def walk(full: dict, given: Any, path: str) -> dict[str, Any]:
        missing = {}
        for key, value in full.items():
            dotted = f"{path}.{key}" if path else key
            if not isinstance(given, dict) or key not in given:
                missing[dotted] = value
            elif isinstance(value, dict) and path not in OVERRIDE_MAPS:
                missing |= walk(value, given[key], dotted)
        return missing

    return walk(params.model_dump(mode="json"), raw, "")


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one
    silently: a grid listing ``v1_o0`` twice would lose a count)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice in one mapping", key_node.start_mark)  # fmt: skip
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_params(path: str | Path = "params.yaml", complete: bool = False) -> Params:
    """Read and validate ``params.yaml``. With ``complete`` (the pipeline's own reads) every key
    must be written out: DVC tracks the values the file states, so a key left to its default
    would not rerun a stage when the default changed."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such parameter file")
    with path.open() as f:
        try:
            raw = yaml.load(f, Loader=_UniqueKeyLoader)
        except yaml.constructor.ConstructorError as err:
            raise ConfigError(f"{path}: line {err.problem_mark.line + 1}: {err.problem}") from None
    params = parse_params(raw, str(path))
    missing = unstated_keys(raw, params) if complete else {}
    if missing:
        lines = [f"{path}: keys not written out (DVC sees only stated values; write each with its value)"]
        lines += [f"  {key}: not stated (default {json.dumps(value)})" for key, value in missing.items()]
        raise ConfigError("\n".join(lines))
    return params
