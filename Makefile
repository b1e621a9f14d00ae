# Two commands on a fresh machine:  make demo  /  make test
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test install clean paper check bench lint

$(BIN)/launchopt: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(BIN)/launchopt

install: $(BIN)/launchopt

demo: install
	$(BIN)/launchopt solve problems/dumbbell_min_pulse.yaml --json out/dumbbell_min_pulse.json --plot out/dumbbell_min_pulse.png

test: install
	$(BIN)/python -m pytest

paper: install
	$(BIN)/python scripts/paper_table.py > problems/paper/COMPARISON.md

lint: install
	$(BIN)/python -m pip install --quiet -e '.[lint]'
	$(BIN)/ruff check src tests benchmarks scripts

check: install
	$(BIN)/launchopt check problems

bench: install
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/bench_simulate.py --profile
	$(BIN)/python benchmarks/bench_optimize.py
	$(BIN)/python benchmarks/bench_sweep.py
	$(BIN)/python benchmarks/bench_dispersion.py

clean:
	rm -rf $(VENV) out .pytest_cache
