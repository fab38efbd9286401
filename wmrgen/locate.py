"""Where the repository and its generated/ folder are."""

from __future__ import annotations

import os
from pathlib import Path


def repo_root() -> Path:
    """The repository this package runs from (editable install or source tree);
    WMRGEN_ROOT overrides."""
    env = os.environ.get("WMRGEN_ROOT")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent


def generated_dir() -> Path:
    env = os.environ.get("WMRGEN_GENERATED")
    if env:
        return Path(env)
    return repo_root() / "generated"
