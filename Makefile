# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# eltrack alone for the demo; with the dev tools and the URDF extra (Pinocchio, about 800 MB)
# for the tests, which install both.
CORE := $(VENV)/.eltrack-core
STAMP := $(VENV)/.eltrack-installed

.PHONY: install demo test lint format bench results clean

# uv installs into the venv: the same resolution as pip, in about 8 s instead of 47 s for the
# test extras (Pinocchio and its robots are large wheels; uv fetches and links them in
# parallel). pip stays in the venv for the user.
INSTALL := $(BIN)/uv pip install -q --python $(BIN)/python

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check 'uv>=0.5'

$(CORE): pyproject.toml | $(BIN)/python
	$(INSTALL) -e .
	touch $(CORE)

$(STAMP): pyproject.toml | $(BIN)/python
	$(INSTALL) -e '.[dev,urdf]'
	touch $(STAMP) $(CORE)

install: $(STAMP)

demo: $(CORE)
	$(BIN)/eltrack reproduce

test: install
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

format: install
	$(BIN)/ruff format src tests benchmarks examples
	$(BIN)/ruff check --fix src tests benchmarks examples

bench: install
	$(BIN)/python benchmarks/bench_paper.py

# Every controller on every built-in scenario and the sweeps: the tables of docs/results.md.
results: install
	$(BIN)/python benchmarks/results.py

clean:
	rm -rf out build dist .pytest_cache
