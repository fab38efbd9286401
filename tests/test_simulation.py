"""Physics of the hybrid simulation, not only its plumbing."""

from __future__ import annotations

import csv
import math

import casadi as ca
import numpy as np
import pytest

from wmrgen.base.errors import InputError
from wmrgen.cases import CASES, get_case, run_case
from wmrgen.hybrid import Options, Simulator, SwitchLimitWarning
from wmrgen.reproduce import friction_threshold, state, straight_line_closed_form
from wmrgen.torques import Constant, Expression, Sinusoid


@pytest.fixture(scope="module")
def sim():
    return Simulator("paper")


@pytest.fixture(scope="module")
def runs(sim):
    """Runs that cover every mode and switch kind (computed once)."""
    return {
        "I": run_case("I", simulator=sim),
        "III": run_case("III", simulator=sim),
        "II_mu0.1": run_case("II", simulator=sim, mu=0.1),
        "III_spin": run_case("III", simulator=sim, x0=state(thetadot_r=15.0, thetadot_l=15.0)),
        "III_mu0.2": run_case("III", simulator=sim, mu=0.2),
    }


def test_case_I_matches_the_closed_form(runs, sim):
    r = runs["I"]
    p = sim.model.parameter_dict()
    x_cf, theta_cf = straight_line_closed_form(r.t, p)
    assert set(r.mode) == {"noslip"}
    assert np.max(np.abs(r.x[:, 0] - x_cf)) < 1e-6 * max(1.0, np.abs(x_cf).max())
    assert np.max(np.abs(r.x[:, 3] - theta_cf)) < 1e-6 * max(1.0, np.abs(theta_cf).max())
    assert np.max(np.abs(r.x[:, 1])) < 1e-9 and np.max(np.abs(r.x[:, 2])) < 1e-9
    # the closed form is not trivially satisfied: a different inertia misses it
    x_wrong, _ = straight_line_closed_form(r.t, {**p, "I_w": 1.1 * p["I_w"]})
    assert np.max(np.abs(r.x[:, 0] - x_wrong)) > 1e-3


@pytest.mark.parametrize("name", ["I", "III", "II_mu0.1", "III_spin", "III_mu0.2"])
def test_power_balance(runs, sim, name):
    """Kinetic energy change = work of the torques + work of the ground forces (<= 0)
    + the energy change of the velocity resets at the switches."""
    r = runs[name]
    p = sim.model.parameters(**{"mu": r.parameters["mu"]})
    ke = r.kinetic_energy[:, 0]
    W = r.work[:, 0] + r.work[:, 1]
    post = np.nonzero(np.r_[False, r.t[1:] == r.t[:-1]])[0]  # the sample after each reset
    assert len(post) == len(r.switches)
    jumps = np.zeros(len(r.t))
    for k, s in zip(post, r.switches):
        jumps[k:] += s.energy_jump
    residual = ke - ke[0] - W - jumps
    scale = max(1.0, np.abs(ke).max())
    assert np.max(np.abs(residual)) < 1e-6 * scale, name
    assert np.isclose(sim.model.energy(r.x[-1], p), ke[-1])


@pytest.mark.parametrize("name", ["II_mu0.1", "III_spin", "III_mu0.2"])
def test_friction_never_does_positive_work(runs, name):
    r = runs[name]
    sliding = r.mode != "noslip"
    assert sliding.any()
    P = r.power[:, 1]
    assert np.all(P[sliding] <= 1e-9), P[sliding].max()
    dW = np.diff(r.work[:, 1])
    assert np.all(dW[sliding[:-1]] <= 1e-9)
    # rolling contacts do no work (only the ~1e-9 m/s integration drift times the force)
    assert np.abs(dW[~sliding[:-1]]).sum() < 1e-6
    assert r.work[-1, 1] < -1.0  # sliding dissipated real energy


def test_resets_never_increase_kinetic_energy(runs):
    for r in runs.values():
        for s in r.switches:
            assert s.energy_jump <= 1e-8, str(s)


