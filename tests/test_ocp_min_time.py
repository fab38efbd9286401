"""wmrgen.ocp.solve_min_time: the minimum-time problem of issue 13 (60 intervals, |T| <= 5 N m,
mu = 0.15, rest at the origin to rest at (2 m, 1 m, 0)) solves, and its solution is physical:
inside every friction cone, at the target, no faster than friction allows, and (with a friction
reserve) followed by the hybrid simulator without slipping.  Timings are in benchmarks/bench_ocp.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrgen.base.errors import InputError
from wmrgen.ocp import solve_min_time

MU, TARGET = 0.15, (2.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def plan():
    return solve_min_time("paper", TARGET, n=60, torque_max=5.0, mu=MU)


def test_plan_solves_and_is_feasible(plan):
    assert plan.success and plan.status == "Solve_Succeeded", plan.status
    assert plan.iterations < 100
    m = plan.om.model
    lab = list(m.state_labels)
    end = plan.X[-1]
    np.testing.assert_allclose([end[lab.index(k)] for k in ("x_c", "y_c", "phi")], TARGET, atol=1e-7)
    # at rest: the wheel rates are held at zero, and rolling makes every velocity vanish
    assert np.abs(end[[lab.index(k) for k in ("xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")]]).max() < 1e-6
    assert np.abs(plan.U).max() <= 5.0 + 1e-7
    # every rolling wheel inside its cone (scaled: 1 is the radius), and the split balanced
    assert plan.cone_values().min() > -1e-7
    f = plan.om.friction_cones()
    for k in range(len(plan.U)):
        bal = float(np.array(f(plan.X[k], plan.U[k], plan.p, plan.lat[k])[2]).ravel()[0])
        assert abs(bal) < 1e-6
    # the friction limit is used: some wheel rides on its cone
    assert plan.cone_values().min() < 1e-5
    # the reduced NLP (pose + velocities) reproduces the full-state RK4 exactly
    assert [lab[k] for k in plan.reduced] == ["x_c", "y_c", "phi", "xdot_c", "ydot_c", "phidot",
                                              "thetadot_r", "thetadot_l"]
    assert plan.reduction_error < 1e-9


def test_plan_is_no_faster_than_friction_allows(plan):
    # the mass centre moves sqrt(5) m (the heading is the same at both ends) from rest to rest
    # under a horizontal force of at most mu (N_r + N_l) = mu m g: T >= 2 sqrt(D / (mu g))
    g = plan.om.model.parameter_dict()["g"]
    bound = 2 * math.sqrt(math.hypot(2.0, 1.0) / (MU * g))
    assert bound < plan.T < 1.5 * bound
    # and the generated no-slip friction margins agree: non-negative up to the plan's tolerance
    out = plan.om.outputs()
    labels = plan.om.model.labels("noslip_outputs", "guard")
    worst = min(min(float(np.array(out(x=plan.X[k], u=plan.U[k], p=plan.p)["guard"]).ravel()[labels.index(lab)])
                    for lab in ("margin_lon_r", "margin_lon_l", "margin_lateral")) for k in range(len(plan.U)))
    assert worst > -1e-4


def test_other_formulations_agree(plan):
    # the C^2 margin (delta = 1 N: conservative by delta^2 / (2 mu N) ~ 0.02 N) and a cold start from rest
    margin = solve_min_time("paper", TARGET, mu=MU, cone="margin", cone_delta=1.0)
    rest = solve_min_time("paper", TARGET, mu=MU, guess="rest")
    assert margin.success and rest.success
    assert plan.T <= margin.T < plan.T * 1.002
    assert rest.T == pytest.approx(plan.T, rel=1e-7)


def test_replay_with_reserve_does_not_slip():
    reserve = solve_min_time("paper", TARGET, mu=MU, reserve=0.1)
    assert reserve.success
    r = reserve.replay()
    assert not r.slipped and r.time_slipping == 0.0
    assert r.position_error < 1e-3 and abs(r.heading_error) < 1e-3 and r.speed_at_end < 1e-3


def test_unequal_wheels_and_other_targets():
    pl = solve_min_time("unequal_wheels", {"x_c": 1.0, "y_c": -0.5, "phi": -0.4}, n=30, mu=0.3)
    assert pl.success
    lab = list(pl.om.model.state_labels)
    np.testing.assert_allclose(pl.X[-1, [lab.index("x_c"), lab.index("y_c"), lab.index("phi")]], [1.0, -0.5, -0.4],
                               atol=1e-7)
    assert pl.cone_values().min() > -1e-7


def test_bad_arguments():
    for kw, what in ((dict(n=1), "n"), (dict(torque_max=0), "torque_max"), (dict(reserve=1.5), "reserve"),
                     (dict(cone="cubic"), "cone"), (dict(guess="magic"), "guess"),
                     (dict(duration_bounds=(3, 1)), "duration_bounds"), (dict(hessian="bfgs"), "hessian"),
                     (dict(target=(1, 2)), "target"), (dict(target={"z": 1}), "target"),
                     (dict(x0=[0] * 5), "x0")):
        args = dict(target=TARGET, **kw) if "target" not in kw else kw
        with pytest.raises(InputError, match=what):
            solve_min_time("paper", **args)
