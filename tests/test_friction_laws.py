"""Coulomb friction with a static and a kinetic coefficient (models/coulomb_static.toml)
against straight-line mechanics worked out by hand in this file.

Nothing here is taken from derive/: the numbers are read from the TOML file with
tomllib and every expected value is a force or moment balance written out below.

The robot drives straight ahead (heading 0) with equal torques T on both wheels, so
the motion has one velocity v (and the wheel rates).  Body frame: x forward, z up; the
axle at x = -d, the castor contact at x = x_c0 (= L); M the total mass, W = M g,
(x_G, z_G) the mass centre, sum m z over platform and both wheels (centres at r).
Balances (the castor's resistance is c_rr N_c s(v), s(v) = v / sqrt(v^2 + eps^2), at
ground level):

  forward:  M a = 2 F - c_rr N_c s(v)            F: the ground force on each wheel
  spin:     I_w thetaddot = T - r F
  vertical: 2 N_w + N_c = W
  pitch (about the wheel-contact line, the d'Alembert forces -m_i a at the bodies'
  heights and the wheels' d'Alembert torques -I_w thetaddot):
            (L + d) N_c = W (x_G + d) - a sum m_i z_i - 2 I_w thetaddot

Rolling (thetaddot = a / r): a and F are affine in T.  Sliding: F = mu_k N_w, and the
three balances are a 3 x 3 linear system in (a, N_w, N_c).
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import InputError, ModelFileError
from wmrgen.base.reader import load_model
from wmrgen.torques import Ramp, Sinusoid, TimeSeries

from .conftest import ROOT
from .hand_robot import castor_robot

MODEL = "coulomb_static"
TEXT = (ROOT / "models" / f"{MODEL}.toml").read_text(encoding="utf-8")


def hand(**over) -> dict:
    return castor_robot(TEXT, **over)


def rolling(h: dict, T: float, s: float = 1.0) -> tuple[float, float, float]:
    """(a, F, N_w) of the rolling robot under equal torques T (castor direction s)."""
    r, I_w, c, LD = h["r"], h["I_w"], h["c"], h["L"] + h["d"]
    A = h["W"] * (h["xG"] + h["d"]) / LD  # the castor load at rest
    B = (h["mz"] + 2 * I_w / r) / LD  # its decrease per unit acceleration
    a = (2 * T / r - c * s * A) / (h["M"] + 2 * I_w / r ** 2 - c * s * B)
    F = T / r - I_w * a / r ** 2
    Nc = A - B * a
    return a, F, (h["W"] - Nc) / 2


def onset_torque(h: dict, mu: float) -> float:
    """The equal torque at which the rolling demand F reaches mu N_w (affine in T)."""
    def gap(T):
        _, F, N = rolling(h, T)
        return F - mu * N
    g0, g1 = gap(0.0), gap(1.0)
    return -g0 / (g1 - g0)


def sliding(h: dict, T: float, s: float = 1.0) -> tuple[float, float, float, float]:
    """(a, thetaddot, N_w, N_c) with both wheels sliding forward-spinning (F = mu_k N_w)."""
    mu_k, r, I_w, c, LD = h["v"]["mu_k"], h["r"], h["I_w"], h["c"], h["L"] + h["d"]
    # unknowns (a, N_w, N_c); thetaddot = (T - r mu_k N_w) / I_w
    A = np.array([[h["M"], -2 * mu_k, c * s],
                  [0.0, 2.0, 1.0],
                  [h["mz"], -2 * r * mu_k, LD]])
    b = np.array([0.0, h["W"], h["W"] * (h["xG"] + h["d"]) - 2 * T])
    a, Nw, Nc = np.linalg.solve(A, b)
    return a, (T - r * mu_k * Nw) / I_w, Nw, Nc


@pytest.fixture(scope="module")
def sim():
    return wmrgen.Simulator(MODEL)


def test_onset_at_the_static_limit(sim):
    """A slow torque ramp T = t N m: both wheels start to slide together when the rolling
    demand reaches mu_s N (not mu_k N)."""
    h = hand()
    T_s, T_k = onset_torque(h, h["v"]["mu_s"]), onset_torque(h, h["v"]["mu_k"])
    res = sim.run(torques=Ramp(0.0, 10.0, 0.0, 10.0), t_end=6.0)
    first = res.switches[0]
    assert (first.from_mode, first.to_mode) == ("noslip", "slip")
    assert first.time == pytest.approx(T_s, rel=1e-6), (first.time, T_s, T_k)
    assert abs(first.time - T_k) > 0.5  # the kinetic coefficient would give a clearly earlier onset
    # the demand the generated model reports at the last rolling sample is inside mu_s N
    k = np.flatnonzero(res.t < first.time)[-1]
    use = np.ravel(res.friction_demand[k]) / np.ravel(res.friction_limit[k])
    assert np.all(use <= 1 + 1e-9) and use.max() > 0.99


def test_sliding_traction_is_kinetic(sim):
    """In the sliding mode the ground force on each wheel is mu_k N_w: the accelerations of
    the body and of the wheels follow the hand's sliding balance."""
    h = hand()
    model = sim.model
    p = model.parameters()
    T = 1.15 * onset_torque(h, h["v"]["mu_s"])
    labels = list(model.state_labels)
    x = np.zeros(len(labels))
    v = 1.0
    x[labels.index("xdot_c")] = v
    x[labels.index("thetadot_r")] = x[labels.index("thetadot_l")] = (v + 0.05) / h["r"]  # spinning ahead
    xd = model.rhs("slip", x, [T, T], p)
    s = v / math.sqrt(v ** 2 + h["eps"] ** 2)
    a, thdd, Nw, Nc = sliding(h, T, s)
    assert xd[labels.index("xdot_c")] == pytest.approx(a, rel=1e-10)
    assert xd[labels.index("thetadot_r")] == pytest.approx(thdd, rel=1e-10)
    assert xd[labels.index("thetadot_l")] == pytest.approx(thdd, rel=1e-10)
    out = model.outputs("slip", x, [T, T], p)
    N = np.ravel(out["normal_load"])
    assert N[:2] == pytest.approx([Nw, Nw], rel=1e-10) and N[2] == pytest.approx(Nc, rel=1e-10)
    F = np.ravel(out["traction"])
    assert F[0] == pytest.approx(h["v"]["mu_k"] * Nw, rel=1e-12)  # F_LoR: forward, kinetic
    # with the static coefficient in its place the acceleration would differ
    a_static = sliding(hand(mu_k=h["v"]["mu_s"]), T, s)[0]
    assert abs(a_static - a) > 0.1 * abs(a)


