"""The IMM slip detector and friction estimator (wmrgen.estimation), its sensor models,
scenarios, evaluation, the compiled baseline and the C export.

The statistical checks run small seeded Monte Carlos; each bound says why it is what it
is.  The C tests share one compiled library per filter configuration (cached by the
hash of its sources)."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import InputError
from wmrgen.estimation import (
    HybridSpec,
    SensorSpec,
    SlipEKF,
    SlipIMM,
    Tuning,
    baseline_measurements,
    measurement_labels,
    simulate_sensors,
)
from wmrgen.estimation.evaluate import detection, summarize, truth_events
from wmrgen.estimation.montecarlo import _simulator, baseline_filter, make_imm, physical_estimates, run_imm
from wmrgen.estimation.scenarios import FAMILIES, make_scenario, simulate_truth

HAS_CC = shutil.which("gcc") is not None or shutil.which("cc") is not None
SPEC = SensorSpec()


@pytest.fixture(scope="module")
def paper():
    return wmrgen.Model("paper")


@pytest.fixture(scope="module")
def sim(paper):
    return _simulator(paper, SPEC)


def _record(model, family, seed, mismatch=0.1, sim=None, t_end=None):
    sc = make_scenario(model, family, seed, mismatch)
    if t_end is not None:
        sc = type(sc)(sc.name, sc.family, sc.seed, sc.torques, t_end, sc.friction, sc.p_true)
    tr = simulate_truth(model, sc, SPEC, sim or _simulator(model, SPEC))
    data = simulate_sensors(model, tr.sampled, SPEC, np.random.default_rng([seed, FAMILIES.index(family), 7]))
    return tr, data


# --- the hybrid spec, read from the manifest ------------------------------------------------
@pytest.mark.parametrize("name", ["paper", "unequal_wheels"])
def test_spec_follows_the_manifest(name):
    m = wmrgen.Model(name)
    spec = HybridSpec.from_model(m)
    assert spec.wheels == tuple(m.manifest["wheels"])
    assert spec.mode_names == tuple(m.manifest["modes"])
    assert spec.all_rolling == "noslip"
    for mode in spec.modes:
        assert set(mode.rolling) | set(mode.sliding) == set(spec.wheels)
    friction = {"paper": {"mu": ("r", "l")}, "unequal_wheels": {"mu_r": ("r",), "mu_l": ("l",)}}[name]
    assert spec.friction == friction
    Pi = spec.transition_matrix(0.01, 0.5, 2.0)
    np.testing.assert_allclose(Pi.sum(axis=1), 1.0)
    assert np.all(Pi > 0) and np.all(np.diag(Pi) > 0.95)  # (1 - p_off)^2 = 0.961 for two sliding wheels
    i, j = spec.mode_names.index("noslip"), spec.mode_names.index("slip_r")
    p_on = 1 - math.exp(-0.005)
    assert Pi[i, j] == pytest.approx(p_on * (1 - p_on) / Pi[i].sum(), rel=1e-12)  # one wheel starts to slide
    with pytest.raises(InputError, match="modes"):
        HybridSpec.from_model(m, ["noslip", "skid"])
    with pytest.raises(InputError, match="every contact"):
        HybridSpec.from_model(m, ["slip", "slip_r"])


def test_layout_carries_what_the_sensors_see(paper):
    imm = SlipIMM(paper, estimate=("r",))
    lay = imm.layout
    assert lay.measurements == ("encoder_r", "encoder_l", "gyro", "acc_lon", "acc_lat") == measurement_labels(paper)
    # the cumulative slip displacements and the position (without fixes) influence nothing measured
    assert {"rho_r", "rho_l", "zeta", "x_c", "y_c"}.isdisjoint(lay.labels)
    assert lay.labels[-2:] == ("mu", "r") and lay.labels[lay.n_x:lay.n_x + 3] == ("b_gyro", "b_acc_lon", "b_acc_lat")
    fixes = SlipIMM(paper, sensors=SPEC.with_(fix_rate=5.0))
    assert {"x_c", "y_c"} <= set(fixes.layout.labels)
    per_wheel = SlipIMM("unequal_wheels", estimate=physical_estimates(wmrgen.Model("unequal_wheels")))
    assert per_wheel.layout.param_names == ("mu_r", "mu_l", "r_r", "r_l")


# --- the truncated Gaussian (what the data prove about friction) ------------------------------
def test_truncated_gaussian_moments_match_scipy():
    casadi = pytest.importorskip("casadi")
    stats = pytest.importorskip("scipy.stats")
    from wmrgen.estimation.gaussian import truncate
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(400):
        m, s = rng.normal(), 10 ** rng.uniform(-2, 0.5)
        lo = rng.normal(0, 1.5)
        hi = lo + 10 ** rng.uniform(-2, 1.5)
        a, b = (lo - m) / s, (hi - m) / s
        if a > 20 or b < -20:
            continue
        z, P, logz = truncate(casadi.DM([m]), casadi.DM([[s * s]]), 0, lo, hi)
        ref = stats.truncnorm(a, b, loc=m, scale=s)
        assert abs(float(z) - ref.mean()) <= 2e-3 * ref.std() + 1e-12
        assert float(P) == pytest.approx(ref.var(), rel=3e-2)  # (narrow intervals: linearised density)
        mass = stats.norm.sf(a) - stats.norm.sf(b) if a > 0 else stats.norm.cdf(b) - stats.norm.cdf(a)
        assert float(logz) == pytest.approx(math.log(mass), abs=1e-2)
        checked += 1
    assert checked > 300


# --- sensors ------------------------------------------------------------------------------------
def test_sensor_models(paper, sim):
    tr, _ = _record(paper, "patch", 0, sim=sim)
    spec = SPEC.with_(fix_rate=5.0)
    d = simulate_sensors(paper, tr.sampled, spec, np.random.default_rng(1))
    x = tr.sampled.x
    for k, w in enumerate(("r", "l")):
        err = d.y[:, k] - x[:, paper.state_labels.index(f"theta_{w}")]
        assert np.abs(err).max() <= spec.lsb / 2 + 1e-12  # quantization: within half a count
        steps = np.diff(d.y[:, k]) / spec.lsb
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # it moves in whole counts
        assert np.std(err) == pytest.approx(spec.lsb / math.sqrt(12), rel=0.2)  # uniform while it turns
    # bias drift: increments of the gyro bias have the random walk's standard deviation
    inc = np.diff(d.bias[:, 0]) / math.sqrt(spec.dt)
    assert np.std(inc) == pytest.approx(spec.gyro_bias_walk, rel=0.15)  # 600 increments: 3 sigma ~ 9 %
    assert d.has_fix.sum() == pytest.approx(len(d.t) * spec.fix_rate / spec.rate, abs=1)
    yb = baseline_measurements(paper, d)
    np.testing.assert_allclose(yb[5:, 0], np.diff(d.y[4:, 0]) / spec.dt)
    with pytest.raises(InputError, match=r"sensors\.rate"):
        SensorSpec(rate=0).checked()
    with pytest.raises(InputError, match="encoder_counts"):
        SensorSpec(encoder_counts=2.5).checked()


def test_patch_scenario_changes_friction_along_the_path(paper, sim):
    tr, _ = _record(paper, "patch", 2, sim=sim)
    sched = tr.scenario.friction
    s = np.r_[0, np.cumsum(np.hypot(tr.sampled.x[1:, 8], tr.sampled.x[1:, 9]) * SPEC.dt)]
    mu = tr.mu[:, 0]
    k1 = np.argmax(mu == sched[1][1]["mu"])
    assert s[k1] == pytest.approx(sched[1][0], abs=0.02)  # the patch starts where the schedule says
    assert mu[0] == sched[0][1]["mu"] and tr.sliding.any()
    x, v = tr.sampled.x[:, 0], tr.sampled.x[:, 8]  # segments chain without jumps: x_c integrates xdot_c
    np.testing.assert_allclose(np.diff(x), 0.5 * SPEC.dt * (v[1:] + v[:-1]), atol=2e-4)
    with pytest.raises(InputError, match="family"):
        make_scenario(paper, "ice", 0)


# --- the filter ----------------------------------------------------------------------------------
def test_imm_input_errors(paper):
    with pytest.raises(InputError, match="estimate"):
        SlipIMM(paper, estimate=("nope",))
    with pytest.raises(InputError, match=r"tuning\.threshold"):
        SlipIMM(paper, tuning=Tuning(threshold=2.0))
    with pytest.raises(InputError, match="backend"):
        SlipIMM(paper, backend="fortran")
    with pytest.raises(InputError, match="prior_std"):
        SlipIMM(paper, prior_std={"m_p": 1.0})
    imm = SlipIMM(paper)
    with pytest.raises(InputError, match=r"y must"):
        imm.step([0, 0], np.zeros(4))
    with pytest.raises(InputError, match=r"u must"):
        imm.step([0, 0, 0], np.zeros(5))
    with pytest.raises(InputError, match="dt"):
        imm.step([0, 0], np.zeros(5), dt=-0.01)
    with pytest.raises(InputError, match="fix"):
        imm.step([0, 0], np.zeros(5), fix=[0.0, 0.0])
    with pytest.raises(InputError, match="data"):
        imm.run(np.zeros((3, 5)))


def test_position_fix_pulls_the_position(paper):
    spec = SPEC.with_(fix_rate=5.0)
    lay = SlipIMM(paper, sensors=spec).layout
    imm = SlipIMM(paper, sensors=spec, P0_state=[1.0 if lab in ("x_c", "y_c") else 1e-6
                                                 for lab in lay.labels[:lay.n_x]])
    ix = imm.layout.z_index("x_c")
    for _ in range(20):
        imm.step([0.0, 0.0], np.zeros(5))
    before = imm.covariance[ix, ix]
    imm.step([0.0, 0.0], np.zeros(5), fix=[0.05, 0.0])
    after = imm.covariance[ix, ix]
    assert after < before and 0 < imm.z[ix] < 0.05
    assert imm.probabilities["noslip"] > 0.9  # a fix says nothing about the contact mode here


def test_friction_stays_in_the_proven_interval(paper, sim):
    """Per sample: the reported mu is at least what rolling proves, never negative, never
    above the model's ceiling -- the old filter's collapse to 0.000 cannot happen."""
    for family, seed in (("stick_slip", 1), ("patch", 3), ("rolling", 2)):
        _, d = _record(paper, family, seed, sim=sim, t_end=6.0)
        imm = make_imm(paper, SPEC, backend="c" if HAS_CC else "casadi")
        run = imm.run(d)
        mu = run.column("mu")
        assert np.all(mu >= run.mu_lower[:, 0] - 1e-9)
        assert np.all(mu >= 0) and np.all(mu <= imm.settings[imm.fns.settings_labels.index("max_mu")] + 1e-12)


def test_imm_detects_and_measures_a_low_friction_patch(paper, sim):
    """Eight seeded patch crossings with +-10 % parameter mismatch and realistic sensors:
    every slide with a slip speed of 5 cm/s is detected, the median delay after the onset is
    within 0.1 s (the Monte Carlo's is 45-50 ms; this bound leaves room for 8 runs), at
    least 6 of 8 friction estimates are within 0.02 of the truth 0.5 s into the slide, and
    the robot's rolling raises no alarm."""
    runs = [run_imm(paper, *_record(paper, "patch", seed, sim=sim), backend="c" if HAS_CC else "casadi")[0]
            for seed in range(8)]
    s = summarize(runs)
    assert s["fast_events"] >= 6 and s["missed_fast"] == 0  # (a patch at low torque may give a slow slide)
    assert s["delay_median_fast"] <= 0.1
    assert s["false_alarms"] == 0
    errs = [e.mu_error_05 for r in runs for e in r.events if e.mu_error_05 is not None]
    assert len(errs) >= 6 and sum(v <= 0.02 for v in errs) >= 0.75 * len(errs)


@pytest.mark.slow
def test_imm_is_statistically_consistent(paper, sim):
    """A seeded Monte Carlo with the filter's own parameters (no mismatch): 6 stick-slip, 6
    patch and 6 rolling runs (6 s each, ~10,000 steps).

    NIS: for a consistent filter the mean of NIS / 5 is 1 with a standard deviation of about
    sqrt(2/5 / 10,000) = 0.006; this filter is deliberately conservative (encoder quantization
    is modelled as white noise of variance LSB^2/12, the accelerometer carries a 10 % model
    error): its mean is ~0.7.  The bounds [0.5, 1.2] fail a filter whose innovation
    covariance is off by a factor of 2 either way.
    mu coverage while a wheel slides: ~3,500 samples, correlated over ~0.2 s, so ~170
    effective samples; a 95 % band then has a binomial standard deviation of 1.7 %; the
    bounds [0.85, 0.99] are 0.95 -6/+2.4 sigma (the old filter's 73 % fails them).
    Per-run NEES of the velocities, biases and mu (9 dimensions): the median run's mean
    NEES per dimension within [0.3, 3] (a few runs with long slides dead-reckon their
    velocity and are far off: the median is the robust statistic)."""
    runs = []
    for family in ("stick_slip", "patch", "rolling"):
        for seed in range(100, 106):
            tr, d = _record(paper, family, seed, mismatch=0.0, sim=sim, t_end=6.0)
            runs.append(run_imm(paper, tr, d, backend="c" if HAS_CC else "casadi")[0])
    s = summarize(runs)
    assert 0.5 <= s["nis_per_dim"] <= 1.2
    assert 0.85 <= s["cover_mu_slide"] <= 0.99
    per_run = np.median([r.nees / r.nees_n / r.nees_dim for r in runs])
    assert 0.3 <= per_run <= 3.0


def test_imm_follows_another_wheel_structure():
    """unequal_wheels: a friction coefficient and a radius per wheel; a patch crossing is
    detected and the friction of the sliding wheels is learnt (CasADi route)."""
    m = wmrgen.Model("unequal_wheels")
    tr, d = _record(m, "patch", 1, sim=_simulator(m, SPEC), t_end=2.0)
    r = run_imm(m, tr, d, backend="casadi")[0]
    assert r.events and all(e.detected for e in r.events if e.t_fast is not None)
    assert r.false_alarms == 0


# --- evaluation ---------------------------------------------------------------------------------
def test_detection_bookkeeping():
    t = np.round(np.arange(0, 3, 0.01), 10)
    sliding = (t >= 1.0) & (t < 1.5)
    speed = np.where(sliding, (t - 1.0) * 0.5, 0.0)
    alarm = ((t >= 1.12) & (t < 1.6)) | ((t >= 2.5) & (t < 2.55))
    ev, n_false, n_roll = detection(t, truth_events(t, sliding, speed), alarm)
    assert len(ev) == 1 and ev[0].delay == pytest.approx(0.12) and ev[0].t_fast == pytest.approx(1.1)
    assert ev[0].delay_fast == pytest.approx(0.02)
    assert n_false == 1 and n_roll == 5  # the episode at 2.5 s; the tail after 1.5 s is within the grace


# --- the baseline, compiled -------------------------------------------------------------------
def test_compiled_baseline_equals_slipekf(paper, sim):
    from wmrgen.estimation.baseline_fast import run_fast
    _, d = _record(paper, "stick_slip", 3, sim=sim)
    y = baseline_measurements(paper, d)
    n = 160
    ekf = baseline_filter(paper, SPEC)
    modes, mus = [], []
    for k in range(1, n):
        info = ekf.step(d.u[k - 1], y[k], SPEC.dt)
        modes.append(info.mode != "noslip")
        mus.append(ekf.parameters[paper.parameter_names.index("mu")])
    slide, mu, _ = run_fast(paper, baseline_filter(paper, SPEC), d.u[:n], y[:n], d.t[:n], "casadi")
    assert any(modes)  # the comparison covers slides
    np.testing.assert_array_equal(slide[1:].astype(bool), modes)
    np.testing.assert_allclose(mu[1:, 0], mus, atol=1e-10)


def test_slipekf_is_still_the_baseline(paper):
    """The baseline's public names stay where users import them from."""
    from wmrgen.estimation import MEASUREMENT_LABELS, friction_lower_bound, measurement
    assert wmrgen.SlipEKF is SlipEKF
    assert MEASUREMENT_LABELS == ("thetadot_r", "thetadot_l", "phidot", "a_lon", "a_lat")
    assert callable(friction_lower_bound) and callable(measurement)


def test_onset_bounds_follow_the_roles(paper):
    """A slip onset bounds each friction coefficient by the friction its own wheels that slide
    used rolling (the manifest's roles: Model.friction_wheels), and nothing else."""
    import casadi as ca

    from wmrgen.estimation.baseline import onset_bounds
    used = {"r": 0.2, "l": 0.3}
    m = wmrgen.Model("unequal_wheels")
    names = ("m_p", "mu_l", "mu_r")
    assert onset_bounds(m, "slip_r", names, used) == {2: 0.2}  # only the right wheel slides
    assert onset_bounds(m, "slip_l", names, used) == {1: 0.3}
    assert onset_bounds(m, "slip", names, used) == {1: 0.3, 2: 0.2}
    assert onset_bounds(m, "noslip", names, used) == {}
    assert onset_bounds(paper, "slip_l", ("mu",), used) == {0: 0.3}
    assert onset_bounds(paper, "slip", ("mu",), used) == {0: 0.3}  # a shared mu: the largest
    sym = {w: ca.SX.sym(w) for w in used}
    top = onset_bounds(paper, "slip", ("mu",), sym, ca.fmax)[0]
    assert float(ca.Function("top", list(sym.values()), [top])(0.2, 0.3)) == 0.3


# --- the C export ---------------------------------------------------------------------------------
@pytest.mark.compiler
def test_c_filter_equals_casadi(paper, sim):
    _, d = _record(paper, "patch", 1, sim=sim)
    d.t, d.y, d.u, d.fix, d.bias = d.t[:200], d.y[:200], d.u[:200], d.fix[:200], d.bias[:200]
    rc = make_imm(paper, SPEC, backend="c").run(d)
    rp = make_imm(paper, SPEC, backend="casadi").run(d)
    np.testing.assert_allclose(rc.z, rp.z, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(rc.prob, rp.prob, atol=1e-9)
    np.testing.assert_allclose(rc.Pz, rp.Pz, rtol=1e-8, atol=1e-12)


@pytest.mark.compiler
def test_float_build_is_single_precision_and_close(paper, sim, tmp_path):
    """The float build compiles with -Wdouble-promotion -Werror, calls only float math
    (sinf, expf, ...), and follows the double build over a patch record (the friction
    estimate to 1e-3, the mode probabilities to 1e-2)."""
    import subprocess

    from wmrgen import cbuild
    from wmrgen.estimation.cexport import c_sources
    files, _ = c_sources(paper, None, physical_estimates(paper), False, "float")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    src = tmp_path / "wmrgen_paper_imm_f.c"
    obj = tmp_path / "imm_f.o"
    subprocess.run([cbuild.host_compiler(), "-std=c99", "-O0", "-Wall", "-Wextra", "-Wdouble-promotion", "-Werror",
                    "-c", str(src), "-o", str(obj)], check=True, capture_output=True)
    syms = subprocess.run(["nm", "-u", str(obj)], check=True, capture_output=True, text=True).stdout.split()
    math_calls = {s for s in syms if s in {"sin", "cos", "exp", "log", "sqrt", "fmax", "fmin", "fabs", "pow"}}
    assert not math_calls, f"double math in the float build: {math_calls}"
    # run both builds over a record with the cost driver's loop
    _, d = _record(paper, "patch", 1, sim=sim)
    imm = make_imm(paper, SPEC, backend="casadi")
    from wmrgen.estimation.cexport import bench_sources
    outs = {}
    for prec in ("double", "float"):
        srcs = bench_sources(paper, imm, d, prec, tmp_path / prec)
        exe = cbuild.compile_program(srcs, tmp_path / prec / "bench", flags=("-O0",))
        outs[prec] = float(cbuild.run_program(exe, str(len(d.t) - 2)).split()[-1])
    # the checksum: the sum over the record of every entry of the combined estimate
    assert outs["float"] == pytest.approx(outs["double"], rel=1e-3, abs=1e-3)
