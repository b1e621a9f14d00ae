# Two commands on a fresh machine:  make demo  /  make test
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test install clean paper

$(BIN)/launchopt: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(BIN)/launchopt

install: $(BIN)/launchopt

demo: install
	$(BIN)/launchopt simulate problems/paper/dumbbell.yaml --json out/dumbbell.json --plot out/dumbbell.png

test: install
	$(BIN)/python -m pytest

paper: install
	$(BIN)/python scripts/paper_table.py > problems/paper/COMPARISON.md

clean:
	rm -rf $(VENV) out .pytest_cache
