"""The compiled segment route (Options(integrator="c"), wmrgen.cbackend) against CVODES."""

from __future__ import annotations

import shutil
import warnings

import casadi as ca
import numpy as np
import pytest

from wmrgen.cases import run_case
from wmrgen.hybrid import RECORD_FIELDS, Options, Simulator, _Recorder
from wmrgen.reproduce import state
from wmrgen.torques import Constant, Expression, Sinusoid

pytestmark = pytest.mark.compiler

RUNS = {
    "I": ("I", {}),
    "III": ("III", {}),
    "II_mu0.1": ("II", {"mu": 0.1}),
    "III_spin": ("III", {"x0": state(thetadot_r=15.0, thetadot_l=15.0)}),
}


def _run(sim, name):
    case, kw = RUNS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no tipping or switch-limit warnings expected
        return run_case(case, simulator=sim, **kw)


@pytest.fixture(scope="module")
def sims():
    return {(integ, rtol): Simulator("paper", Options(rtol=rtol, integrator=integ))
            for integ in ("c", "cvodes") for rtol in (1e-8, 1e-10)}


@pytest.fixture(scope="module")
def runs(sims):
    return {(name, integ, rtol): _run(sims[(integ, rtol)], name)
            for name in RUNS for integ in ("c", "cvodes") for rtol in (1e-8, 1e-10)}


def _common(a, b):
    """Indices of the samples at (nearly) the same times in both runs, one per time,
    away from the switches (where a time carries a pre- and a post-reset sample)."""
    ta, tb = np.round(a.t, 9), np.round(b.t, 9)
    sw = np.round([s.time for s in a.switches] + [s.time for s in b.switches], 9)
    common = np.setdiff1d(np.intersect1d(ta, tb), sw)
    ia = np.searchsorted(ta, common)
    ib = np.searchsorted(tb, common)
    return ia, ib


# (at rtol 1e-8 the slip-to-stick times of CVODES are ill-conditioned: up to 1.4e-5 s apart)
@pytest.mark.parametrize("rtol, t_tol", [(1e-10, 1e-7), (1e-8, 2e-5)])
@pytest.mark.parametrize("name", list(RUNS))
def test_c_route_agrees_with_cvodes(runs, name, rtol, t_tol):
    a, b = runs[(name, "c", rtol)], runs[(name, "cvodes", rtol)]
    assert a.status == b.status == "completed"
    assert [(s.from_mode, s.to_mode) for s in a.switches] == [(s.from_mode, s.to_mode) for s in b.switches]
    if a.switches:
        dt = np.abs(np.array([s.time for s in a.switches]) - np.array([s.time for s in b.switches]))
        assert dt.max() < t_tol, dt
    # common sample times: the grid up to the first switch (after a switch the two routes
    # sample different grids), and the end
    ia, ib = _common(a, b)
    assert len(ia) >= (2 if a.switches and a.switches[0].time < 1.0 else 50)
    assert np.array_equal(a.mode[ia], b.mode[ib])
    # and the states right after every switch
    post_a = np.nonzero(np.r_[False, a.t[1:] == a.t[:-1]])[0]
    post_b = np.nonzero(np.r_[False, b.t[1:] == b.t[:-1]])[0]
    ia, ib = np.r_[ia, post_a], np.r_[ib, post_b]
    scale = np.maximum(1.0, np.abs(b.x[ib]))
    tol = 1e-6 if rtol == 1e-10 else 1e-4  # rtol 1e-8: both routes carry ~1e-6 s switching-time errors
    assert np.max(np.abs(a.x[ia] - b.x[ib]) / scale) < tol
    # the recorded outputs come from the same generated functions
    for k in ("normal_load", "traction", "power"):
        da = np.abs(a.data[k][ia] - b.data[k][ib]) / np.maximum(1.0, np.abs(b.data[k][ib]))
        assert da.max() < 100 * tol, k
    assert a.t[-1] == pytest.approx(10.0, abs=1e-12)
    assert len(a.t) >= 1001


