import os
from pathlib import Path

import pytest
from default_params import REPO, default_params_file

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@pytest.fixture
def repo_root() -> Path:
    return REPO


@pytest.fixture
def params_file(tmp_path) -> Path:
    return default_params_file(tmp_path)


LONGEST = "test_readme_commands.py"
"""The file of the longest test (about 6 min on one worker): collected first, so that with
``--dist loadfile`` (files handed to the workers in collection order) it runs beside the rest
instead of after it."""


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: Path(str(item.fspath)).name != LONGEST)  # stable: the rest keep their order