@pytest.mark.parametrize("name", ["I", "III", "II_mu0.1", "III_spin"])
def test_no_slip_constraint_drift(runs, name):
    r = runs[name]
    rolling = r.mode == "noslip"
    assert rolling.any()
    assert np.max(np.abs(r.slip_velocities[rolling])) < 1e-8


def test_rolling_rows_of_mixed_modes_do_not_drift(runs):
    r = runs["III_mu0.2"]
    for mode, rows in (("slip_l", (0, 2)), ("slip_r", (1, 2))):
        sel = r.mode == mode
        if sel.any():
            assert np.max(np.abs(r.slip_velocities[sel][:, rows])) < 1e-8


def test_switches_and_modes(runs):
    r = runs["III_spin"]
    assert r.mode[0] == "slip" and r.mode[-1] == "noslip"
    assert [s.to_mode for s in r.switches][-1] == "noslip"
    r = runs["II_mu0.1"]
    kinds = {(s.from_mode, s.to_mode) for s in r.switches}
    assert ("noslip", "slip") in kinds and ("slip", "noslip") in kinds
    # entering no-slip requires the friction test: demand <= limit right after every stick
    for s in r.switches:
        if s.to_mode == "noslip":
            k = np.nonzero((r.t == s.time) & (r.mode == "noslip"))[0][0]
            f = r.friction[k]
            assert f[0] <= f[1] + 1e-9 and f[2] <= f[3] + 1e-9


def test_event_location_is_sharp(sim):
    """Each located switch lies within 1e-9 s after its crossing's zero: the same run
    stopped 2e-9 s before a switch has not made it yet, and at the switch the crossing
    that ended the mode is at (or just past) zero."""
    law = Sinusoid(4.0)
    p = sim.model.parameters(mu=0.1)
    r = sim.run(torques=law, t_end=4.0, p=p)
    assert len(r.switches) >= 2
    hy = sim.hybrid
    h = sim.spec.h()
    for n, s in enumerate(r.switches):
        before = sim.run(torques=law, t_end=s.time - 2e-9, p=p)
        assert len(before.switches) == n and before.mode[-1] == s.from_mode, str(s)
        k = np.nonzero(r.t == s.time)[0][0]  # the pre-switch sample
        labels = [c.label for c in sim.spec.mode(s.from_mode).crossings]
        c, _ = hy.crossings(s.from_mode, r.x[k], law(s.time, r.x[k]), p, h)
        assert c[labels.index(s.reason)] <= 1e-6, (str(s), c)
        c_before, _ = hy.crossings(s.from_mode, before.x[-1], law(before.t[-1], before.x[-1]), p, h)
        assert c_before[labels.index(s.reason)] > 0, (str(s), c_before)


def test_switching_times_agree_between_integration_routes():
    """CVODES with grid sampling + Illinois refinement against scipy's DOP853 with
    terminal events (brentq), at rtol 1e-10."""
    a = run_case("II", mu=0.1, options=Options(rtol=1e-10))
    b = run_case("II", mu=0.1, options=Options(rtol=1e-10, integrator="scipy"))
    assert [(s.from_mode, s.to_mode) for s in a.switches] == [(s.from_mode, s.to_mode) for s in b.switches]
    ta, tb = np.array([s.time for s in a.switches]), np.array([s.time for s in b.switches])
    assert len(ta) >= 4
    assert np.max(np.abs(ta - tb)) < 1e-8, ta - tb
    ia, ib = np.searchsorted(a.t, 9.0), np.searchsorted(b.t, 9.0)
    assert a.t[ia] == pytest.approx(b.t[ib], abs=1e-12)
    assert np.allclose(a.x[ia, :3], b.x[ib, :3], rtol=1e-7, atol=1e-7)


