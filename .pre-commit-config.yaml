# Runs the two gates of tests/test_lint.py before each commit: `pip install pre-commit`, then
# `pre-commit install` once.  Local hooks with the tools the dev extra installs (language: system):
# nothing is fetched.  Both read their settings from pyproject.toml.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --no-cache --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (wmrgen/ and derive/)
        # the whole configured set (pyproject [tool.mypy] files), not only the staged files:
        # a change in one module can break the types of another
        entry: python3 -m mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
