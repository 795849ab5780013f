"""The embedded default profile for tests, whatever profile the committed params.yaml holds."""

import shutil
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def default_params_file(directory: Path) -> Path:
    """``directory/params.yaml``: the repository's params.yaml at the embedded default profile.

    The committed params.yaml may hold another profile (the one its committed report was run at);
    tests start from the default scale, whatever that is.
    """
    from multinav.profiles import apply_profile

    path = Path(directory) / "params.yaml"
    shutil.copy(REPO / "params.yaml", path)
    apply_profile("default", path, REPO / "profiles")
    return path


def default_params_raw(directory: Path) -> dict:
    """The default-profile params as a plain mapping, to override and write back."""
    return yaml.safe_load(default_params_file(directory).read_text())
