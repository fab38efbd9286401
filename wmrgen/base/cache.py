"""The per-user cache folder: compiled cores, verified renders (``$WMRGEN_CACHE``, else
``$XDG_CACHE_HOME/wmrgen``, else ``~/.cache/wmrgen``)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    return Path(cache_dir_str())


def cache_dir_str() -> str:
    """cache_dir() as a string (the compiled route's per-call path, without a Path)."""
    env = os.environ.get("WMRGEN_CACHE")
    if env:
        return env
    base = os.environ.get("XDG_CACHE_HOME")
    return os.path.join(base if base else os.path.join(os.path.expanduser("~"), ".cache"), "wmrgen")
