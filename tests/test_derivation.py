"""The derived dynamics satisfy their own first principles at random points.

Each explicit mode program (the body-frame closed form) is checked against the
world-frame Euler-Lagrange equations M(q) qdd + C = B T + Q(F) derived
separately, the Coulomb law, the normal-load balance, the sticking
constraints, and the power identity dT/dt = P_torque + P_friction."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive.modes import MODES, ROW_LON
from derive.program import lambdify_program

from .conftest import random_parameters

MODE_LIST = list(MODES)


def world_frame(d):
    """Lambdified world-frame quantities of the derivation (independent of the mode programs)."""
    S, mech = d.S, d.mech
    args = list(S.q) + list(S.v) + list(S.qdd[:5]) + list(S.torques) + list(S.params) + \
        [S.F_lo["right"], S.F_la["right"], S.F_lo["left"], S.F_la["left"]]
    res = mech.EL_lhs[:5, :] - mech.Q8[:5, :]
    contact = sp.Matrix([mech.contact_velocity["right"][0], mech.contact_velocity["left"][0],
                         mech.contact_velocity["right"][1]])
    cons_acc = contact.jacobian(S.v) * sp.Matrix(S.qdd[:5]) + contact.jacobian(S.q) * sp.Matrix(S.qd)
    T = mech.T
    grad = sp.Matrix([T]).jacobian(list(S.q) + list(S.v))
    return {
        "residual": sp.lambdify(args, list(res), "numpy"),
        "constraint_acc": sp.lambdify(args, list(cons_acc), "numpy"),
        "contact": sp.lambdify(args, list(contact), "numpy"),
        "dT": sp.lambdify(args, list(grad), "numpy"),
        "normal": sp.lambdify(args + [S.N["right"], S.N["left"]],
                              [mech.normal_loads["right"] - S.N["right"], mech.normal_loads["left"] - S.N["left"]],
                              "numpy"),
    }


def evaluate(d, mode, x, u, pvec):
    prog = d.programs[mode]
    outs = list(prog.outputs)
    values = lambdify_program(prog, outs)(*x, *u, *pvec)
    return {o: np.array(v, dtype=float).ravel() for o, v in zip(outs, values)}


def sample(d, rng, mode):
    """A random state valid for the mode (sticking contacts have zero slip velocity)."""
    spec = d.spec
    pv = random_parameters(spec, rng)
    pvec = [pv[s] for s in spec.symbols]
    x = rng.normal(size=13) * 2.0
    stuck = MODES[mode]
    if stuck:
        # Project v onto the sticking rows: A(q) v = 0 (least squares).
        kin = d.programs["kinematics"]
        out = lambdify_program(kin)(*x, *pvec)
        A = out[1]
        rows = sorted({ROW_LON[w] for w in stuck} | {2})
        As = A[rows]
        v = x[8:]
        x[8:] = v - As.T @ np.linalg.solve(As @ As.T, As @ v)
    u = rng.normal(size=2) * 3.0
    return x, u, pvec


@pytest.mark.parametrize("mode", MODE_LIST)
def test_mode_satisfies_euler_lagrange(paper, rng, mode):
    wf = world_frame(paper)
    for _ in range(20):
        x, u, p = sample(paper, rng, mode)
        out = evaluate(paper, mode, x, u, p)
        qdd = out["xdot"][8:]
        tr = out["traction"]
        args = [*x, *qdd, *u, *p, *tr]
        res = np.array(wf["residual"](*args), dtype=float)
        scale = 1 + np.abs(tr).max() + np.abs(u).max()
        assert np.abs(res).max() < 1e-10 * scale, f"{mode}: Euler-Lagrange residual {res}"
        # Kinematic rows of the state derivative.
        assert np.allclose(out["xdot"][:5], x[8:])
        # Sticking rows satisfy the acceleration constraint.
        rows = sorted({ROW_LON[w] for w in MODES[mode]} | ({2} if MODES[mode] else set()))
        acc = np.array(wf["constraint_acc"](*args), dtype=float)
        assert np.abs(acc[rows]).max(initial=0) < 1e-9 * (1 + np.abs(x).max() ** 2)
        # Normal loads satisfy the vertical and roll balance.
        N = out["normal_load"]
        assert np.abs(np.array(wf["normal"](*args, *N), dtype=float)).max() < 1e-9 * (1 + N.max())
        # contact_force = (F_LoR, F_LoL, F_LaR + F_LaL)
        assert np.allclose(out["contact_force"], [tr[0], tr[2], tr[1] + tr[3]], atol=1e-9 * scale)


@pytest.mark.parametrize("mode", ["slip", "slip_r", "slip_l"])
def test_sliding_contacts_obey_coulomb(paper, rng, mode):
    spec = paper.spec
    wf = world_frame(paper)
    for _ in range(20):
        x, u, p = sample(paper, rng, mode)
        out = evaluate(paper, mode, x, u, p)
        pv = dict(zip(spec.symbols, p))
        w = np.array(wf["contact"](*x, *np.zeros(5), *u, *p, 0, 0, 0, 0), dtype=float)
        tr, N = out["traction"], out["normal_load"]
        for k, wheel in enumerate(("right", "left")):
            if wheel in MODES[mode]:
                continue
            # both sliding: 2-D slip (w_lon, w_lat); one sliding: longitudinal only
            wi = np.array([w[k], w[2] if mode == "slip" else 0.0])
            F = np.array([tr[2 * k], tr[2 * k + 1]])
            mu = pv[spec.wheel_symbol("mu", wheel)]
            expected = -mu * N[k] * wi / np.linalg.norm(wi)
            assert np.allclose(F, expected, rtol=1e-10, atol=1e-10), f"{mode} {wheel}: {F} vs {expected}"
        # Friction never does positive work while sliding.
        assert out["power"][1] <= 1e-9 * (1 + abs(out["power"][0]))


@pytest.mark.parametrize("mode", MODE_LIST)
def test_power_identity(paper, rng, mode):
    """dT/dt = grad T . xdot equals the power of torques plus ground forces."""
    wf = world_frame(paper)
    for _ in range(20):
        x, u, p = sample(paper, rng, mode)
        out = evaluate(paper, mode, x, u, p)
        grad = np.array(wf["dT"](*x, *np.zeros(5), *u, *p, 0, 0, 0, 0), dtype=float).ravel()
        dT = grad @ out["xdot"]
        P = out["power"].sum()
        assert dT == pytest.approx(P, rel=1e-9, abs=1e-9 * (1 + abs(out["power"]).max()))
        if MODES[mode] == ("right", "left"):
            assert abs(out["power"][1]) < 1e-8 * (1 + abs(out["power"][0]))  # constraint forces do no work


@pytest.mark.parametrize("mode", MODE_LIST)
def test_implicit_residual_vanishes_on_the_explicit_solution(paper, rng, mode):
    imp = paper.implicit[mode]
    fn = lambdify_program(imp, ["residual"])
    for _ in range(10):
        x, u, p = sample(paper, rng, mode)
        out = evaluate(paper, mode, x, u, p)
        args = [*out["xdot"], *x, *u]
        if "z" in imp.inputs:
            args += list(out["constraint_force"])
        args += list(p)
        res = np.array(fn(*args)[0], dtype=float).ravel()
        assert np.abs(res).max() < 1e-9 * (1 + np.abs(out["xdot"]).max() + np.abs(out["traction"]).max())


def test_derived_descriptor_form_holds(paper, rng):
    """Rows 1-5 of M q'' + C = B T + F (the paper's eq. 18 layout) hold on the explicit
    solution; rho and zeta carry no inertia (columns 6-8 of rows 1-5 vanish)."""
    desc = lambdify_program(paper.descriptors["slip"])
    for _ in range(10):
        x, u, p = sample(paper, rng, "slip")
        out = evaluate(paper, "slip", x, u, p)
        M, C, B, F = desc(*x, *p)
        assert np.all(M[:5, 5:] == 0)
        lhs = M[:5, :5] @ out["xdot"][8:] + C[:5]
        rhs = B[:5] @ u + F[:5]
        assert np.allclose(lhs, rhs, atol=1e-9 * (1 + np.abs(rhs).max()))


def test_mass_matrix_is_symmetric_positive_definite(paper, rng):
    kin = lambdify_program(paper.programs["kinematics"])
    for _ in range(10):
        x, u, p = sample(paper, rng, "slip")
        M = kin(*x, *p)[0]
        assert np.allclose(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_body_frame_structure(paper):
    bf = paper.bf
    phi = paper.S.phi
    assert not any(e.has(phi) for e in bf.Mb) and not any(e.has(phi) for e in bf.cb)
    assert not any(e.has(phi) for e in bf.Ab)
    # The lateral rows of both contacts coincide (rigid axle): 3 independent contact rows.
    assert bf.Ab.rank() == 3


def test_lagrangian_has_no_rho_zeta(paper):
    mech = paper.mech
    S = paper.S
    for s in S.q[5:] + S.qd[5:]:
        assert not mech.T.has(s)
    assert mech.M8[5:, :].is_zero_matrix


def test_smooth_traction_tends_to_coulomb(paper, rng):
    """The smooth variant converges to the Coulomb law as eps -> 0 (away from zero slip)."""
    smooth = lambdify_program(paper.programs["slip_smooth"], ["xdot"])
    for _ in range(5):
        x, u, p = sample(paper, rng, "slip")
        ref = evaluate(paper, "slip", x, u, p)["xdot"]
        errs = [np.abs(np.array(smooth(*x, *u, *p, eps)[0], dtype=float).ravel() - ref).max()
                for eps in (1e-2, 1e-4, 1e-6)]
        assert errs[2] < errs[1] < errs[0]
        assert errs[2] < 1e-6 * (1 + np.abs(ref).max())


def test_zero_slip_velocity_gives_finite_values(paper):
    """At exactly zero slip the Coulomb direction is 0/0; the programs return finite numbers."""
    spec = paper.spec
    p = [spec.defaults[s] for s in spec.symbols]
    x = np.zeros(13)
    for mode in MODE_LIST:
        out = evaluate(paper, mode, x, [1.0, 2.0], p)
        for name, val in out.items():
            assert np.all(np.isfinite(val)), f"{mode}.{name} not finite at zero slip"
