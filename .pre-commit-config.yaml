# The checks `make lint typecheck` runs, before each commit: `pre-commit install` once
# (pre-commit is not a project dependency: `pip install pre-commit`). The hooks use the
# project's own virtual environment (`make setup`), so versions match CI.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (the package, the flows, the scripts and the benchmarks)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: import-linter
        name: layering rules (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
