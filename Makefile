# StylePredict developer commands. `make demo` and `make test` are the README's two commands.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint typecheck unit bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements/lock.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==26.3
	$(BIN)/python -m pip install --quiet -c requirements/lock.txt -e ".[dev]"
	touch $(STAMP)

demo: setup
	$(BIN)/stylepredict demo

lint: setup
	$(BIN)/ruff check stylepredict flows tests benchmarks scripts
	$(BIN)/ruff format --check stylepredict flows tests benchmarks scripts

typecheck: setup
	$(BIN)/mypy

unit: setup
	$(BIN)/pytest

test: lint typecheck unit

bench: setup
	$(BIN)/pytest -m benchmark -s -p no:cacheprovider benchmarks

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
