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
