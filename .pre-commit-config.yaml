# Local hooks: they run the tools of the project's environment (pip install -e '.[dev]'), so
# pre-commit needs no network to fetch hook repositories.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: ruff check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: fast-tests
        name: tests without the slow ones
        entry: python -m pytest -q -m "not slow" -x
        language: system
        pass_filenames: false
        stages: [pre-push]
