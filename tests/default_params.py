"""The embedded default profile for tests, whatever profile the committed params.yaml holds."""

import shutil
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def default_params_file(directory: Path) -> Path:
    """``directory/params.yaml``: the repository's params.yaml at the embedded default profile, every
    architecture with the shared ``model`` settings.

    The committed params.yaml may hold another profile and per-architecture options (those its
    committed report was run with); tests start from the default scale and the paper's models.
    """
    from multinav.profiles import apply_profile, round_trip_yaml

    path = Path(directory) / "params.yaml"
    shutil.copy(REPO / "params.yaml", path)
    apply_profile("default", path, REPO / "profiles")
    yaml_rt = round_trip_yaml()
    raw = yaml_rt.load(path)
    for overrides in raw["architectures"].values():
        overrides.clear()
    yaml_rt.dump(raw, path)
    return path


def default_params_raw(directory: Path) -> dict:
    """The default-profile params as a plain mapping, to override and write back."""
    return yaml.safe_load(default_params_file(directory).read_text())
