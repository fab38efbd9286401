"""wmrgen.ocp.mpc: the do-mpc controllers on the generated model, the friction estimator and the
plant loop (wmrgen.Simulator one control interval at a time).  Short runs only: the full
comparison is notebooks/06_mpc.ipynb, the timings benchmarks/bench_ocp.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import InputError

pytest.importorskip("do_mpc")
from wmrgen.ocp.mpc import (
    Floor,
    FrictionEstimator,
    Patch,
    Reference,
    friction_top,
    make_controller,
    run_closed_loop,
    with_mu,
)


def test_reference_is_continuous_and_timed():
    ref = Reference()
    s = np.linspace(0, ref.length, 2001)
    poses = np.array([ref.pose(v) for v in s])
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    np.testing.assert_allclose(steps, s[1] - s[0], rtol=1e-6)  # unit speed in arc length: no jumps
    assert np.abs(np.diff(poses[:, 2])).max() < 2 * (s[1] - s[0]) / ref.radius
    assert ref.distance(0.0) == 0.0 and ref.distance(ref.duration) == pytest.approx(ref.length)
    t = np.linspace(0, ref.duration, 3001)
    d = np.array([ref.distance(v) for v in t])
    v = np.diff(d) / np.diff(t)
    assert v.min() >= -1e-12 and v.max() <= ref.speed + 1e-9
    assert np.abs(np.diff(v) / np.diff(t)[1:]).max() <= ref.accel * 1.01
    np.testing.assert_allclose(ref(ref.duration + 1.0), ref.pose(ref.length))
    floor = Floor(0.3, (Patch(1, 2, -1, 1, 0.05),))
    assert floor(1.5, 0.0) == 0.05 and floor(0.5, 0.0) == 0.3


def test_estimator_fits_mu_while_sliding():
    m = wmrgen.Model("paper")
    sim = wmrgen.Simulator(m)
    lab = list(m.state_labels)
    x0 = np.zeros(len(lab))
    x0[lab.index("thetadot_r")], x0[lab.index("thetadot_l")] = 15.0, -8.0  # spinning wheels at rest
    est = FrictionEstimator(m, prior=0.5)
    assert est.sliding_mode(x0) is not None
    for mu in (0.1, 0.35):
        est.mu_hat = 0.5
        res = sim.run(x0=x0, torques=wmrgen.Constant(1.0, 0.5), t_end=0.05, mu=mu)
        assert res.slipped() and est.sliding_mode(res.x[-1]) == est.sliding_mode(x0)
        assert est.update(x0, [1.0, 0.5], res.x[-1], 0.05) == pytest.approx(mu, rel=1e-3)
    # rolling: mu_hat is at least the friction used, and recovers towards the prior only after `hold`
    est = FrictionEstimator(m, prior=0.5, hold=0.12, recovery=1.0)
    est.mu_hat, est.since_slip = 0.1, 0.0
    x, u = np.zeros(len(lab)), np.array([1.0, 1.0])
    res = sim.run(x0=x, torques=wmrgen.Constant(*u), t_end=0.05, mu=0.3)
    assert not res.slipped()
    o = m.outputs("noslip", res.x[-1], u)
    f, n = dict(zip(m.labels("noslip_outputs", "friction"), o["friction"])), o["normal_load"]
    used = max(f["demand_r"] / n[0], f["demand_l"] / n[1])  # the friction rolling used: a lower bound
    first = est.update(x, u, res.x[-1], 0.05)
    assert first == pytest.approx(max(0.1, used), rel=1e-12)
    est.update(x, u, res.x[-1], 0.05)
    assert est.mu_hat == pytest.approx(first, rel=1e-12)  # within `hold` (0.12 s) of the slip: kept
    for _ in range(3):
        est.update(x, u, res.x[-1], 0.05)
    assert first < est.mu_hat <= 0.5
    assert est.mu_hat == pytest.approx(first * math.exp(3 * 0.05 / 1.0), rel=1e-9)  # then recovers


def test_with_mu_replaces_every_friction_coefficient():
    m = wmrgen.Model("unequal_wheels")
    q = with_mu(m, m.parameters(), 0.123)
    for name in ("mu_r", "mu_l"):
        assert q[m.parameter_names.index(name)] == 0.123
    assert np.count_nonzero(q != m.parameters()) == 2


def test_friction_top_moves_every_coefficient_together():
    """The estimator's ceiling is Model.friction_ceiling's rule along the direction mu_hat moves:
    the same number for one coefficient, the joint limit where the condition couples them."""
    paper = wmrgen.Model("paper")
    assert friction_top(paper, paper.parameters()) == paper.friction_ceiling("mu")
    assert FrictionEstimator(paper, prior=0.5).bounds[1] == friction_top(paper, paper.parameters())
    m = wmrgen.Model("unequal_wheels")
    p = m.parameters()
    top = friction_top(m, p)

    def margins(mu):  # the load-transfer margins (a diagnostic: check_parameters does not refuse them)
        return np.array(m.function("parameter_check")(with_mu(m, p, mu))).ravel()

    assert margins(top).min() > 0 and margins(top / 0.99 * 1.001).min() < 0  # just above the joint limit
    assert top < 0.9 * min(m.friction_ceiling(n, p) for n in ("mu_r", "mu_l"))  # each alone goes higher
    assert FrictionEstimator(m, prior=0.5).bounds[1] == top


@pytest.fixture(scope="module")
def loops():
    """A floor of mu = 0.08 everywhere and a reference accelerating at 1.2 m/s^2 (> mu g): the
    slip-unaware controller spins the wheels; the slip-aware one limits the torques once it has
    seen the slip."""
    m = wmrgen.Model("paper")
    ref = Reference(straight1=3.0, radius=1.0, angle=0.0, straight2=0.0, speed=1.0, accel=1.2)
    floor = Floor(0.08)
    out = {}
    for aware in (False, True):
        c = make_controller(m, aware=aware, reference=ref, mu_hat=0.5)
        est = FrictionEstimator(m, prior=0.5) if aware else None
        out[aware] = (c, run_closed_loop(c, floor, 1.0, est, name=str(aware)))
    return out


def test_closed_loop_runs_and_the_aware_controller_slips_less(loops):
    (_, lu), (_, la) = loops[False], loops[True]
    for loop in (lu, la):
        assert len(loop.U) == 20 and loop.X.shape == (21, 13)
        assert np.abs(loop.U).max() <= 5.0 + 1e-6
        assert all(s in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for s in loop.statuses), loop.statuses
        assert np.all(np.isfinite(loop.solve_times)) and len(loop.solve_times) == 20
        assert loop.X[-1, 0] > 0.1  # it moved forward
    assert lu.time_slipping > 0.5  # wheel spin nearly all the time
    assert la.time_slipping < 0.5 * lu.time_slipping
    # the estimate came down to the floor's friction (the onset bound: the friction used when the
    # wheels began to slide, or a fit while they slide); the cones used it (less while sliding)
    assert 0.08 * 0.95 < la.mu_hat.min() < 0.08 * 1.25
    assert np.all(la.mu_cone <= la.mu_hat + 1e-12) and la.mu_cone.min() < la.mu_hat.min()


def test_aware_torques_respect_the_estimated_cone(loops):
    c, loop = loops[True]
    m, om = c.om.model, c.om
    f = om.friction_cones()
    checked = 0
    for k in range(len(loop.U)):
        if loop.mu_cone[k] > 0.2:
            continue  # before the first slip the estimate is the prior
        x = loop.X[k]
        held = m.manifest["modes"]["noslip"]["held_rows"]
        xp = np.array(m.function("velocity_reset")(x, [1.0 if r in held else 0.0 for r in range(3)], np.zeros(3),
                                                   m.parameters())[0]).ravel()
        p = with_mu(m, m.parameters(), loop.mu_cone[k])
        best = np.inf
        lim = np.array(f(xp, loop.U[k], p, np.zeros(2))[4]).ravel()
        total = float(np.array(om.outputs()(x=xp, u=loop.U[k], p=p)["contact_force"]).ravel()[2])
        for s in np.linspace(-1, 1, 801) * (lim.sum() + abs(total)):
            sq = np.array(f(xp, loop.U[k], p, [s, total - s])[0]).ravel()
            best = min(best, max(1 - sq[0] / lim[0] ** 2, 1 - sq[1] / lim[1] ** 2))
        assert best <= (1 - 0.15) ** 2 + 0.02, (k, best)  # the soft cone holds (up to its slack)
        checked += 1
    assert checked >= 10


def test_controller_rejects_bad_arguments():
    with pytest.raises(InputError, match="horizon"):
        make_controller("paper", aware=True, horizon=0)
    with pytest.raises(InputError, match="weights"):
        make_controller("paper", aware=True, weights={"speed": 1.0})
    with pytest.raises(InputError, match="order"):
        make_controller("paper", aware=False, order=3)
    with pytest.raises(InputError, match="reserve"):
        make_controller("paper", aware=True, reserve=1.5)
    with pytest.raises(InputError, match="mu_hat"):
        make_controller("paper", aware=True, mu_hat=-0.1)
