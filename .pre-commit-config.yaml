# `pre-commit install` runs the project's own checks before every commit: `make lint`
# (ruff check, ruff format --check, mypy, import-linter), the same as CI's.
repos:
  - repo: local
    hooks:
      - id: make-lint
        name: make lint
        entry: make lint
        language: system
        pass_filenames: false
        always_run: true