def test_large_mu_smooth_slip_model_tends_to_no_slip(sim):
    """The (smooth) slip model with a large mu follows the no-slip trajectory, and
    closer as mu grows."""
    model = sim.model
    f = model.function("slip_smooth_rhs")
    x, t = ca.SX.sym("x", 13), ca.SX.sym("t")
    mu = ca.SX.sym("mu")
    p = model.parameters()
    k_mu = model.parameter_names.index("mu")
    pp = ca.vertcat(*[mu if i == k_mu else p[i] for i in range(len(p))])
    ode = f(x, ca.vertcat(3.0, 5.0), pp, 1e-3)
    grid = list(np.linspace(0.5, 3.0, 6))
    I = ca.integrator("I", "cvodes", {"x": x, "p": mu, "t": t, "ode": ode}, 0.0, grid,
                      {"abstol": 1e-10, "reltol": 1e-8, "max_num_steps": 100000})
    ref = run_case("III", simulator=sim, t_end=3.0)
    idx = [np.argmin(np.abs(ref.t - g)) for g in grid]
    errs = []
    for m in (5.0, 50.0):
        X = np.array(I(x0=np.zeros(13), p=m)["xf"])
        errs.append(np.max(np.abs(X[:3] - ref.x[idx, :3].T)))
    assert errs[1] < 1e-3
    assert errs[1] < 0.3 * errs[0]


def test_zero_slip_never_gives_nan(sim):
    """Starting in the sliding mode at rest (zero slip velocity everywhere)."""
    r = sim.run(torques=(0.0, 0.0), t_end=0.5, mode="slip")
    for name, arr in r.data.items():
        assert np.all(np.isfinite(arr)), name
    r = sim.run(torques=(1.0, -1.0), t_end=0.5)
    assert np.all(np.isfinite(r.x))


def test_grazing_input_does_not_burst(sim):
    """Torque amplitude exactly at the slip threshold of Case II: the demand touches
    the limit; at most one short slip episode, not a burst of switches."""
    r = run_case("II", simulator=sim)
    dem, lim = r.friction_demand[:, :2], r.friction_limit[:, :2]
    A = 4.0 / np.max(dem / lim)
    g = run_case("II", simulator=sim, torques=Sinusoid(A))
    assert len(g.switches) <= 4


def test_switch_cap_stops_a_run_with_a_warning():
    capped = Simulator("paper", Options(max_switches=2))
    with pytest.warns(SwitchLimitWarning, match="max_switches"):
        r = run_case("II", simulator=capped, mu=0.1)
    assert r.status == "switch_limit" and len(r.switches) == 2 and r.t[-1] < 10.0


def test_large_mu_never_slips(sim):
    r = run_case("III", simulator=sim, mu=1.0)
    assert set(r.mode) == {"noslip"}


def test_friction_threshold_is_where_slip_starts(sim):
    r = run_case("III", simulator=sim)
    mu_star = friction_threshold(r)
    above = run_case("III", simulator=sim, mu=1.01 * mu_star)
    below = run_case("III", simulator=sim, mu=0.99 * mu_star)
    assert not above.slipped() and below.slipped()


def test_results_csv(runs, tmp_path):
    r = runs["II_mu0.1"]
    path = r.to_csv(tmp_path / "run.csv")
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for col in ("t", *r.state_labels, "mode", "N_r", "N_l", "W_torque"):
        assert col in header
    assert len(set(header)) == len(header)
    assert len(rows) == len(r.t) + 1
    k = len(rows) // 2
    assert float(rows[k + 1][header.index("x_c")]) == r.x[k, 0]
    assert float(rows[k + 1][header.index("N_r")]) == r.normal_load[k, 0]
    assert rows[k + 1][header.index("mode")] == r.mode[k]


