"""wmrgen's version: the one place it is written (pyproject.toml's is checked against it)."""

__version__ = "0.2.0"
