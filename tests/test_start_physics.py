"""Issue 20, items 2-4: a robot that tips at the start ends as tipped (every route, the
sweep), the load-transfer bound (eq. 26) is a diagnostic and not a refusal, and every
energy figure includes the potential energy (slopes)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import TippingWarning

ROUTES = ("c", "cvodes", "scipy")
# (model, constant input): each tips at t = 0 (the castor lifts: its load in the mode the
# generated select would start in is <= 0); dc_motor at its rated 24 V (models/dc_motor.toml)
START_TIPS = [("castor", 15.0), ("coulomb_static", 30.0), ("dc_motor", 24.0)]


def _route(route: str) -> None:
    if route == "c":
        from wmrgen.sim import core
        if not core.available():
            pytest.skip("no C compiler")


def _run(model: str, u: float, route: str, t_end: float = 1.0, **kw):
    sim = wmrgen.Simulator(model, wmrgen.Options(integrator=route))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = sim.run(torques=(u, u), t_end=t_end, **kw)
    return res, [w for w in caught if issubclass(w.category, TippingWarning)]


# ---- item 2: tipping at the start ---------------------------------------------------------
@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("model, u", START_TIPS)
def test_a_robot_tipping_at_the_start_ends_tipped_with_the_initial_sample(model, u, route):
    _route(route)
    res, tips = _run(model, u, route)
    assert res.status == "tipped", (res.status, res.message)
    assert len(tips) == 1 and "reached zero at t = 0 s" in str(tips[0].message)
    assert "normal load N_castor of contact castor" in res.message
    assert len(res.t) >= 1 and res.t[0] == 0.0 and res.t[-1] == 0.0
    assert np.array_equal(res.x[0], np.zeros(len(res.state_labels)))
    # the recorded fields of that sample are computed, finite, and show the vanishing load
    N = res.normal_load[-1]
    assert np.all(np.isfinite(N)) and N.min() <= 0
    assert res.summary()  # the summary of a one-sample run works


@pytest.mark.compiler
@pytest.mark.parametrize("model, u", START_TIPS)
def test_run_batch_and_the_sweep_summary_report_a_start_tip(model, u):
    from wmrgen.sweep import STATUS, ChunkInput
    from wmrgen.sweep.worker import batch_chunk, simulate_chunk
    sim = wmrgen.Simulator(model)
    out = sim.run_batch(np.tile(sim.model.parameters(), (2, 1)), (u, u), t_end=1.0)
    assert out["status"].tolist() == ["tipped", "tipped"]
    assert out["t_end"].tolist() == [0.0, 0.0]
    m = sim.model
    inp = ChunkInput(model, m.manifest["model"]["structure_hash"], wmrgen.__version__, {"integrator": "c"},
                     tuple(m.modes),
                     np.arange(1, dtype=np.int64), m.parameters()[None, :], np.zeros((1, len(m.state_labels))),
                     "constant", np.array([[u, u]]), np.full(1, 1.0), np.zeros(1, bool))
    fast, slow = batch_chunk(inp), simulate_chunk(inp)
    res, _ = _run(model, u, "c")
    for o in (fast, slow):
        assert [STATUS[s] for s in o.status] == ["tipped"]
        assert o.message == [res.message]
        assert o.t_final.tolist() == [0.0]


@pytest.mark.parametrize("model, u", START_TIPS[:1])
def test_the_cli_exits_on_a_start_tip_as_on_a_later_tip(model, u):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(__import__("pathlib").Path(wmrgen.__file__).parents[1]),
                                                      os.environ.get("PYTHONPATH", "")]))
    start = subprocess.run([sys.executable, "-m", "wmrgen.cli", "simulate", "--model", model, "--torques", str(u),
                            "--t-end", "1"], capture_output=True, text=True, env=env)
    assert "no contact mode" not in start.stderr + start.stdout
    assert "tips" in start.stderr + start.stdout and "Traceback" not in start.stderr
    # a later tip: the paper's robot with a high mass centre turning in place (load N_r)
    later = subprocess.run([sys.executable, "-m", "wmrgen.cli", "simulate", "--model", "paper", "--torques=-8,8",
                            "--param", "mu=1.0", "--param", "h=0.35", "--t-end", "5"],
                           capture_output=True, text=True, env=env)
    assert "tips" in later.stderr + later.stdout, later.stderr
    assert start.returncode == later.returncode != 0


def test_select_tells_a_tip_from_its_loads():
    """The generated select's tip output: (-1, -1) where a mode is found; at the castor's
    start tip the mode it would take and its vanishing load, whose value (the generated
    crossing function) is <= 0 there while the other crossings of that mode clear zero."""
    sim = wmrgen.Simulator("castor")
    hy, spec, p = sim.hybrid, sim.spec, sim.model.parameters()
    x0, nf = np.zeros(len(sim.model.state_labels)), 2 * len(spec.wheels)
    m, _, tip = hy.choose(x0, np.array([2.0, 2.0]), p, sim.h, np.zeros(nf), -1)
    assert m == spec.names.index("noslip") and tip == (-1, -1)
    m, _, (tm, tk) = hy.choose(x0, np.array([15.0, 15.0]), p, sim.h, np.zeros(nf), -1)
    assert m == -1 and spec.modes[tm].name == "noslip" and spec.modes[tm].crossings[tk].label == "N_castor"
    c, _ = hy.crossings("noslip", x0, np.array([15.0, 15.0]), p, sim.h)
    roles = [cr.role for cr in spec.modes[tm].crossings]
    assert c[tk] <= 0 and all(v > 0 for v, r in zip(c, roles) if r != "load")


# ---- item 3: the load-transfer bound is a diagnostic ------------------------------------------
@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("model, mu, u", [("castor", 0.9, 2.0), ("payload", 0.75, 2.0)])
def test_a_rolling_run_past_the_load_transfer_bound_completes(model, mu, u, route):
    _route(route)
    res, tips = _run(model, u, route, t_end=2.0, mu=mu)
    assert res.status == "completed" and not tips and not res.slipped()
    assert res.t[-1] == pytest.approx(2.0) and np.all(res.normal_load > 0)
    m = wmrgen.Model(model)
    (label, value, holds, _), = [d for d in m.diagnostics(m.parameters(mu=mu)) if d[0] == "load_transfer"]
    assert not holds and value <= 0  # past the bound: reported, not refused


@pytest.mark.parametrize("route", ROUTES)
def test_loads_that_really_reach_zero_still_tip(route):
    """The paper's robot turning in place with a high mass centre: the inner load reaches zero."""
    _route(route)
    sim = wmrgen.Simulator("paper", wmrgen.Options(integrator=route))
    with pytest.warns(TippingWarning):
        res = sim.run(torques=(-8.0, 8.0), t_end=5.0, mu=1.0, h=0.35)
    assert res.status == "tipped" and 0 < res.t[-1] < 5.0
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.normal_load))
    assert res.normal_load[-1].min() == pytest.approx(0.0, abs=1e-3 * res.normal_load[0].sum())


