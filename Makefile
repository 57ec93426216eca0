# `make demo` and `make test` set everything up themselves: a .venv with the package and
# the pinned versions in constraints.txt. Nothing here needs a GPU.
#
# PyTorch (used by the tests' Stable-Baselines3 checks, and by training): a plain
# `pip install torch` on Linux fetches a multi-GB CUDA build. So before anything else we take,
# in order: a wheel already on this machine's pip find-links (no download), the CPU build from
# PyTorch's own index when there is no NVIDIA GPU on Linux, or else the default build from pip's
# configured index. torch alone, without its dependencies: the next step brings those from pip's
# configured index, with everything else. pip would compile all it installs to bytecode, on one
# core (~75 s of CPU for ~18,800 files, most of which nothing here imports): we have it skip that,
# and let Python write the bytecode of each module as it is first imported (~20 s for the ~4,700
# the tests import), even where the environment says not to (PYTHONDONTWRITEBYTECODE, as in some
# CI images; without bytecode every process would compile its imports again, ~10 s each).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH := $(shell sed -n 's/^torch==//p' constraints.txt)
PIP := $(BIN)/python -m pip --disable-pip-version-check
unexport PYTHONDONTWRITEBYTECODE

# The tests run on every core (pytest-xdist; a worker out of tests takes half of another's, as
# their lengths vary from 0.01 s to 30 s): `make test TEST_WORKERS=0` runs them in this one
# process instead, e.g. beside training runs that hold the other cores.
TEST_WORKERS ?= auto

.PHONY: demo test test-all bench clean

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else "snapshotrl needs Python >= 3.10, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c "import torch" 2>/dev/null \
	  || $(PIP) install --quiet --no-compile --no-index --no-deps "torch==$(TORCH)" 2>/dev/null \
	  || { [ "$$(uname -s)" = Linux ] && ! command -v nvidia-smi >/dev/null 2>&1 \
	       && $(PIP) install --quiet --no-compile --no-deps "torch==$(TORCH)" --index-url https://download.pytorch.org/whl/cpu; } \
	  || true  # otherwise the next line takes PyPI's build
	$(PIP) install --quiet --no-compile -c constraints.txt -e ".[test]"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/snapshotrl demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m ""

bench: $(STAMP)
	$(BIN)/python benchmarks/snapshot_cost.py
	$(BIN)/python benchmarks/wrapper_overhead.py

clean:
	rm -rf $(VENV) snapshots.npz .pytest_cache
