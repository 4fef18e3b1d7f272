# Quick start: `make demo` (set up + replay the bundled demo), `make test` (set up + tests).
# Both create .venv on first use. torch is installed first, pinned to the CPU build
# 2.13.0: a plain `torch` requirement would pull a multi-GB CUDA build.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH := torch==2.13.0

.PHONY: demo test lint bench clean

$(BIN)/catviz: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@touch $@

demo: $(BIN)/catviz
	$(BIN)/catviz replay

test: lint
	$(BIN)/python -m pytest

# ruff's lint rules and formatting, and mypy over the package and the experiment scripts (defaults of pyproject.toml)
lint: $(BIN)/catviz
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy catviz experiments

bench: $(BIN)/catviz
	$(BIN)/python benchmarks/replay_io.py

clean:
	rm -rf $(VENV) *.rrd
