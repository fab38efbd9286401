"""The four-wheel skid-steer robot (models/skid_steer.toml) against mechanics worked out by
hand in this file.

Nothing here is taken from derive/: the numbers are read from the TOML file with tomllib
and every expected value is a force or moment balance written out below.

Layout (body frame, x forward, y left, z up, origin C on the ground below the platform's
mass centre): axles at x = +L (front) and -L (rear), wheels at y = -b (right) and +b
(left), wheel centres at height r.  Each side's torque T_side is shared equally: T_side / 2
on each of its wheels.  M = m_p + 4 m_w, W = M g.  Equal suspension stiffness: the loads
are linear in the contact position, N_i = n0 + n_x x_i + n_y y_i (a rigid platform on
four equal springs deflects in a plane), with n0, n_x, n_y from the vertical, pitch and
roll balances.

* Straight line, every wheel rolling (thetaddot = a / r):
      M a = sum F_i,   I_w thetaddot = T_side / 2 - r F_i
  => a = (2 (T_R + T_L) / 2 / r) / (M + 4 I_w / r^2) ... i.e. a = ((T_R + T_L) / r) / (M + 4 I_w / r^2).
  Pitch about the ground point O below C (gravity has no moment, the mass centre is
  above C; d'Alembert forces m a at each body's height; the wheels' spin momentum I_w
  thetaddot each):  -sum x_i N_i = a (m_p h_p + 4 m_w r) + 4 I_w a / r,
  so N_front = W/4 - P/(4L), N_rear = W/4 + P/(4L) with P that right-hand side.
* Yaw with both axles' lateral slip held: phidot stays 0 whatever the torques (turning
  without slip is impossible).  The yaw balance a (F_y,front - F_y,rear) L
  + b (T_R - T_L) / r = 0 and F_y,front + F_y,rear = 0 give the axle couple
      F_y,front = -b (T_R - T_L) / (2 L r).
* Turning on the spot, T_R = -T_L = T: each wheel's longitudinal force T / (2 r), its
  lateral share b T / (2 L r), its load W / 4; it breaks away when
      (T / 2r) sqrt(1 + b^2 / L^2) = mu W / 4,   T* = mu W r L / (2 sqrt(L^2 + b^2)).
* A steady spin (every wheel sliding, Coulomb F = -mu N w / |w|, yaw rate omega, no
  translation): wheel contact velocity w = (+-b omega - r thetadot, +-L omega).  The
  wheels' spin balance (T/2 = -r F_lon) and the yaw balance both hold exactly when
  r thetadot_R = b omega + L^2 omega / b = -r thetadot_L and T = T*: the same torque as
  the breakaway (the sliding force points along (L, b), the direction the rolling
  demand had).  Below T* the spin decays, above it grows.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import FallbackWarning, InputError
from wmrgen.base.reader import load_model
from wmrgen.torques import Ramp

from .conftest import ROOT
from .test_friction_laws import _refused_in_one_line

MODEL = "skid_steer"
TEXT = (ROOT / "models" / f"{MODEL}.toml").read_text(encoding="utf-8")
H = {k: float(e["value"]) for k, e in tomllib.loads(TEXT)["parameters"].items()}
M = H["m_p"] + 4 * H["m_w"]
W = M * H["g"]
L, B, R, I_W, MU = H["a"], H["b"], H["r"], H["I_w"], H["mu"]
T_STAR = MU * W * R * L / (2 * math.hypot(L, B))  # breakaway = steady-spin side torque


@pytest.fixture(scope="module")
def sim():
    return wmrgen.Simulator(MODEL)


def straight(T_R: float, T_L: float) -> tuple[float, float, float]:
    """(a, N_front, N_rear) of the rolling robot."""
    a = (T_R + T_L) / R / (M + 4 * I_W / R ** 2)
    P = a * (H["m_p"] * H["h_p"] + 4 * H["m_w"] * R) + 4 * I_W * a / R
    return a, W / 4 - P / (4 * L), W / 4 + P / (4 * L)


def state(sim, **values) -> np.ndarray:
    labels = sim.model.state_labels
    x = np.zeros(len(labels))
    for k, v in values.items():
        x[labels.index(k)] = v
    return x


def column(res, field: str, label: str) -> np.ndarray:
    return res.data[field][:, list(res.labels[field]).index(label)]


def test_inputs_are_one_torque_per_side(sim):
    assert sim.model.input_labels == ("T_right", "T_left")
    assert sim.model.input_units == ("N m", "N m")
    assert len(sim.model.modes) == 16  # every rolling/sliding combination of four wheels


def test_straight_line_closed_form_and_pitch_loads(sim):
    T = 6.0
    res = sim.run(torques=(T, T), t_end=2.0)
    assert not res.switches and set(res.mode) == {"noslip"}
    a, Nf, Nr = straight(T, T)
    assert np.allclose(res.x[:, 0], 0.5 * a * res.t ** 2, rtol=1e-9, atol=1e-12)
    assert np.abs(res.x[:, 1]).max() < 1e-12 and np.abs(res.x[:, 2]).max() < 1e-12
    for w, N in (("fr", Nf), ("fl", Nf), ("rr", Nr), ("rl", Nr)):
        assert np.allclose(column(res, "normal_load", f"N_{w}"), N, rtol=1e-9)
        assert np.allclose(res.x[:, sim.model.state_labels.index(f"thetadot_{w}")], a * res.t / R, rtol=1e-9,
                           atol=1e-12)
    # each wheel's ground force: (T/2 - I_w a / r) / r
    F = (T / 2 - I_W * a / R) / R
    assert np.allclose(column(res, "traction", "F_LoFR"), F, rtol=1e-9)
    assert Nr > Nf  # the load moves to the rear axle under forward acceleration


def test_turning_without_slip_is_impossible(sim):
    """Unequal side torques inside the friction limits: the robot goes straight, the two
    axles' lateral forces form the couple that cancels the torques' yaw moment."""
    T_R, T_L = 9.0, 3.0
    res = sim.run(torques=(T_R, T_L), t_end=2.0)
    assert set(res.mode) == {"noslip"}
    assert np.abs(res.x[:, 2]).max() < 1e-12  # no yaw at all
    a, _, _ = straight(T_R, T_L)
    assert np.allclose(res.x[:, 0], 0.5 * a * res.t ** 2, rtol=1e-9, atol=1e-12)
    couple = -B * (T_R - T_L) / (2 * L * R)
    assert np.allclose(column(res, "contact_force", "F_La_front"), couple, rtol=1e-9)
    assert np.allclose(column(res, "contact_force", "F_La_rear"), -couple, rtol=1e-9)


def test_breakaway_on_the_spot_at_the_hand_torque(sim):
    """T_R = -T_L = k t from rest: no motion until T = T*, then a skid turn."""
    k, t_end = 10.0, 2.5
    res = sim.run(torques=Ramp(0.0, t_end, (0.0, 0.0), (k * t_end, -k * t_end)), t_end=t_end)
    assert res.switches, "the robot never broke away"
    first = res.switches[0]
    assert first.from_mode == "noslip"
    assert first.time == pytest.approx(T_STAR / k, rel=1e-7)
    before = res.t < first.time
    assert np.abs(res.x[before, :3]).max() < 1e-12  # at rest until then
    # the four wheels break away together: the front axle's margin is found first (ties go to
    # the mode order), the rear one follows within the selection's tie (microseconds), and
    # from then on all four slide -- no chattering between front and rear
    assert [s.to_mode for s in res.switches] == ["slip_fr_fl", "slip"]
    assert res.switches[1].time - first.time < 1e-5
    phidot = res.x[:, sim.model.state_labels.index("phidot")]
    assert phidot[-1] > 0.1  # right side forward, left side back: the robot turns left (phi grows)
    # C stays where it was (symmetric robot and torques; the microseconds of front-first
    # sliding move it by less than a micrometre)
    assert np.abs(res.x[:, :2]).max() < 1e-6


def _spin(sim, T: float, omega: float = 2.0, t_end: float = 1.0):
    rate = (B + L ** 2 / B) * omega / R
    x0 = state(sim, phidot=omega, thetadot_fr=rate, thetadot_rr=rate, thetadot_fl=-rate, thetadot_rl=-rate)
    return sim.run(x0=x0, torques=(T, -T), t_end=t_end), x0


def test_steady_spin_is_exact_at_the_hand_torque(sim):
    """The torque that breaks the robot away also keeps a steady spin, at any yaw rate,
    with the slip ratio r thetadot_R / (b omega) = 1 + L^2 / b^2."""
    res, x0 = _spin(sim, T_STAR)
    assert set(res.mode) == {"slip"} and not res.switches
    # every velocity constant: to 1e-6 relative over 1 s (the yaw rate is a neutral direction
    # -- Coulomb friction does not depend on the speed -- so the integrator's errors drift it)
    v0 = sim.model.state_labels.index("xdot_c")  # the velocities: xdot_c, ydot_c, phidot, thetadot_*
    assert np.allclose(res.x[:, v0:], x0[v0:], rtol=1e-6, atol=1e-9)
    assert np.abs(res.x[:, :2]).max() < 1e-9
    for w in ("fr", "fl", "rr", "rl"):
        assert np.allclose(column(res, "normal_load", f"N_{w}"), W / 4, rtol=1e-9)
    # each wheel slides laterally at +-L omega and longitudinally at L^2 omega / b
    assert np.allclose(np.abs(column(res, "slip_velocity", "delta_fr_dot")), L ** 2 * 2.0 / B, rtol=1e-5)
    assert np.allclose(np.abs(column(res, "slip_velocity", "zeta_front_dot")), L * 2.0, rtol=1e-5)
    # and the ground dissipates: P = -mu W/4 |w| per wheel
    speed = math.hypot(L ** 2 * 2.0 / B, L * 2.0)
    assert np.allclose(column(res, "power", "P_friction"), -MU * W * speed, rtol=1e-5)


@pytest.mark.parametrize("factor, grows", [(1.05, True), (0.95, False)])
def test_spin_grows_above_and_decays_below_the_hand_torque(sim, factor, grows):
    res, x0 = _spin(sim, factor * T_STAR, t_end=0.5)
    phidot = res.x[:, sim.model.state_labels.index("phidot")]
    assert (phidot[-1] > 2.0 + 1e-3) if grows else (phidot[-1] < 2.0 - 1e-3)


def test_cli_runs_the_skid_steer(tmp_path):
    csv = tmp_path / "run.csv"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "simulate", "--model", MODEL, "--torques", "20,-16",
                           "--t-end", "2", "--csv", str(csv)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "T_right = 20" in proc.stdout and "T_left = -16" in proc.stdout, proc.stdout
    header = csv.read_text().splitlines()[0].split(",")
    assert "thetadot_rl" in header and "N_rl" in header and "zeta_rear_dot" in header


# ---- bad input: shared drives -------------------------------------------------------
PASSIVE_REAR = TEXT.replace('name = "rr"\naxle = "rear"\ny = "-b"\nradius = "r"\nmass = "m_w"\nspin_inertia = "I_w"\n'
                            'yaw_inertia = "I_m"\nfriction = "mu"',
                            'name = "rr"\naxle = "rear"\ny = "-b"\nradius = "r"\nmass = "m_w"\nspin_inertia = "I_w"\n'
                            'yaw_inertia = "I_m"\nfriction = "mu"\ndrive = "passive"', 1)


@pytest.mark.parametrize("text, field, words", [
    (PASSIVE_REAR, "drives[right].wheels", "'rr' is passive"),
    (PASSIVE_REAR.replace('name = "fr"\naxle = "front"\ny = "-b"\nradius = "r"\nmass = "m_w"\nspin_inertia = "I_w"\n'
                          'yaw_inertia = "I_m"\nfriction = "mu"',
                          'name = "fr"\naxle = "front"\ny = "-b"\nradius = "r"\nmass = "m_w"\nspin_inertia = "I_w"\n'
                          'yaw_inertia = "I_m"\nfriction = "mu"\ndrive = "passive"', 1),
     "drives[right].wheels", "no driven wheel on this drive"),
    (TEXT.replace('wheels = ["fr", "rr"]', 'wheels = ["fr", "rx"]'), "drives[right].wheels[1]", "unknown wheel 'rx'"),
    (TEXT.replace('wheels = ["fl", "rl"]', 'wheels = ["fl", "rr"]'), "drives[left].wheels[1]",
     "is in drive 'right' already"),
    (TEXT.replace('wheels = ["fr", "rr"]', 'wheels = []'), "drives[right].wheels", "non-empty list"),
    (TEXT.replace('wheels = ["fr", "rr"]', 'wheels = ["fr", "fr"]'), "drives[right].wheels", "twice"),
    (TEXT.replace('name = "left"\nwheels', 'name = "fl"\nwheels'), "drives[fl].name", "names a wheel already"),
])
def test_bad_drives(tmp_path, text, field, words):
    assert text != TEXT
    _refused_in_one_line(tmp_path, text, field, words)


def test_cli_refuses_a_side_without_a_driven_wheel(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(PASSIVE_REAR)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "drives[right].wheels" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr and not out.exists()


# ---- a side driven by one voltage (a motor on each wheel, wired in parallel) ----------
MOTOR_PARAMS = '''k_t   = { value = 0.05, unit = "N m/A", meaning = "torque constant", source = "chosen" }
k_e   = { value = 0.05, unit = "V s/rad", meaning = "back-EMF constant", source = "chosen" }
R_a   = { value = 0.5, unit = "Ohm", meaning = "winding resistance", source = "chosen" }
n_g   = { value = 20.0, unit = "1", meaning = "gear ratio", source = "chosen" }
'''


def with_motors(wheels=("fr", "fl", "rr", "rl")) -> str:
    text = TEXT.replace("[assumptions]", MOTOR_PARAMS + "\n[assumptions]", 1)
    for w in wheels:
        text += (f'\n[[motors]]\nname = "motor_{w}"\nwheel = "{w}"\ntorque_constant = "k_t"\n'
                 f'back_emf_constant = "k_e"\nresistance = "R_a"\ngear_ratio = "n_g"\n')
    return text


def test_a_side_shares_one_voltage(tmp_path):
    """With a motor on every wheel the sides' inputs are voltages V_right, V_left, and each
    wheel's torque is its own motor's, eta n k_t (V_side - k_e n thetadot_wheel) / R (the
    motors in parallel on one voltage; each sees its own wheel's back-EMF)."""
    import sympy as sp

    from derive.model.symbols import Symbols
    path = tmp_path / "robot.toml"
    path.write_text(with_motors())
    spec = load_model(path)
    assert spec.input_labels == ("V_right", "V_left") and spec.input_units == ("V", "V")
    S = Symbols(spec)
    k_t, k_e, R_a, n = (S.p(k) for k in ("k_t", "k_e", "R_a", "n_g"))
    for w, side in (("fr", "V_right"), ("rr", "V_right"), ("fl", "V_left"), ("rl", "V_left")):
        T = S.drive_torque[sp.Symbol(f"T_{w}", real=True)]
        V, thd = sp.Symbol(side, real=True), S.theta(w)[1]
        assert sp.simplify(T - n * k_t * (V - k_e * n * thd) / R_a) == 0, (w, T)


def test_a_drive_mixing_motors_and_torques_is_refused(tmp_path):
    _refused_in_one_line(tmp_path, with_motors(("fr", "fl", "rl")), "drives[right].wheels",
                         "'fr' has a motor and 'rr' has none")


def test_state_feedback_law_on_the_skid_steer(sim):
    """A user torque law reading the skid-steer's rear wheel rates (states 18, 19: beyond the
    paper model's 13) is traced on this model's state: equal feedback on both sides keeps it
    straight, and the speed settles where the torque vanishes, thetadot = 20 rad/s."""
    from wmrgen.torques import Expression
    labels = sim.model.state_labels
    kr, kl = labels.index("thetadot_rr"), labels.index("thetadot_rl")
    law = Expression(lambda t, x: (10 - 0.5 * x[kr], 10 - 0.5 * x[kl]), "speed feedback")
    with pytest.warns(FallbackWarning):  # (state feedback runs on CVODES)
        res = sim.run(torques=law, t_end=30.0)
    assert set(res.mode) == {"noslip"} and np.abs(res.x[:, 2]).max() < 1e-12
    assert res.x[-1, kr] == pytest.approx(20.0, rel=1e-4)


def test_a_model_whose_inputs_are_not_a_pair_is_refused():
    """The torque laws give (right, left) pairs: a model with another number of inputs (four
    wheels without [[drives]]) is refused in one line instead of running two wheels unpowered."""
    model = wmrgen.Model(MODEL)
    model.input_labels = ("T_fr", "T_fl", "T_rr", "T_rl")  # (as a file without [[drives]] would give)
    with pytest.raises(InputError, match="has 4 inputs") as info:
        wmrgen.Simulator(model)
    assert "[[drives]]" in str(info.value) and "\n" not in str(info.value)


def test_sweep_rolling_start_sets_all_four_wheels(tmp_path):
    """A sweep's x0.speed on the skid-steer: a straight rolling start with every wheel's rate
    v / r (four wheels), and the robot keeps rolling at that speed without torque."""
    from wmrgen.sweep import Sweep, run
    sw = Sweep(MODEL, torque={"law": "constant", "T": 0.0}, t_end=1.0, grid={"x0.speed": [0.5, 1.0]})
    res = run(sw, str(tmp_path / "study"), progress=False)
    df = res.summary().to_pandas()
    assert list(df["status"]) == ["completed", "completed"] and (df["n_switches"] == 0).all()
    assert np.allclose(df["final_x"], [0.5, 1.0], rtol=1e-9)  # x_c = v t: no torque, no resistance
    assert np.allclose(df["final_speed"], [0.5, 1.0], rtol=1e-9) and np.allclose(df["time_noslip"], 1.0)