def test_linearize_matches_finite_differences(sim):
    m = sim.model
    rng = np.random.default_rng(3)
    x = rng.normal(size=13)
    u = np.array([1.0, 2.0])
    A, B, P = m.linearize("noslip", x, u)
    h = 1e-6
    for j in (0, 2, 8, 10, 12):
        e = np.zeros(13)
        e[j] = h
        fd = (m.rhs("noslip", x + e, u) - m.rhs("noslip", x - e, u)) / (2 * h)
        assert np.allclose(A[:, j], fd, rtol=1e-6, atol=1e-6)
    fd = (m.rhs("noslip", x, u + [h, 0]) - m.rhs("noslip", x, u - [h, 0])) / (2 * h)
    assert np.allclose(B[:, 0], fd, rtol=1e-6, atol=1e-6)


# ---- bad input -------------------------------------------------------------------------
def test_unknown_case():
    with pytest.raises(InputError, match="unknown case 'IV'"):
        get_case("IV")


@pytest.mark.parametrize("kw, match", [
    ({"t_end": 0.0}, "t_end"), ({"t_end": -1.0}, "t_end"), ({"t_end": float("nan")}, "t_end"),
    ({"mu": float("inf")}, "mu"), ({"mu": -0.1}, "mu"), ({"x0": [0.0] * 12}, "x0"),
    ({"x0": [float("nan")] + [0.0] * 12}, "x0"), ({"torques": (1.0, float("nan"))}, "T_l"),
    ({"torques": "fast"}, "torques"), ({"I_w": 0.0}, "I_w"),
])
def test_bad_simulation_arguments(sim, kw, match):
    with pytest.raises(InputError, match=match):
        run_case("I", simulator=sim, **kw)


def test_torque_law_returning_nan_mid_run(sim):
    law = Expression(lambda t, x: (ca.if_else(t > 0.3, ca.sqrt(-1.0 - t), 1.0), 1.0), "bad law")
    with pytest.raises(InputError, match=r"bad law.*non-finite"):
        sim.run(torques=law, t_end=1.0)


def test_torque_law_that_cannot_be_traced(sim):
    with pytest.raises(InputError, match="torque law"):
        Expression(lambda t, x: (4.0 if t > 1 else 0.0, 1.0))  # Python branching on a symbol
    with pytest.raises(InputError, match="non-finite"):
        sim.run(torques=Expression(lambda t, x: (float(t), 1.0)), t_end=1.0)  # float(symbol) is NaN


def test_bad_options():
    with pytest.raises(InputError, match="rtol"):
        Simulator("paper", Options(rtol=0.0))
    with pytest.raises(InputError, match="integrator"):
        Simulator("paper", Options(integrator="euler"))


def test_cases_are_the_papers():
    assert CASES["I"].mu == 0.7 and CASES["II"].mu == 0.3 and CASES["III"].mu == 0.7
    assert CASES["III"].torques == Constant(3.0, 5.0)
    u = CASES["I"].torques(math.pi / 2, np.zeros(13))
    assert np.allclose(u, [4.0, 4.0])


def test_tipping_stops_the_run_with_a_message():
    """A fast turn in place with a high mass centre: past the load-transfer bound mu h / b < 1
    (a diagnostic, not a refusal: conditions.PARAMETER_DIAGNOSTICS), the inner wheel's load
    reaches zero and the run stops as tipped."""
    sim = Simulator("paper")
    names = sim.model.parameter_names
    p = sim.model.parameters()
    p[names.index("mu")], p[names.index("h")] = 1.0, 0.35
    sim.model.check_parameters(p)  # accepted
    assert [holds for label, _, holds, _ in sim.model.diagnostics(p) if label == "load_transfer"] == [False]
    from wmrgen.hybrid import TippingWarning
    with pytest.warns(TippingWarning, match="normal load N_r of contact r reached zero"):
        r = sim.run(torques=(-8.0, 8.0), t_end=5.0, p=p)
    assert r.status == "tipped" and "tips" in r.message
    assert 0.5 < r.t[-1] < 5.0
    assert abs(r.normal_load[-1, 0]) < 1e-6 and np.all(r.normal_load[:-1, 0] > 0)
