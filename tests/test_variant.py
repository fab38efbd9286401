"""The structural variant (per-wheel radius and friction) reduces exactly to the
paper's model when the per-wheel values are equal."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive.program import Sign, lambdify_program, plain

from .test_derivation import evaluate, sample

# the variant's per-wheel parameters and the paper's shared ones
EQUAL = {"r_r": "r", "r_l": "r", "mu_r": "mu", "mu_l": "mu"}
MODES = ("slip", "noslip", "slip_r", "slip_l")


def _maps(paper, variant):
    to_paper = {s.name: s for s in paper.S.params}
    return {s: to_paper[EQUAL.get(s.name, s.name)] for s in variant.S.params}


_SGN = sp.Function("sgn")


def _zero(expr):
    # Sign(a) and Sign(b) cancel only if a and b are recognisably equal: canonicalise
    # the argument first.
    expr = plain(expr).replace(Sign, lambda a: _SGN(sp.expand(a)))
    expr = sp.expand(expr)
    return expr == 0 or sp.simplify(sp.together(expr)) == 0


def test_mechanics_reduce_symbolically(paper, variant):
    sub = _maps(paper, variant)
    pm, vm = paper.mech, variant.mech
    assert _zero(vm.T.xreplace(sub) - pm.T)
    assert all(_zero(a) for a in (vm.M8.xreplace(sub) - pm.M8))
    assert all(_zero(a) for a in (vm.C8.xreplace(sub) - pm.C8))
    assert all(_zero(a) for a in (vm.F8.xreplace(sub) - pm.F8))
    for w in ("r", "l"):
        assert _zero(vm.normal_loads[w].xreplace(sub) - pm.normal_loads[w])
    for k in ("delta_r", "delta_l", "zeta"):
        assert _zero(vm.slip[k].xreplace(sub) - pm.slip[k])


@pytest.mark.parametrize("mode", list(MODES))
def test_explicit_dynamics_reduce_symbolically(paper, variant, mode):
    sub = _maps(paper, variant)
    a = plain(variant.programs[mode].expanded("xdot")).xreplace(sub)
    b = plain(paper.programs[mode].expanded("xdot"))
    assert all(_zero(ai - bi) for ai, bi in zip(a, b))


@pytest.mark.parametrize("mode", list(MODES))
def test_all_outputs_reduce_numerically(paper, variant, rng, mode):
    """Every output of every mode, at random states, with equal per-wheel values."""
    vspec = variant.spec
    for _ in range(5):
        x, u, p = sample(paper, rng, mode)
        pv = dict(zip(paper.spec.symbols, p))
        vp = [pv[EQUAL.get(s, s)] for s in vspec.symbols]
        a = evaluate(paper, mode, x, u, p)
        b = evaluate(variant, mode, x, u, vp)
        for name in a:
            assert np.allclose(a[name], b[name], rtol=1e-12, atol=1e-12 * (1 + np.abs(a[name]).max())), name


def test_variant_differs_when_values_differ(variant, rng):
    """Sanity: the variant is not secretly the paper's model."""
    spec = variant.spec
    p = [spec.defaults[s] for s in spec.symbols]
    x = np.zeros(13)
    x[8], x[11], x[12] = 1.0, 1.0 / 0.096, 1.0 / 0.096  # rolling for the right radius only
    out = evaluate(variant, "slip", x, [0.0, 0.0], p)
    delta_r, delta_l = out["slip_velocity"][:2]
    assert abs(delta_r) < 1e-12 and delta_l == pytest.approx(1.0 * 0.092 / 0.096 - 1.0)
    kin = lambdify_program(variant.programs["kinematics"])
    A = kin(*x, *p)[1]
    assert A[0, 3] == pytest.approx(-0.096) and A[1, 4] == pytest.approx(-0.092)
