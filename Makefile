# Set-up and everyday commands. See README.md.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# torch is installed before the project so that its build can be chosen:
#   CPU-only:  make install TORCH_INDEX=URL   (URL: an index of CPU wheels, e.g. PyTorch's)
#   NVIDIA:    make install                   (the default Linux wheel is the CUDA build)
# pip's own configured index serves everything else; TORCH_INDEX is only added to it.
TORCH_SPEC  ?= torch==2.13.0
TORCH_INDEX ?=
# The default suite runs in this many processes (pytest-xdist), one test file at a time in
# each, so that a file's Ray and other module fixtures stay its own. Its tests spend much of
# their time waiting on processes they start (Ray, servers, `lander` commands), so two
# processes on two cores take about half the time of one. TEST_WORKERS=0: one process.
TEST_WORKERS ?= 2

.PHONY: install system-deps quickstart test lint format bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip setuptools wheel

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install "$(TORCH_SPEC)" $(if $(TORCH_INDEX),--extra-index-url $(TORCH_INDEX),)
	$(BIN)/pip install -e ".[dev]"
	touch $@

install: $(VENV)/.installed

# System packages for the browser and scale-out tests (Chromium, PostgreSQL); needs root
# or sudo. Without them those tests skip with one reason line.
system-deps:
	bash .ci/system-deps.sh

quickstart: install
	$(BIN)/lander quickstart

test: install
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile

lint: install  # ruff, mypy, and the layering contract (import-linter)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: install
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/dqn_throughput.py
	$(BIN)/python benchmarks/sweep_overhead.py
	$(BIN)/python benchmarks/guidance.py
	$(BIN)/python benchmarks/eqlm_update.py
	$(BIN)/python benchmarks/weight_change.py
	$(BIN)/python benchmarks/dqn_vs_ppo.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
