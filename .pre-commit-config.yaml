# pre-commit install   (once per clone; then every commit runs the same checks as .ci/run)
# Local hooks: they use the ruff and mypy of the environment (pip install -e ".[test]"), so the
# versions are the project's and no hook repository has to be downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (lint and import order)
        entry: ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy (plant, controller, scenarios/engine)
        # The files come from [tool.mypy] in pyproject.toml, so run it on them, not on the
        # changed files only (a change can break a caller it does not touch).
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