def _stick_slip(sim, T_high, T_mid, **p):
    """0 -> T_high (past the onset) in 1 s, back down to T_mid by 1.3 s, held to 4 s."""
    law = TimeSeries([0.0, 1.0, 1.3, 4.0], [[0, 0], [T_high, T_high], [T_mid, T_mid], [T_mid, T_mid]])
    return sim.run(torques=law, t_end=4.0, **p)


def test_stick_slip_hysteresis(sim):
    """The same torque T_mid, whose rolling demand lies between mu_k N and mu_s N, keeps a
    rolling robot rolling and a sliding robot sliding; with mu_k = mu_s (the castor
    model) the sliding robot sticks again.  A sliding wheel sticks only where its rolling
    demand is inside mu_s N."""
    h = hand()
    mu_s, mu_k = h["v"]["mu_s"], h["v"]["mu_k"]
    T_s = onset_torque(h, mu_s)
    T_mid = onset_torque(h, 0.5 * (mu_s + mu_k))
    _, F, N = rolling(h, T_mid)
    assert mu_k * N < F < mu_s * N
    # rolling up to T_mid: no slip
    up = sim.run(torques=Ramp(0.0, 1.0, 0.0, T_mid), t_end=4.0)
    assert set(up.mode) == {"noslip"}
    # past the onset and back to T_mid: the wheels slide on, their slip growing
    over = _stick_slip(sim, 1.2 * T_s, T_mid)
    assert [(s.from_mode, s.to_mode) for s in over.switches] == [("noslip", "slip")]
    assert over.switches[0].time == pytest.approx(T_s / (1.2 * T_s), rel=1e-6)
    slip = np.abs(np.ravel(over.slip_velocities[:, 0]))
    late = over.t > 2.0
    assert over.mode[-1] == "slip" and np.all(np.diff(slip[late]) > 0)
    # the growth rate is the hand's: d(slip)/dt = r thetaddot - a in the sliding balance
    xs = over.x[-1]
    labels = list(sim.model.state_labels)
    v = xs[labels.index("xdot_c")]
    a, thdd, _, _ = sliding(h, T_mid, v / math.sqrt(v ** 2 + h["eps"] ** 2))
    rate = np.diff(slip[-3:-1])[0] / np.diff(over.t[-3:-1])[0]
    assert rate == pytest.approx(h["r"] * thdd - a, rel=1e-3)
    # mu_k = mu_s: the same torques, and the wheels stick again once the slip is gone
    equal = _stick_slip(sim, 1.2 * T_s, T_mid, mu_k=mu_s)
    kinds = [(s.from_mode, s.to_mode) for s in equal.switches]
    assert kinds == [("noslip", "slip"), ("slip", "noslip")]
    t_stick = equal.switches[1].time
    law_T = T_mid if t_stick >= 1.3 else None
    assert law_T is not None  # it sticks after the torque is back at T_mid
    _, F, N = rolling(h, T_mid)
    assert F < mu_s * N  # the stick test: rolling fits inside the static limit


