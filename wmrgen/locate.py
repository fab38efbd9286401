"""Where the shipped models are, and whether we run from a source checkout.

* Shipped generated models: ``$WMRGEN_GENERATED`` if set; else the package data
  ``wmrgen/_generated`` of an installed wheel; else ``generated/`` of the source
  checkout this package runs from (editable install or plain checkout).
* Shipped model files: ``wmrgen/_models`` of a wheel, else ``models/`` of the checkout.
* A source checkout (``repo_root()``) is the folder above this package when it holds
  ``pyproject.toml``, ``models/`` and ``derive/``; ``$WMRGEN_ROOT`` overrides.  Only in
  a checkout do ``wmrgen derive`` and ``wmrgen reproduce`` have default output folders;
  elsewhere they ask for ``--out`` (they never write into an installed package).

The layout is looked up once per process and value of the environment variables (a
package's folders do not move while it runs; every Model() asks).
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


_FOUND: dict = {}  # (what, environment values) -> the folder


def _memo(what: str, find):
    key = (what, os.environ.get("WMRGEN_ROOT"), os.environ.get("WMRGEN_GENERATED"))
    if key not in _FOUND:
        _FOUND[key] = find()
    return _FOUND[key]


def repo_root() -> Path | None:
    """The source checkout this package runs from, or None (e.g. a wheel install)."""
    env = os.environ.get("WMRGEN_ROOT")
    if env:
        return Path(env)

    def find():
        root = PACKAGE.parent
        if (root / "pyproject.toml").is_file() and (root / "models").is_dir() and (root / "derive").is_dir():
            return root
        return None
    return _memo("root", find)


def generated_dir() -> Path:
    """The folder of the shipped generated models."""
    env = os.environ.get("WMRGEN_GENERATED")
    if env:
        return Path(env)

    def find():
        if (PACKAGE / "_generated").is_dir():
            return PACKAGE / "_generated"
        root = repo_root()
        return (root if root is not None else PACKAGE.parent) / "generated"
    return _memo("generated", find)


def models_dir() -> Path | None:
    """The folder of the shipped model files (TOML), if there is one."""
    def find():
        if (PACKAGE / "_models").is_dir():
            return PACKAGE / "_models"
        root = repo_root()
        return root / "models" if root is not None else None
    return _memo("models", find)
