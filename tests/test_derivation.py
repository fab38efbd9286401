"""The derived dynamics satisfy their own first principles at random points, for every
model structure.

Each explicit mode program (the body-frame closed form, one linear system for the
forces and loads) is checked against the world-frame Euler-Lagrange equations
M(q) qdd + C = B T + Q(F) + Q_gravity derived separately, the Coulomb law, the
normal-load balance, the rolling constraints, and the power identity
dT/dt = P_torque + P_friction (+ the power of gravity on a slope)."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive.contacts.modes import held_rows
from derive.program import lambdify_program

from .conftest import STRUCTURES, derivation, random_parameters


def contact_symbols(d):
    S = d.S
    out = []
    for w in d.spec.wheels:
        out += [S.F_lo[w.name], S.F_la[w.name]]
    for c in d.spec.loaded_castors:
        out += [S.F_cx[c.name], S.F_cy[c.name]]
    return out


def world_frame(d):
    """Lambdified world-frame quantities of the derivation (independent of the mode programs)."""
    S, mech = d.S, d.mech
    nv = S.n_v
    F = contact_symbols(d)
    args = list(S.q) + list(S.v) + list(S.qdd[:nv]) + list(S.inputs) + list(S.params) + F
    # (the inputs are the wheel torques, or a motor's voltage: its torque law replaces T)
    res = mech.EL_lhs[:nv, :] - mech.Q8[:nv, :].xreplace(S.drive_torque) - mech.dyn.Q_gravity[:nv, :]
    rows = []
    for r in mech.bf.rows:
        owner = r.owner if r.kind != "lat" else next(w.name for w in d.spec.wheels if w.axle == r.owner)
        rows.append(mech.contact_velocity[owner][1 if r.kind in ("lat", "castor_y") else 0])
    contact = sp.Matrix(rows)
    cons_acc = contact.jacobian(S.v) * sp.Matrix(S.qdd[:nv]) + contact.jacobian(S.q) * sp.Matrix(S.qd)
    T = mech.T
    grad = sp.Matrix([T]).jacobian(list(S.q) + list(S.v))
    N = [S.N[j] for j in mech.loads.contacts]
    return {
        "residual": sp.lambdify(args, list(res), "numpy"),
        "constraint_acc": sp.lambdify(args, list(cons_acc), "numpy"),
        "contact": sp.lambdify(args, list(contact), "numpy"),
        "dT": sp.lambdify(args, list(grad), "numpy"),
        "gravity_power": sp.lambdify(args, [(mech.dyn.Q_gravity[:nv, :].T * sp.Matrix(S.v))[0]], "numpy"),
        "normal": sp.lambdify(args + N, [mech.normal_loads[j] - S.N[j] for j in mech.loads.contacts], "numpy"),
    }


def evaluate(d, mode, x, u, pvec, eps=None):
    prog = d.programs[mode]
    outs = list(prog.outputs)
    extra = [] if eps is None else [eps]
    values = lambdify_program(prog, outs)(*x, *u, *pvec, *extra)
    return {o: np.array(v, dtype=float).ravel() for o, v in zip(outs, values)}


def magic_force(peak, shape, roll, w_lon, w_lat):
    """The magic-formula ground force (F_lon, F_lat) of a contact with velocity (w_lon, w_lat)
    and rolling speed roll = r thetadot (models/magic.toml): s = (B kappa, B_lat tan alpha),
    kappa = -w_lon / V_ref, tan alpha = -w_lat / V_ref, V_ref = sqrt((w_lon + roll)^2 + v_low^2),
    |F| = peak sin(C atan(lam - E (lam - atan lam))) along s, lam = |s|."""
    v_ref = np.hypot(w_lon + roll, shape["v_low"])
    s = np.array([-shape["B"] * w_lon, -shape["B_lat"] * w_lat]) / v_ref
    lam = np.linalg.norm(s)
    if lam == 0:
        return np.zeros(2)
    C, E = shape["C"], shape["E"]
    return peak * np.sin(C * np.arctan(lam - E * (lam - np.arctan(lam)))) * s / lam


def mode_of(d, name):
    return next(m for m in d.modes if m.name == name)


def sample(d, rng, mode):
    """A random state valid for the mode (rolling rows have zero slip velocity)."""
    spec = d.spec
    pv = random_parameters(spec, rng)
    pvec = [pv[s] for s in spec.symbols]
    nx, nv = len(spec.state_labels), d.S.n_v
    nq = nx - nv
    x = rng.normal(size=nx) * 2.0
    rows = held_rows(spec, mode_of(d, mode)) if mode in d.mode_names else []
    if rows:
        # Project v onto the held rows: A(q) v = 0 (least squares).
        A = lambdify_program(d.programs["kinematics"])(*x, *pvec)[1]
        As = A[sorted(rows)]
        v = x[nq:]
        x[nq:] = v - As.T @ np.linalg.solve(As @ As.T, As @ v)
    u = rng.normal(size=len(spec.input_labels)) * 3.0
    return x, u, pvec


def _cases():
    return [(m, mode) for m in STRUCTURES for mode in derivation(m).mode_names]


@pytest.mark.parametrize("model, mode", _cases())
def test_mode_satisfies_euler_lagrange(model, mode, rng):
    d = derivation(model)
    nq, nv = len(d.S.q), d.S.n_v
    wf = world_frame(d)
    rows = sorted(held_rows(d.spec, mode_of(d, mode)))
    for _ in range(12):
        x, u, p = sample(d, rng, mode)
        out = evaluate(d, mode, x, u, p)
        qdd = out["xdot"][nq:]
        tr = out["traction"]
        args = [*x, *qdd, *u, *p, *tr]
        res = np.array(wf["residual"](*args), dtype=float)
        scale = 1 + np.abs(tr).max() + np.abs(u).max(initial=0) + np.abs(out["normal_load"]).max()
        assert np.abs(res).max() < 1e-10 * scale, f"{mode}: Euler-Lagrange residual {res}"
        assert np.allclose(out["xdot"][:nv], x[nq:])  # kinematic rows
        acc = np.array(wf["constraint_acc"](*args), dtype=float)
        assert np.abs(acc[rows]).max(initial=0) < 1e-9 * (1 + np.abs(x).max() ** 2)
        N = out["normal_load"]
        balance = np.array(wf["normal"](*args, *N), dtype=float)
        assert np.abs(balance).max() < 1e-9 * (1 + N.max()), f"{mode}: load balance {balance}"


@pytest.mark.parametrize("model, mode", [c for c in _cases() if c[1] != "noslip"])
def test_sliding_contacts_obey_coulomb(model, mode, rng):
    d = derivation(model)
    spec = d.spec
    wf = world_frame(d)
    m = mode_of(d, mode)
    row = {r.name: k for k, r in enumerate(d.mech.bf.rows)}
    nv = d.S.n_v
    for _ in range(12):
        x, u, p = sample(d, rng, mode)
        out = evaluate(d, mode, x, u, p)
        pv = dict(zip(spec.symbols, p))
        zeros = np.zeros(nv + len(contact_symbols(d)))
        w = np.array(wf["contact"](*x, *zeros[:nv], *u, *p, *zeros[nv:]), dtype=float)
        tr, N = out["traction"], out["normal_load"]
        for k, wheel in enumerate(spec.wheels):
            if wheel.name not in m.sliding:
                continue
            lateral = m.slides_laterally(wheel.axle)
            wi = np.array([w[row[f"lon_{wheel.name}"]], w[row[f"lat_{wheel.axle}"]] if lateral else 0.0])
            F = np.array([tr[2 * k], tr[2 * k + 1]])
            mu = wheel.friction.kinetic.value(pv)  # a sliding contact: the kinetic coefficient
            norm = np.linalg.norm(wi)
            if wheel.friction.law == "smooth":  # the model file's regularized law
                norm = np.sqrt(norm ** 2 + wheel.friction.shape("eps").value(pv) ** 2)
            expected = -mu * N[k] * wi / norm
            if wheel.friction.law == "magic":  # the magic formula, written out in magic_force
                shape = {key: wheel.friction.shape(key).value(pv) for key in ("B", "B_lat", "C", "E", "v_low")}
                roll = wheel.radius.value(pv) * x[spec.state_labels.index(f"thetadot_{wheel.name}")]
                expected = magic_force(mu * N[k], shape, roll, *wi)
            assert np.allclose(F, expected, rtol=1e-10, atol=1e-10), f"{mode} {wheel.name}: {F} vs {expected}"
        assert out["power"][1] <= 1e-9 * (1 + abs(out["power"][0]))  # friction never does positive work


@pytest.mark.parametrize("model, mode", _cases())
def test_power_identity(model, mode, rng):
    """dT/dt = grad T . xdot equals the power of the torques, the ground forces and gravity."""
    d = derivation(model)
    wf = world_frame(d)
    nv = d.S.n_v
    nF = len(contact_symbols(d))
    for _ in range(12):
        x, u, p = sample(d, rng, mode)
        out = evaluate(d, mode, x, u, p)
        args = [*x, *np.zeros(nv), *u, *p, *np.zeros(nF)]
        grad = np.array(wf["dT"](*args), dtype=float).ravel()
        dT = grad @ out["xdot"]
        P = out["power"].sum() + float(np.ravel(wf["gravity_power"](*args))[0])
        assert dT == pytest.approx(P, rel=1e-9, abs=1e-9 * (1 + abs(out["power"]).max()))
        if mode == "noslip" and not d.spec.loaded_castors:
            assert abs(out["power"][1]) < 1e-8 * (1 + abs(out["power"][0]))  # constraint forces do no work


@pytest.mark.parametrize("model, mode", _cases())
def test_implicit_residual_vanishes_on_the_explicit_solution(model, mode, rng):
    d = derivation(model)
    imp = d.implicit[mode]
    fn = lambdify_program(imp, ["residual"])
    for _ in range(8):
        x, u, p = sample(d, rng, mode)
        out = evaluate(d, mode, x, u, p)
        args = [*out["xdot"], *x, *u]
        if "z" in imp.inputs:
            args += list(out["constraint_force"])
        args += list(p)
        res = np.array(fn(*args)[0], dtype=float).ravel()
        assert np.abs(res).max() < 1e-9 * (1 + np.abs(out["xdot"]).max() + np.abs(out["traction"]).max()
                                           + np.abs(out["normal_load"]).max())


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


@pytest.mark.parametrize("model", STRUCTURES)
def test_mass_matrix_is_symmetric_positive_definite(model, rng):
    d = derivation(model)
    kin = lambdify_program(d.programs["kinematics"])
    for _ in range(10):
        x, u, p = sample(d, rng, "slip")
        M = kin(*x, *p)[0]
        assert np.allclose(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("model", STRUCTURES)
def test_body_frame_structure(model):
    d = derivation(model)
    bf = d.mech.bf
    phi = d.S.phi
    assert not any(e.has(phi) for e in bf.Mb) and not any(e.has(phi) for e in bf.cb)
    assert not any(e.has(phi) for e in bf.Ab)
    # one row per wheel, one lateral row per rigid axle, two per loaded castor, all independent
    assert bf.Ab.shape[0] == len(d.spec.wheels) + len(d.spec.axles) + 2 * len(d.spec.loaded_castors)


def test_lagrangian_has_no_rho_zeta(paper):
    mech = paper.mech
    S = paper.S
    for s in S.q[5:] + S.qd[5:]:
        assert not mech.T.has(s)
    assert mech.M8[5:, :].is_zero_matrix


@pytest.mark.parametrize("model", STRUCTURES)
def test_smooth_traction_tends_to_coulomb(model, rng):
    """The smooth variant converges to the Coulomb law as eps -> 0 (away from zero slip)."""
    d = derivation(model)
    smooth = all(w.friction.law == "smooth" for w in d.spec.wheels)
    if d.spec.single_mode and not smooth:
        # the magic law's model: slip is the magic formula, slip_smooth the regularized Coulomb
        # variant; its traction tends to the Coulomb law -mu N w / |w| as eps -> 0
        for _ in range(5):
            x, u, p = sample(d, rng, "slip")
            pv = dict(zip(d.spec.symbols, p))
            errs = []
            for eps in (1e-2, 1e-4, 1e-6):
                out = evaluate(d, "slip_smooth", x, u, p, eps)
                sv, N, tr = out["slip_velocity"], out["normal_load"], out["traction"]
                err = 0.0
                for k, wheel in enumerate(d.spec.wheels):
                    w = np.array([-sv[k], sv[len(d.spec.wheels)]])  # (w_lon, w_lat): one axle
                    coulomb = -wheel.friction.mu.value(pv) * N[k] * w / np.linalg.norm(w)
                    err = max(err, np.abs(tr[2 * k:2 * k + 2] - coulomb).max())
                errs.append(err)
            assert errs[2] < errs[1] < errs[0]
            assert errs[2] < 1e-6 * (1 + np.abs(tr).max())
        return
    if smooth:
        # the model file's law is the smooth one already: slip_smooth at eps = its eps is slip
        for _ in range(5):
            x, u, p = sample(d, rng, "slip")
            eps = d.spec.wheels[0].friction.shape("eps").value(dict(zip(d.spec.symbols, p)))
            ref = evaluate(d, "slip", x, u, p)["xdot"]
            assert np.allclose(evaluate(d, "slip_smooth", x, u, p, eps)["xdot"], ref, rtol=1e-12, atol=1e-12)
        return
    for _ in range(5):
        x, u, p = sample(d, rng, "slip")
        ref = evaluate(d, "slip", x, u, p)["xdot"]
        errs = [np.abs(evaluate(d, "slip_smooth", x, u, p, eps)["xdot"] - ref).max() for eps in (1e-2, 1e-4, 1e-6)]
        assert errs[2] < errs[1] < errs[0]
        assert errs[2] < 1e-6 * (1 + np.abs(ref).max())


@pytest.mark.parametrize("model", STRUCTURES)
def test_zero_slip_velocity_gives_finite_values(model):
    """At exactly zero slip the Coulomb direction is 0/0; the programs return finite numbers."""
    d = derivation(model)
    spec = d.spec
    p = [spec.defaults[s] for s in spec.symbols]
    x = np.zeros(len(spec.state_labels))
    u = np.arange(1.0, 1.0 + len(spec.input_labels))
    for mode in d.mode_names:
        out = evaluate(d, mode, x, u, p)
        for name, val in out.items():
            assert np.all(np.isfinite(val)), f"{mode}.{name} not finite at zero slip"