def test_case_ii_onset_and_restick():
    """Case II's torques (4 sin t): both wheels start to slide where the hand's rolling
    demand reaches mu_s N_w, slide on while the rolling demand is back inside mu_s N_w
    (hysteresis), and stick where the hand's rolling demand is inside mu_s N_w."""
    h = hand()
    mu_s = h["v"]["mu_s"]
    res = wmrgen.run_case("II", model=MODEL)
    kinds = [(s.from_mode, s.to_mode) for s in res.switches]
    assert kinds == [("noslip", "slip"), ("slip", "noslip")]
    t1, t2 = res.switches[0].time, res.switches[1].time

    def gap(t):  # rolling demand - mu_s N_w at the torque 4 sin t (robot moving forward)
        _, F, N = rolling(h, 4.0 * math.sin(t))
        return abs(F) - mu_s * N
    assert gap(t1) == pytest.approx(0.0, abs=1e-6 * h["W"])
    assert gap(t2) < 0
    between = np.linspace(t1, t2, 200)[1:-1]
    assert any(gap(t) < -1.0 for t in between), "no time where rolling would fit while the wheels slide"


def test_equal_coefficients_reproduce_the_castor_model():
    """mu_s = mu_k = mu: the castor model, sample for sample."""
    mu = 0.28
    a = wmrgen.run_case("II", model=MODEL, mu_s=mu, mu_k=mu)
    b = wmrgen.run_case("II", model="castor", mu=mu)
    assert [(s.from_mode, s.to_mode) for s in a.switches] == [(s.from_mode, s.to_mode) for s in b.switches]
    assert len(a.switches) == 2
    for s, q in zip(a.switches, b.switches):
        assert s.time == pytest.approx(q.time, abs=1e-9)
    assert a.t.shape == b.t.shape and np.allclose(a.t, b.t, atol=1e-9)
    assert np.allclose(a.x, b.x, rtol=1e-9, atol=1e-9)
    # and the lower kinetic coefficient slides longer and faster than the castor model
    c = wmrgen.run_case("II", model=MODEL)
    assert c.switches[1].time > b.switches[1].time + 0.2
    assert np.abs(c.slip_velocities).max() > 2 * np.abs(b.slip_velocities).max()


