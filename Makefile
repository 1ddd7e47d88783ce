# Two entry points: `make demo` and `make test`. Both create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all lint fuzz clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip >/dev/null

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e '.[dev,ray]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/psp demo --out demo-workspace

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python benchmarks/results_table.py --check

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

test-all: $(STAMP) lint
	$(BIN)/python -m pytest -q -m ''

# The long property-based fuzz of every reader (maps, replays, zips, score tables): not part of `make test`.
fuzz: $(STAMP)
	$(BIN)/python -m pytest -q -m fuzz

clean:
	rm -rf $(VENV) demo-workspace
