"""Scale profiles: overlays of params.yaml kept in ``profiles/{name}.yaml``.

A profile names only the keys that set the scale of a run (scenario counts, trajectory length,
epochs, ...). ``multinav profile NAME`` merges it into params.yaml in place (nested mappings key by
key; lists, scalars and scenario grids replace) and sets ``profile: NAME``; comments and the order of keys
survive. ``profiles/default.yaml`` holds the embedded default's values of the same keys, so any
profile can be switched back. The merged file is validated before it is written: a bad profile
leaves params.yaml as it was.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML

from multinav.params import ConfigError, parse_params
from multinav.world.combinations import is_combination_key


def round_trip_yaml() -> YAML:
    """The YAML reader and writer of params files: comments, key order and layout survive a load
    and a dump."""
    y = YAML()
    y.preserve_quotes = True
    y.width = 120
    y.indent(mapping=2, sequence=4, offset=2)
    y.representer.add_representer(type(None), lambda r, _: r.represent_scalar("tag:yaml.org,2002:null", "null"))
    return y


def available(profiles_dir: Path) -> list[str]:
    return sorted(p.stem for p in profiles_dir.glob("*.yaml"))


def _is_grid(value: Mapping) -> bool:
    """A scenario grid ``{v{N}_o{M}: count}``: a profile's grid replaces the whole grid."""
    return bool(value) and all(map(is_combination_key, value))


def _merge(target: Any, overlay: Mapping[str, Any], path: str = "") -> list[str]:
    """Merge ``overlay`` into the ruamel mapping ``target``; returns the dotted keys it set."""
    changed = []
    for key, value in overlay.items():
        name = f"{path}{key}"
        if isinstance(value, Mapping) and isinstance(target.get(key), Mapping) and not _is_grid(value):
            changed += _merge(target[key], value, f"{name}.")
        else:
            if target.get(key) != value:
                changed.append(name)
            target[key] = value
    return changed


def apply_profile(
    name: str, params_path: str | Path = "params.yaml", profiles_dir: str | Path = "profiles"
) -> list[str]:
    """Merge ``profiles/{name}.yaml`` into ``params_path``; returns the keys whose value changed."""
    params_path, profiles_dir = Path(params_path), Path(profiles_dir)
    source = profiles_dir / f"{name}.yaml"
    if not source.is_file():
        raise ConfigError(f"unknown profile {name!r}; available: {', '.join(available(profiles_dir)) or 'none'}")
    y = round_trip_yaml()
    overlay = y.load(source.read_text()) or {}
    if not isinstance(overlay, Mapping):
        raise ConfigError(f"{source}: a profile must be a mapping of params blocks")
    document = y.load(params_path.read_text())
    changed = _merge(document, {**overlay, "profile": name})
    buffer = io.StringIO()
    y.dump(document, buffer)
    text = buffer.getvalue()
    import yaml

    parse_params(yaml.safe_load(text), f"{params_path} with profile {name}")
    params_path.write_text(text)
    return changed