# ---- bad input ------------------------------------------------------------------------
def _write(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def _refused_in_one_line(tmp_path, text: str, field: str, words: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {field}: "), msg
    assert words in msg and "\n" not in msg


@pytest.mark.parametrize("edit, field, words", [
    (("{ value = 0.22,", "{ value = 0.30,"), "wheels[r].friction.mu_k", "exceeds the static one"),
    (("{ value = 0.22,", "{ value = -0.1,"), "parameters.mu_k.value", ">= 0"),
    (("{ value = 0.28,", "{ value = -0.2,"), "parameters.mu_s.value", ">= 0"),
    (('mu_s = "mu_s", mu_k = "mu_k" }', 'mu_s = 0.3, mu_k = -0.1 }'), "wheels[r].friction.mu_k", ">= 0"),
    (('mu_s = "mu_s", mu_k = "mu_k" }', 'mu = "mu_s", mu_k = "mu_k" }'), "wheels[r].friction.mu_k",
     "not both"),
    (('mu_s = "mu_s", mu_k = "mu_k" }', 'mu_k = "mu_k" }'), "wheels[r].friction.mu_s", "missing"),
    (('mu_s = "mu_s", mu_k = "mu_k" }', 'mu_s = "mu_s", mu_d = "mu_k" }'), "wheels[r].friction.mu_d",
     "unknown field"),
    # an expression negative at the file's numbers, named where it is written
    (('mu_s = "mu_s", mu_k = "mu_k" }', 'mu_s = "mu_s", mu_k = "mu_k - 0.3" }'), "wheels[r].friction.mu_k",
     "mu_k = -0.08 at the file's numbers: need >= 0"),
    (('{ law = "coulomb", mu_s = "mu_s", mu_k = "mu_k" }', '"mu_s - 0.5"'), "wheels[r].friction",
     "mu = -0.22 at the file's numbers: need >= 0"),
])
def test_bad_friction_coefficients(tmp_path, edit, field, words):
    text = TEXT.replace(*edit, 1)
    assert text != TEXT
    _refused_in_one_line(tmp_path, text, field, words)


def test_cli_refuses_kinetic_above_static(tmp_path):
    path = _write(tmp_path, TEXT.replace("{ value = 0.22,", "{ value = 0.30,"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "wheels[r].friction.mu_k" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_runtime_parameters_keep_kinetic_below_static():
    """The generated condition (friction_order) refuses mu_k > mu_s given at run time."""
    model = wmrgen.Model(MODEL)
    assert model.parameters(mu_k=0.28) is not None  # equal is allowed
    with pytest.raises(InputError, match="mu_k_below_mu_s_r"):
        model.parameters(mu_k=0.3)
    with pytest.raises(InputError, match="mu_k"):
        wmrgen.Simulator(MODEL).run(torques=(1.0, 1.0), t_end=0.1, mu_s=0.1)


# ---- the regularized (smooth) law: models/smooth.toml ---------------------------------
SMOOTH = (ROOT / "models" / "smooth.toml").read_text(encoding="utf-8")


def _on_grid(res, dt=0.01):
    """States and slip velocities at the output grid t = k dt (the event samples left out)."""
    k = np.round(res.t / dt)
    keep = np.abs(res.t - k * dt) < 1e-12
    _, idx = np.unique(k[keep], return_index=True)
    return res.x[keep][idx], np.asarray(res.slip_velocities)[keep][idx]


def test_smooth_law_is_one_mode_with_its_traction():
    """One mode, no switches; the traction of a slipping wheel is -mu N w / sqrt(w^2 + eps^2)
    (straight line, both wheels spinning ahead at the same slip w)."""
    model = wmrgen.Model("smooth")
    assert model.modes == ("slip",)
    f = tomllib.loads(SMOOTH)
    mu, eps = (float(f["parameters"][k]["value"]) for k in ("mu", "eps_v"))
    p = model.parameters()
    labels = list(model.state_labels)
    x = np.zeros(len(labels))
    v, r = 1.0, float(f["parameters"]["r"]["value"])
    for w in (0.003, 0.01, 0.2):
        x[labels.index("xdot_c")] = v
        x[labels.index("thetadot_r")] = x[labels.index("thetadot_l")] = (v + w) / r
        out = model.outputs("slip", x, [2.0, 2.0], p)
        N, F = np.ravel(out["normal_load"]), np.ravel(out["traction"])
        assert F[0] == pytest.approx(mu * N[0] * w / math.sqrt(w ** 2 + eps ** 2), rel=1e-12)
    res = wmrgen.run_case("II", model="smooth")
    assert set(res.mode) == {"slip"} and not res.switches


def test_smooth_law_tends_to_the_hybrid_model():
    """Case II's torques at mu = 0.28 (the castor model slides from 4.40 s to 5.34 s): the
    smooth model's trajectory and slip velocities approach the hybrid castor model's as
    eps -> 0, about in proportion to eps."""
    law = Sinusoid(4.0, 1.0)
    ref = wmrgen.Simulator("castor").run(torques=law, t_end=7.0, mu=0.28)
    assert [(s.from_mode, s.to_mode) for s in ref.switches] == [("noslip", "slip"), ("slip", "noslip")]
    X0, S0 = _on_grid(ref)
    sim = wmrgen.Simulator("smooth")
    errs, slip_errs = [], []
    for eps in (1e-2, 1e-3, 1e-4):
        X, S = _on_grid(sim.run(torques=law, t_end=7.0, mu=0.28, eps_v=eps))
        assert X.shape == X0.shape
        errs.append(np.abs(X - X0).max())
        slip_errs.append(np.abs(S - S0).max())
    assert errs[0] > 3 * errs[1] > 9 * errs[2], errs
    assert slip_errs[0] > 3 * slip_errs[1] > 9 * slip_errs[2], slip_errs
    assert slip_errs[2] < 0.02 * np.abs(S0).max() and errs[2] < 0.02  # [m/s], [m, rad, rad/s]


@pytest.mark.parametrize("edit, field, words", [
    (('eps_v = { value = 0.01,', 'eps_v = { value = 0.0,'), "parameters.eps_v.value", "> 0"),
    (('eps_v = { value = 0.01,', 'eps_v = { value = -0.01,'), "parameters.eps_v.value", "> 0"),
    (('mu = "mu", eps = "eps_v" }', 'mu = "mu", eps = -0.01 }'), "wheels[r].friction.eps", "> 0"),
    (('mu = "mu", eps = "eps_v" }', 'mu = "mu" }'), "wheels[r].friction.eps", "missing"),
    (('{ law = "smooth", mu = "mu", eps = "eps_v" }', '{ law = "smooth", mu_s = "mu", eps = "eps_v" }'),
     "wheels[r].friction.mu_s", "one coefficient"),
    (('{ law = "smooth", mu = "mu", eps = "eps_v" }', '"mu"'), "wheels[l].friction.law", "every wheel"),
    (('{ law = "smooth", mu = "mu", eps = "eps_v" }', '{ law = "viscous", mu = "mu" }'), "wheels[r].friction.law",
     "must be one of"),
])
def test_bad_smooth_friction(tmp_path, edit, field, words):
    text = SMOOTH.replace(*edit, 1)
    assert text != SMOOTH
    _refused_in_one_line(tmp_path, text, field, words)
