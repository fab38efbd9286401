"""Shared fixtures: derivations are cached per test session (they take seconds)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"
GENERATED = ROOT / "generated"


@functools.lru_cache(maxsize=None)
def derivation(name: str):
    from wmrgen.model_file import load_model
    from derive.pipeline import derive_model
    return derive_model(load_model(MODELS / f"{name}.toml"))


@pytest.fixture(scope="session")
def paper():
    return derivation("paper")


@pytest.fixture(scope="session")
def variant():
    return derivation("unequal_wheels")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def random_parameters(spec, rng, spread=0.3):
    """Defaults perturbed by +-spread (relative), keeping signs; mu in [0.1, 1.2]."""
    out = {}
    for p in spec.parameters:
        v = p.value * (1 + spread * rng.uniform(-1, 1))
        if p.symbol.startswith("mu"):
            v = rng.uniform(0.1, 1.2)
        out[p.symbol] = v
    return out


def random_state(rng, scale=2.0):
    x = rng.normal(size=13) * scale
    return x
