"""wmrgen.ocp: the exported symbolic model is consistent (shapes, labels, explicit
and implicit forms agree) and usable for optimal control with CasADi Opti + IPOPT."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import InputError
from wmrgen.ocp import export_model

VARIANTS = [("noslip", "coulomb"), ("slip", "coulomb"), ("slip", "smooth"), ("slip_r", "coulomb"),
            ("slip_l", "coulomb")]


def held_rows(m, mode):
    return len(m.manifest["modes"][mode]["held_rows"])


# every variant of the paper's two models; the main modes of the friction-law, drive and
# layout models (static/kinetic Coulomb, regularized, magic formula, DC motors, skid-steer)
EXPORTS = [(m, mode, traction) for m in ("paper", "unequal_wheels") for mode, traction in VARIANTS] + [
    ("coulomb_static", "slip", "coulomb"), ("coulomb_static", "noslip", "coulomb"), ("smooth", "slip", "coulomb"),
    ("magic", "slip", "coulomb"), ("dc_motor", "noslip", "coulomb"), ("dc_motor", "slip", "coulomb"),
    ("skid_steer", "noslip", "coulomb"), ("skid_steer", "slip", "coulomb"), ("skid_steer", "slip_fr_fl", "coulomb")]


@pytest.mark.parametrize("model_name, mode, traction", EXPORTS)
def test_export_fields_are_consistent(model_name, mode, traction):
    m = wmrgen.Model(model_name)
    om = export_model(m, mode=mode, traction=traction, eps=0.02)
    nx, nu, npar, nz = len(m.state_labels), len(m.input_labels), len(m.parameter_names), held_rows(m, mode)
    npar += traction == "smooth"
    assert om.mode == mode and om.traction == traction and om.model is m
    assert om.name == f"wmrgen_{model_name}_{mode if traction == 'coulomb' else 'slip_smooth'}"
    shapes = {"x": (nx, 1), "u": (nu, 1), "p": (npar, 1), "xdot": (nx, 1), "z": (nz, 1),
              "f_expl_expr": (nx, 1), "f_impl_expr": (nx + nz, 1), "dae_residual_expr": (nx + nz, 1)}
    for name, shape in shapes.items():
        assert getattr(om, name).shape == shape, (name, getattr(om, name).shape, shape)
    for sym in (om.x, om.u, om.p, om.xdot):
        assert sym.is_valid_input()
    assert om.x_labels == list(m.state_labels) and om.u_labels == list(m.input_labels)
    assert om.p_labels == list(m.parameter_names) + (["eps"] if traction == "smooth" else [])
    assert len(om.z_labels) == nz and len(set(om.z_labels)) == nz
    assert om.p_default.shape == (npar,)
    np.testing.assert_array_equal(om.p_default[: len(m.parameter_names)], m.parameters())
    if traction == "smooth":
        assert om.p_default[-1] == 0.02
    # f_expl depends on (x, u, p) only; f_impl on (xdot, x, u, z, p) only (else Function() raises).
    f, f_impl = om.f_expl(), om.f_impl()
    dae = ca.Function("dae", [om.xdot, om.x, om.u, om.z, om.p], [om.dae_residual_expr])
    jac = ca.Function("dae_jacobian", [om.xdot, om.x, om.u, om.z, om.p],
                      [ca.jacobian(om.dae_residual_expr, ca.vertcat(om.xdot, om.z))])
    outputs = om.outputs()
    assert ("constraint_force" in outputs.name_out()) == (nz > 0)

    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(20):
        x, u = rng.normal(size=nx) * 2, rng.normal(size=nu) * 3
        p = om.p_default
        xdot = np.array(f(x, u, p)).ravel()
        if traction == "coulomb":
            np.testing.assert_allclose(xdot, m.rhs(mode, x, u), rtol=1e-13, atol=1e-13)
        else:
            ref = m.function("slip_smooth_rhs").call({"x": x, "u": u, "p": p[:-1], "eps": p[-1]})["xdot"]
            np.testing.assert_allclose(xdot, np.array(ref).ravel(), rtol=1e-13, atol=1e-13)
        z = (np.array(outputs.call({"x": x, "u": u, "p": p})["constraint_force"]).ravel() if nz else np.zeros(0))
        # acados' form: f_impl(xdot = f_expl, z = constraint forces) = 0 exactly, and not otherwise
        size = 1 + np.abs(xdot).max() + np.abs(z).max(initial=0)
        assert np.abs(np.array(f_impl(xdot, x, u, z, p))).max() <= 1e-12 * size
        assert np.abs(np.array(f_impl(xdot + 1e-3, x, u, z, p))).max() > 1e-4
        if nz:
            assert np.abs(np.array(f_impl(xdot, x, u, z + 1.0, p))).max() > 0.5
        # the derivation's descriptor form holds at the same (xdot, z)
        r = np.array(dae(xdot, x, u, z, p)).ravel()
        scale = 1 + 50 * np.abs(xdot).max() + np.abs(z).max(initial=0)
        worst = max(worst, np.abs(r).max() / scale)
        assert np.abs(np.array(dae(xdot + 1e-3, x, u, z, p))).max() > 1e-6
        if nz:
            assert np.abs(np.array(dae(xdot, x, u, z + 1.0, p))).max() > 1e-6
        # index 1: the descriptor residual determines (xdot, z) uniquely
        J = np.array(jac(xdot, x, u, z, p))
        assert np.linalg.matrix_rank(J) == nx + nz
    print(f"{om.name}: max scaled |dae_residual(f_expl)| = {worst:.1e}")
    assert worst < 1e-12


def test_export_rejects_bad_arguments():
    with pytest.raises(InputError, match="smooth traction law is a variant of the slip mode"):
        export_model("paper", mode="noslip", traction="smooth")
    with pytest.raises(InputError, match="unknown traction 'viscous'"):
        export_model("paper", mode="slip", traction="viscous")
    with pytest.raises(InputError, match="unknown mode 'skid'"):
        export_model("paper", mode="skid")
    for eps in (0.0, -0.01, np.nan, np.inf, "small"):
        with pytest.raises(InputError, match="eps"):
            export_model("paper", mode="slip", traction="smooth", eps=eps)
    for delta in (0.0, -1.0, np.nan, "x"):
        with pytest.raises(InputError, match="cone_delta"):
            export_model("paper", mode="noslip", cone_delta=delta)


# --- optimal control ---------------------------------------------------------------------

def rk4(f, x, u, p, dt, steps):
    h = dt / steps
    for _ in range(steps):
        k1 = f(x, u, p)
        k2 = f(x + h / 2 * k1, u, p)
        k3 = f(x + h / 2 * k2, u, p)
        k4 = f(x + h * k3, u, p)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def rest_to_rest(om, target: dict, end_rest: list[int], n=20, horizon=2.0, substeps=1, torque=5.0):
    """Minimum-effort rest-to-rest move by multiple shooting with RK4; target: state index -> value."""
    f = om.f_expl()
    p = om.p_default
    nx, nu = om.x.numel(), om.u.numel()
    opti = ca.Opti()
    X, U = opti.variable(nx, n + 1), opti.variable(nu, n)
    dt = horizon / n
    opti.subject_to(X[:, 0] == 0)
    for k in range(n):
        opti.subject_to(X[:, k + 1] == rk4(f, X[:, k], U[:, k], p, dt, substeps))
    opti.subject_to(opti.bounded(-torque, ca.vec(U), torque))
    for i, v in target.items():
        opti.subject_to(X[i, n] == v)
    for i in end_rest:
        opti.subject_to(X[i, n] == 0)
    opti.minimize(ca.sumsqr(U) * dt)
    opti.solver("ipopt", {"expand": True, "print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": 300, "tol": 1e-10})
    sol = opti.solve()  # raises if IPOPT does not succeed
    stats = sol.stats()
    assert stats["success"] and stats["return_status"] == "Solve_Succeeded", stats["return_status"]
    Xv, Uv = np.array(sol.value(X)), np.array(sol.value(U)).reshape(nu, n)
    assert np.abs(Uv).max() <= torque + 1e-6
    # The controls, replayed with a 20x finer integrator, reach the same end state.
    x = np.zeros(nx)
    for k in range(n):
        x = np.array(rk4(f, x, Uv[:, k], p, dt, 20 * substeps)).ravel()
    return Xv, Uv, x


def noslip_valid(om, Xv, Uv):
    """The no-slip assumption holds along the solution: all friction margins and loads positive."""
    out = om.outputs()
    for k in range(Uv.shape[1]):
        guard = np.array(out.call({"x": Xv[:, k], "u": Uv[:, k], "p": om.p_default})["guard"]).ravel()
        assert np.all(guard > 0), (k, guard)


VELOCITIES = [8, 9, 10, 11, 12]
WHEEL_RATES = [11, 12]  # with both wheels rolling, these two fix all five velocities


def test_noslip_straight_move():
    om = export_model("paper", mode="noslip")
    r = om.p_default[om.p_labels.index("r")]
    Xv, Uv, replay = rest_to_rest(om, {0: 1.0, 1: 0.0, 2: 0.0}, WHEEL_RATES, n=25, horizon=3.0)
    end = Xv[:, -1]
    assert end[0] == pytest.approx(1.0, abs=1e-8) and abs(end[1]) < 1e-8 and abs(end[2]) < 1e-8
    assert np.abs(end[VELOCITIES]).max() < 1e-8
    # rolling without slip: each wheel turned by distance / r, and rolled that distance (rho)
    assert end[3] == pytest.approx(1.0 / r, rel=1e-8) and end[4] == pytest.approx(1.0 / r, rel=1e-8)
    assert end[5] == pytest.approx(1.0, rel=1e-8) and end[6] == pytest.approx(1.0, rel=1e-8)
    assert Uv[0, 0] > 0 and Uv[0, -1] < 0  # accelerate first, brake at the end
    np.testing.assert_allclose(replay, end, atol=1e-4)
    noslip_valid(om, Xv, Uv)


def test_noslip_turn_in_place():
    om = export_model("paper", mode="noslip")
    p = dict(zip(om.p_labels, om.p_default))
    phi = 0.5
    # x_c, y_c free: the optimal turn is about the axle midpoint
    Xv, Uv, replay = rest_to_rest(om, {2: phi}, WHEEL_RATES, n=20, horizon=2.0)
    end = Xv[:, -1]
    assert end[2] == pytest.approx(phi, abs=1e-9) and np.abs(end[VELOCITIES]).max() < 1e-6
    # rolling without slip: phi = r (theta_r - theta_l) / (2 b), and each wheel rolled r theta
    assert p["r"] * (end[3] - end[4]) / (2 * p["b"]) == pytest.approx(phi, rel=1e-6)
    np.testing.assert_allclose(end[[5, 6]], p["r"] * end[[3, 4]], rtol=1e-6, atol=1e-9)
    # the turn is (nearly) about the axle midpoint O_1 = C - d (cos phi, sin phi)
    o1 = end[:2] - p["d"] * np.array([np.cos(phi), np.sin(phi)])
    assert np.hypot(o1[0] + p["d"], o1[1]) < 0.01
    np.testing.assert_allclose(replay, end, atol=1e-4)
    noslip_valid(om, Xv, Uv)


def test_noslip_move_and_turn():
    om = export_model("unequal_wheels", mode="noslip")
    Xv, Uv, replay = rest_to_rest(om, {0: 0.5, 1: 0.3, 2: 0.6}, WHEEL_RATES, n=25, horizon=3.0)
    end = Xv[:, -1]
    np.testing.assert_allclose(end[[0, 1, 2]], [0.5, 0.3, 0.6], atol=1e-8)
    assert np.abs(end[WHEEL_RATES]).max() < 1e-8
    assert np.abs(end[VELOCITIES]).max() < 1e-6  # implied by rolling (up to the RK4 drift of A(q) v = 0)
    p = dict(zip(om.p_labels, om.p_default))
    assert (p["r_r"] * end[3] - p["r_l"] * end[4]) / (2 * p["b"]) == pytest.approx(0.6, rel=1e-6)
    np.testing.assert_allclose(replay, end, atol=1e-4)
    noslip_valid(om, Xv, Uv)


def test_smooth_slip_straight_move():
    # eps = 0.2 m/s: the fastest mode at rest (wheel spin against the slip law) has |lambda| ~ 120 1/s;
    # RK4 steps of 0.01 s resolve it (|lambda| h ~ 1.2), so the replay below agrees.
    om = export_model("paper", mode="slip", traction="smooth", eps=0.2)
    Xv, Uv, replay = rest_to_rest(om, {0: 0.5, 1: 0.0, 2: 0.0}, VELOCITIES, n=20, horizon=2.0, substeps=10)
    end = Xv[:, -1]
    assert end[0] == pytest.approx(0.5, abs=1e-8) and abs(end[1]) < 1e-8 and abs(end[2]) < 1e-8
    assert np.abs(end[VELOCITIES]).max() < 1e-8
    np.testing.assert_allclose(replay, end, atol=1e-4)
    # the wheels creep (slip forward while accelerating, backward while braking) but net little
    r = om.p_default[om.p_labels.index("r")]
    assert abs(r * end[3] - 0.5) < 1e-3 and abs(r * end[4] - 0.5) < 1e-3
    out = om.outputs()
    speeds = [np.array(out.call({"x": Xv[:, k], "u": Uv[:, k], "p": om.p_default})["slip_velocity"]).ravel()
              for k in range(Uv.shape[1])]
    assert 0 < np.abs(speeds).max() < 0.2