@pytest.mark.parametrize("route", ROUTES)
def test_far_past_the_bound_a_sliding_run_ends_with_a_clear_status(route):
    """mu h / b = 4 (paper: the bound is mu h / b < 1): the sliding modes' load system can
    turn singular (2 + a (d_r - d_l) = 0 for a = mu h / b).  Spinning wheels at the start
    (sliding, unequal longitudinal slips): the run ends tipped or completes -- every
    sample finite, no NaN, no crash."""
    _route(route)
    m = wmrgen.Model("paper")
    b = m.parameter_dict()["b"]
    p = m.parameters(mu=1.0, h=4.0 * b)
    x0 = np.zeros(len(m.state_labels))
    x0[m.state_labels.index("thetadot_r")] = 30.0
    x0[m.state_labels.index("thetadot_l")] = -10.0
    sim = wmrgen.Simulator(m, wmrgen.Options(integrator=route))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TippingWarning)
        res = sim.run(x0=x0, torques=(5.0, -5.0), t_end=2.0, p=p)
    assert res.status in ("tipped", "completed")
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.normal_load))
    if res.status == "tipped":
        assert res.normal_load[-1].min() <= 1e-6 * np.abs(res.normal_load[0]).sum()
    else:
        assert np.all(res.normal_load >= 0)


