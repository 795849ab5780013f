# Two entry points for a fresh machine:  `make repro` (pipeline)  and  `make test` (tests).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# Single-threaded BLAS/OpenMP: reproducible numbers across joblib workers, no oversubscription.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
# The scale `make repro` runs at: profiles/$(PROFILE).yaml, applied to runs/$(PROFILE)/params.yaml.
PROFILE ?= default
# Let Python cache bytecode in the venv (an unset cache recompiles torch and mlflow every run).
unexport PYTHONDONTWRITEBYTECODE

.PHONY: env repro test lint bench clean-env

$(BIN)/.installed: pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# --no-compile: a module gets its bytecode when first imported, not every module of every package
	$(BIN)/pip install -q --no-compile -c requirements.lock -e '.[dev]'
	touch $@

env: $(BIN)/.installed

# The profile runs in runs/$(PROFILE)/, a git worktree the repository ignores: the committed run at
# the root (params.yaml, dvc.lock, reports/) is never written. The run is committed there, on a
# detached HEAD, so that `dvc exp` in runs/$(PROFILE) compares against it.
repro: env
	$(BIN)/multinav checkout $(PROFILE)
	cd runs/$(PROFILE) && PATH="$(CURDIR)/$(BIN):$$PATH" multinav repro --commit

# One pytest worker per CPU (pytest-xdist); each test file stays on one worker, so its module
# fixtures are built once.
test: env
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/python -m pytest -n auto --dist loadfile

lint: env
	$(BIN)/ruff check src pipeline tests bench

clean-env:
	rm -rf $(VENV)
