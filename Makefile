# StylePredict developer commands. `make demo` and `make test` are the README's two commands.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# pytest worker processes (pytest-xdist); each starts its own MLflow and Prefect servers on
# 127.0.0.1. 2 fits the 2-core CI machine; TEST_WORKERS=0 runs every test in one process.
TEST_WORKERS ?= 2

.PHONY: setup demo test lint typecheck unit bench clean
# one target at a time, even under make -j: mypy's cache is shared by `typecheck` and a test
.NOTPARALLEL:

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
	$(BIN)/pytest -n $(TEST_WORKERS)

test: lint typecheck unit

bench: setup
	$(BIN)/pytest -m benchmark -s -p no:cacheprovider benchmarks

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