@pytest.mark.parametrize("name", list(RUNS))
def test_power_balance_and_drift(runs, sims, name):
    r = runs[(name, "c", 1e-8)]
    sim = sims[("c", 1e-8)]
    p = sim.model.parameters(mu=r.parameters["mu"])
    ke = r.kinetic_energy[:, 0]
    W = r.work[:, 0] + r.work[:, 1]
    post = np.nonzero(np.r_[False, r.t[1:] == r.t[:-1]])[0]
    assert len(post) == len(r.switches)
    jumps = np.zeros(len(r.t))
    for k, s in zip(post, r.switches):
        jumps[k:] += s.energy_jump
    residual = ke - ke[0] - W - jumps
    assert np.max(np.abs(residual)) < 1e-6 * max(1.0, np.abs(ke).max())
    assert np.isclose(sim.model.energy(r.x[-1], p), ke[-1])
    rolling = r.mode == "noslip"
    assert rolling.any()
    assert np.max(np.abs(r.slip_velocities[rolling])) < 1e-8
    sliding = r.mode != "noslip"
    if sliding.any():
        assert np.all(r.power[sliding, 1] <= 1e-9)
    for arr in r.data.values():
        assert np.all(np.isfinite(arr))


def test_the_grid_and_samples(runs):
    r = runs[("III", "c", 1e-8)]
    assert len(r.t) == 1001 and np.allclose(np.diff(r.t), 0.01, atol=1e-12)
    assert list(r.data) == ["u", "slip_velocity", "normal_load", "traction", "contact_force", "friction",
                            "power", "work", "kinetic_energy"]
    assert np.allclose(r.u, [3.0, 5.0])


def test_record_matches_casadi(sims):
    """wm_record (guards, then the RECORD_FIELDS rows) equals the CasADi record."""
    sim = sims[("c", 1e-8)]
    from wmrgen import cbackend
    from wmrgen.hybrid import _c_torque_law

    backend = cbackend.load(sim.model)
    law = Sinusoid((1.0, 2.0), 0.7, (0.1, 0.3), (0.5, -0.2))
    p = sim.model.parameters(mu=0.4)
    rec = _Recorder(sim, law, p)
    rng = np.random.default_rng(3)
    for mode in sim.modes:
        x = rng.normal(size=13)
        v = backend.record(mode, 0.37, x, p, _c_torque_law(law))
        ref = rec.evaluate(mode, np.array([0.37]), x.reshape(-1, 1))[:, 0]
        assert v.shape == ref.shape
        assert np.allclose(v, ref, rtol=1e-12, atol=1e-12), mode
    assert RECORD_FIELDS[0] == "u"


def test_zero_slip_never_gives_nan():
    sim = Simulator("paper", Options(integrator="c"))
    r = sim.run(torques=(0.0, 0.0), t_end=0.5, mode="slip")
    for name, arr in r.data.items():
        assert np.all(np.isfinite(arr)), name
    r = sim.run(torques=(1.0, -1.0), t_end=0.5)
    assert np.all(np.isfinite(r.x))


def test_other_torque_laws_fall_back_to_cvodes():
    law = Expression(lambda t, x: ca.vertcat(3.0 + 0 * t, 5.0), "constant, as an expression")
    a = Simulator("paper", Options(integrator="c")).run(torques=law, t_end=1.0)
    b = Simulator("paper", Options(integrator="cvodes")).run(torques=law, t_end=1.0)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.x, b.x)
    c = Simulator("paper", Options(integrator="c")).run(torques=Constant(3.0, 5.0), t_end=1.0)
    assert np.allclose(c.x[-1], b.x[-1], rtol=1e-6, atol=1e-9)


def test_drift_in_the_rhs_gives_the_same_run():
    """The split drift correction (default) and the unsplit one (as in CVODES) agree."""
    from wmrgen import cbackend

    sim = Simulator("paper", Options(rtol=1e-10, integrator="c"))
    a = run_case("II", simulator=sim, mu=0.1, t_end=4.0)
    backend = cbackend.load(sim.model)
    try:
        backend.drift = "rhs"
        b = run_case("II", simulator=sim, mu=0.1, t_end=4.0)
    finally:
        backend.drift = "split"
    assert [(s.from_mode, s.to_mode) for s in a.switches] == [(s.from_mode, s.to_mode) for s in b.switches]
    assert max(abs(s.time - q.time) for s, q in zip(a.switches, b.switches)) < 1e-7
    ia, ib = _common(a, b)
    assert np.max(np.abs(a.x[ia] - b.x[ib]) / np.maximum(1.0, np.abs(b.x[ib]))) < 1e-6


def test_integrator_option_is_checked():
    from wmrgen.errors import InputError

    with pytest.raises(InputError, match="'cvodes', 'scipy' or 'c'"):
        Options(integrator="rk4").checked()