def test_export_model_takes_parameter_values():
    from wmrgen.ocp import export_model
    om = export_model("paper", "noslip", mu=0.3)
    m = wmrgen.Model("paper")
    assert om.p_default[m.parameter_names.index("mu")] == 0.3
    q = m.parameters(mu=0.5, h=0.3)
    om = export_model("paper", "noslip", p=q)
    assert np.array_equal(om.p_default, q)
    om = export_model("castor", "noslip", mu=0.9)  # past the load-transfer bound: not refused
    assert om.p_default[wmrgen.Model("castor").parameter_names.index("mu")] == 0.9
    with pytest.raises(wmrgen.base.errors.InputError, match="m_p"):
        export_model("paper", "noslip", m_p=0.0)  # what cannot be simulated is still refused


def test_model_still_refuses_what_cannot_be_simulated():
    m = wmrgen.Model("castor")
    for bad in ({"m_p": 0.0}, {"r": -0.1}, {"mu": -0.2}):
        with pytest.raises(wmrgen.base.errors.InputError):
            m.parameters(**bad)
    m.parameters(mu=0.9)  # past the bound: accepted
    with pytest.raises(wmrgen.base.errors.InputError, match="mu_k_below_mu_s"):
        wmrgen.Model("coulomb_static").parameters(mu_k=0.5)


def test_a_sweep_past_the_bound_is_accepted_and_its_refusing_conditions_still_refuse():
    from wmrgen.base.errors import InputError
    from wmrgen.sweep import Sweep
    sw = Sweep("paper", grid={"h": [0.2, 3.0]}, torque={"law": "constant", "T_r": 1.0, "T_l": 1.0}, t_end=1.0)
    assert sw.n_runs == 2  # the load-transfer bound fails at h = 3: a diagnostic, not a refusal
    with pytest.raises(InputError, match="mu_k_below_mu_s"):
        Sweep("coulomb_static", grid={"mu_k": [0.1, 0.5]}, torque={"law": "constant", "T_r": 1.0, "T_l": 1.0},
              t_end=1.0)


def test_info_reports_the_load_transfer_diagnostic():
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "wmrgen.cli", "info", "--model", "castor"], capture_output=True,
                       text=True, env=env)
    assert r.returncode == 0 and "load_transfer" in r.stdout and "not refused" in r.stdout


# ---- item 4: energy on slopes -----------------------------------------------------------
SLOPES = ["slope", "combined"]


@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("model", SLOPES)
def test_results_energy_balance_includes_the_potential_energy(model, route):
    _route(route)
    sim = wmrgen.Simulator(model, wmrgen.Options(integrator=route, rtol=1e-11, atol=1e-12))
    res = sim.run(torques=(1.0, 0.5), t_end=5.0)
    assert res.status == "completed"
    V = res.potential_energy[:, 0]
    assert abs(V[-1] - V[0]) > 1.0  # the robot moves on the slope: the potential energy matters
    assert abs(res.energy_balance()[-1]) < 1e-6, res.energy_balance()[-1]
    assert "balance residual" in res.summary()


@pytest.mark.compiler
@pytest.mark.parametrize("model", SLOPES)
def test_sweep_energy_error_includes_the_potential_energy(model):
    from wmrgen.sweep import ChunkInput
    from wmrgen.sweep.worker import batch_chunk, simulate_chunk
    m = wmrgen.Model(model)
    opts = {"integrator": "c", "rtol": 1e-11, "atol": 1e-12}
    inp = ChunkInput(model, m.manifest["model"]["structure_hash"], wmrgen.__version__, opts, tuple(m.modes),
                     np.arange(2, dtype=np.int64), np.tile(m.parameters(), (2, 1)), np.zeros((2, len(m.state_labels))),
                     "constant", np.array([[1.0, 0.5], [0.0, 0.0]]), np.full(2, 5.0), np.array([False, True]))
    for out in (batch_chunk(inp), simulate_chunk(inp)):
        assert np.all(np.abs(out.energy_error) < 1e-6), out.energy_error
        assert math.isfinite(float(out.kinetic_energy[1])) and out.kinetic_energy[1] > 1.0  # it rolls downhill
