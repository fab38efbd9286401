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

from .test_derivation import evaluate, sample

MODELS = ["paper", "unequal_wheels", "castor", "payload", "slope", "combined"]


@functools.cache
def independent(name):
    from .conftest import derivation
    return build(derivation(name).spec)


@pytest.mark.parametrize("model", MODELS)
def test_noslip_accelerations_and_constraint_forces_agree(model, rng):
    from .conftest import derivation
    d = derivation(model)
    ind = independent(model)
    for _ in range(6):
        x, u, p = sample(d, rng, "noslip")
        pv = dict(zip(d.spec.symbols, p))
        out = evaluate(d, "noslip", x, u, p)
        nw = 2 * len(d.spec.wheels)
        castor = out["traction"][nw:]  # the castors' rolling resistance (checked on its own below)
        acc, lam = noslip_solution(ind, x[:5], x[8:], u, pv, castor_forces=tuple(castor))
        assert np.allclose(acc, out["xdot"][8:], rtol=1e-10, atol=1e-10 * (1 + np.abs(acc).max()))
        lam_gen = out["contact_force"][:len(lam)]
        assert np.allclose(lam, lam_gen, rtol=1e-10, atol=1e-10 * (1 + np.abs(lam).max()))


@pytest.mark.parametrize("model", MODELS)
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


@pytest.mark.parametrize("model", [m for m in MODELS if m in ("castor", "payload", "slope", "combined")])
def test_castor_rolling_resistance_opposes_its_velocity(model, rng):
    """The castor force is c N v / sqrt(|v|^2 + v_r^2) against the castor point's velocity,
    computed here from the state by hand (body-frame rigid-body kinematics)."""
    from .conftest import derivation
    d = derivation(model)
    c = d.spec.loaded_castors[0]
    for _ in range(6):
        x, u, p = sample(d, rng, "noslip")
        pv = dict(zip(d.spec.symbols, p))
        out = evaluate(d, "noslip", x, u, p)
        phi, xd, yd, phid = x[2], x[8], x[9], x[10]
        v_lon, v_lat = np.cos(phi) * xd + np.sin(phi) * yd, -np.sin(phi) * xd + np.cos(phi) * yd
        by_name = {str(k): v for k, v in pv.items()}

        def value(q, by_name=by_name):
            e = d.mech.S.expr(q)
            return float(e.subs({sym: by_name[sym.name] for sym in e.free_symbols}))
        cx, cy = value(c.x), value(c.y)
        vx, vy = v_lon - phid * cy, v_lat + phid * cx
        N_c = out["normal_load"][-1]
        crr, vr = value(c.rolling_resistance), value(c.resistance_speed)
        want = -crr * N_c * np.array([vx, vy]) / np.sqrt(vx ** 2 + vy ** 2 + vr ** 2)
        got = out["traction"][2 * len(d.spec.wheels):]
        assert np.allclose(got, want, rtol=1e-10, atol=1e-10 * (1 + abs(N_c)))
