"""A second derivation with sympy.physics.mechanics gives the same dynamics.

No-slip: LagrangesMethod with the three rolling constraints as nonholonomic
constraints gives accelerations and multipliers; they equal the main
derivation's accelerations and constraint forces (F_LoR, F_LoL, F_La).
Slip: LagrangesMethod with the contact forces applied at the wheels' material
contact points gives the same accelerations as M qdd + C = B T + F(traction)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from derive.check.independent_route import build, free_solution, noslip_solution

from .conftest import random_parameters
from .test_derivation import evaluate, sample


@functools.lru_cache(maxsize=None)
def independent(name):
    from .conftest import derivation
    return build(derivation(name).spec)


@pytest.mark.parametrize("model", ["paper", "unequal_wheels"])
def test_noslip_accelerations_and_constraint_forces_agree(model, rng):
    from .conftest import derivation
    d = derivation(model)
    ind = independent(model)
    for _ in range(6):
        x, u, p = sample(d, rng, "noslip")
        pv = dict(zip(d.spec.symbols, p))
        acc, lam = noslip_solution(ind, x[:5], x[8:], u, pv)
        out = evaluate(d, "noslip", x, u, p)
        assert np.allclose(acc, out["xdot"][8:], rtol=1e-10, atol=1e-10 * (1 + np.abs(acc).max()))
        assert np.allclose(lam, out["contact_force"], rtol=1e-10, atol=1e-10 * (1 + np.abs(lam).max()))


@pytest.mark.parametrize("model", ["paper", "unequal_wheels"])
def test_slip_accelerations_agree(model, rng):
    from .conftest import derivation
    d = derivation(model)
    ind = independent(model)
    for _ in range(6):
        x, u, p = sample(d, rng, "slip")
        pv = dict(zip(d.spec.symbols, p))
        out = evaluate(d, "slip", x, u, p)
        acc = free_solution(ind, x[:5], x[8:], u, out["traction"], pv)
        assert np.allclose(acc, out["xdot"][8:], rtol=1e-10, atol=1e-10 * (1 + np.abs(acc).max()))
