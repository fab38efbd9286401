"""The DC-motor drive (models/dc_motor.toml) against motor and straight-line mechanics
worked out by hand in this file.

Nothing here is taken from derive/: the numbers are read from the TOML file with
tomllib.  Per motor (quasi-static current, inductance 0), with thetadot the wheel's
spin relative to the platform and the rotor at n thetadot:

    i = (V - k_e n thetadot) / R,   T_wheel = eta n k_t i
    electrical power in   V i = R i^2 (copper) + k_e n thetadot i (to the rotor)
    with k_t = k_e the rotor's mechanical power k_t i n thetadot is split into the
    gearbox loss (1 - eta) n k_t i thetadot and the wheel's T_wheel thetadot.

Straight line, equal voltages, rolling (thetadot = v / r): the wheel spin inertia is
I_w + n^2 J_r (the reflected rotor), so the kinetic energy is
    (1/2) M v^2 + 2 (1/2) (I_w + n^2 J_r) (v / r)^2,
the forward balance M a = 2 F - c_rr N_c s(v) with the wheel's spin balance
(I_w + n^2 J_r) thetaddot = T_wheel - r F; at a steady speed F = c_rr N_c / 2 with the
castor's static load N_c = W (x_G + d) / (L + d).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import wmrgen
from wmrgen.base.reader import load_model
from wmrgen.torques import Constant, TimeSeries

from .conftest import ROOT
from .hand_robot import castor_robot
from .test_friction_laws import _refused_in_one_line

MODEL = "dc_motor"
TEXT = (ROOT / "models" / f"{MODEL}.toml").read_text(encoding="utf-8")


def hand(**over) -> dict:
    h = castor_robot(TEXT, **over)
    v, mo = h["v"], h["f"]["motors"][0]
    motor = {k: v[mo[k]] for k in ("torque_constant", "back_emf_constant", "resistance", "gear_ratio",
                                   "efficiency", "rotor_inertia")}
    return dict(h, kt=motor["torque_constant"], ke=motor["back_emf_constant"], R=motor["resistance"],
                n=motor["gear_ratio"], eta=motor["efficiency"], J_r=motor["rotor_inertia"])


def current(h, V, thetadot):
    return (V - h["ke"] * h["n"] * thetadot) / h["R"]


@pytest.fixture(scope="module")
def model():
    return wmrgen.Model(MODEL)


def test_inputs_are_voltages(model):
    assert model.input_labels == ("V_r", "V_l")
    from wmrgen.ocp import export_model
    ocp = export_model(MODEL, "noslip")
    assert ocp.u_labels == ["V_r", "V_l"]
    # the exported dynamics take voltages: at rest, 1 V on both wheels gives the stall acceleration
    h = hand()
    x0 = np.zeros(len(model.state_labels))
    xd = np.ravel(np.array(ocp.f_expl()(x0, [1.0, 1.0], ocp.p_default)))
    J = h["I_w"] + h["n"] ** 2 * h["J_r"]
    a = 2 * h["eta"] * h["n"] * h["kt"] / h["R"] / h["r"] / (h["M"] + 2 * J / h["r"] ** 2)
    assert xd[list(model.state_labels).index("xdot_c")] == pytest.approx(a, rel=1e-12)
    header = (ROOT / "generated" / MODEL / "c" / f"wmrgen_{MODEL}.h").read_text()
    assert "V_r" in header and "motor voltages [V]" in header and "wheel torques" not in header


def test_stall_torque_at_the_wheel(model):
    """At rest (thetadot = 0) the wheel torque is the stall torque eta n k_t V / R: the
    rolling robot accelerates with a = 2 T / (r (M + 2 (I_w + n^2 J_r) / r^2)) (the castor's
    resistance is zero at rest, s(0) = 0)."""
    h = hand()
    p = model.parameters()
    V = 3.0
    T_stall = h["eta"] * h["n"] * h["kt"] * V / h["R"]
    x = np.zeros(len(model.state_labels))
    xd = model.rhs("noslip", x, [V, V], p)
    labels = list(model.state_labels)
    J = h["I_w"] + h["n"] ** 2 * h["J_r"]
    a = 2 * T_stall / h["r"] / (h["M"] + 2 * J / h["r"] ** 2)
    assert xd[labels.index("xdot_c")] == pytest.approx(a, rel=1e-12)
    assert xd[labels.index("thetadot_r")] == pytest.approx(a / h["r"], rel=1e-12)
    # without the reflected rotor inertia the acceleration would be 4 % higher: it is seen
    assert abs(2 * T_stall / h["r"] / (h["M"] + 2 * h["I_w"] / h["r"] ** 2) / a - 1) > 0.01
    # a sliding wheel at rest spinning at w: (I_w + n^2 J_r) thetaddot = eta n k_t (V - k_e n w) / R - r F
    w = 5.0
    x[labels.index("thetadot_r")] = x[labels.index("thetadot_l")] = w
    out = model.outputs("slip", x, [V, V], p)
    xd = model.rhs("slip", x, [V, V], p)
    F = np.ravel(out["traction"])[0]
    T = h["eta"] * h["n"] * h["kt"] * current(h, V, w)
    assert xd[labels.index("thetadot_r")] == pytest.approx((T - h["r"] * F) / J, rel=1e-12)


def test_steady_speed_with_and_without_rolling_resistance():
    """Constant equal voltages: the robot settles where the wheel torque balances the
    castor's rolling resistance, T = r c_rr N_c / 2, i.e.
        thetadot = (V - R r c_rr N_c / (2 eta n k_t)) / (k_e n);
    with c_rr = 0 (no load) thetadot = V / (k_e n)."""
    h = hand()
    sim = wmrgen.Simulator(MODEL)
    V = 6.0
    Nc = h["W"] * (h["xG"] + h["d"]) / (h["L"] + h["d"])
    for c in (h["c"], 0.0):
        res = sim.run(torques=Constant(V, V), t_end=10.0, c_rr=c)
        assert set(res.mode) == {"noslip"}
        w_hand = (V - h["R"] * h["r"] * c * Nc / (2 * h["eta"] * h["n"] * h["kt"])) / (h["ke"] * h["n"])
        labels = list(sim.model.state_labels)
        w = res.x[-1, labels.index("thetadot_r")]
        assert w == pytest.approx(w_hand, rel=1e-7), (c, w, w_hand)
        assert res.x[-1, labels.index("xdot_c")] == pytest.approx(h["r"] * w_hand, rel=1e-7)
    assert w_hand == pytest.approx(V / (h["ke"] * h["n"]), rel=1e-12)  # the last run: no load


def test_power_balance_along_a_run():
    """Electrical power in = copper loss + gearbox loss + the wheels' mechanical power,
    and that = d(KE)/dt + the power of the ground (friction, castor) + the energy the
    resets remove.  A run that slides (lower friction), turns (unequal voltages) and
    regenerates (the voltages ramp down below the back-EMF, then short the motors)."""
    h = hand()
    sim = wmrgen.Simulator(MODEL, wmrgen.Options(dt_output=1e-3))
    m = sim.model
    V0 = 12.0
    law = TimeSeries([0, 0.05, 3, 3.5, 6], [[0, 0], [V0, 0.8 * V0], [V0, 0.8 * V0], [0, 0], [0, 0]])
    res = sim.run(torques=law, t_end=6.0, mu=0.4)
    assert res.status == "completed" and res.slipped()
    labels = list(m.state_labels)
    th = res.x[:, [labels.index("thetadot_r"), labels.index("thetadot_l")]]
    V = np.asarray(res.data["u"])
    i = current(h, V, th)
    P_el = (V * i).sum(axis=1)
    P_cu = (h["R"] * i ** 2).sum(axis=1)
    P_gear = ((1 - h["eta"]) * h["n"] * h["kt"] * i * th).sum(axis=1)
    P_wheel = (h["eta"] * h["n"] * h["kt"] * i * th).sum(axis=1)
    assert np.allclose(P_el, P_cu + P_gear + P_wheel, rtol=1e-12, atol=1e-9)  # (k_t = k_e)
    t = res.t

    def integral(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    E_el, E_cu, E_gear = integral(P_el), integral(P_cu), integral(P_gear)
    W = np.asarray(res.data["work"])  # the core's work integrals: wheel torques, ground
    p = m.parameters(mu=0.4)
    KE = np.array([float(m.function("energy")(x, p)) for x in res.x])
    jumps = np.zeros(len(t))
    for s in res.switches:
        jumps[t > s.time] += s.energy_jump
    # the wheels' torque work from the hand's motor law equals the generated one
    assert np.abs(E_el - E_cu - E_gear - W[:, 0]).max() < 1e-4 * np.abs(E_el).max()
    balance = E_el - (E_cu + E_gear + (KE - KE[0]) - W[:, 1] - jumps)
    scale = np.abs(E_el).max()
    assert np.abs(balance).max() < 1e-4 * scale, (np.abs(balance).max(), scale)
    # the regenerating quadrant is visited: the motor takes power back from the wheels
    assert (P_wheel < -1.0).any() and (P_gear < 0).any()
    assert np.all(np.diff(W[:, 1]) <= 1e-9 * scale)  # the ground never does positive work
    # straight-line check of the kinetic energy with the reflected rotor inertia (at rest: 0)
    x = np.zeros(len(labels))
    v = 1.3
    x[labels.index("xdot_c")], x[labels.index("thetadot_r")], x[labels.index("thetadot_l")] = v, v / h["r"], v / h["r"]
    KE_hand = 0.5 * h["M"] * v ** 2 + (h["I_w"] + h["n"] ** 2 * h["J_r"]) * (v / h["r"]) ** 2
    assert float(m.function("energy")(x, p)) == pytest.approx(KE_hand, rel=1e-12)


# ---- bad input ------------------------------------------------------------------------
def _write(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def _passive_left(text):
    i = text.index('name = "l"')
    return text[:i] + 'name = "l"\ndrive = "passive"' + text[i + len('name = "l"'):]


@pytest.mark.parametrize("edit, field, words", [
    (_passive_left, "motors[motor_l].wheel", "passive"),
    (lambda t: t.replace('{ value = 0.5, unit = "Ohm"', '{ value = -0.5, unit = "Ohm"'), "parameters.R_a.value",
     "> 0"),
    (lambda t: t.replace('{ value = 0.9, unit = "1"', '{ value = 1.2, unit = "1"'), "motors[motor_r].efficiency",
     "<= 1"),
    (lambda t: t.replace('resistance = "R_a"', 'resistance = -0.5', 1), "motors[motor_r].resistance", "> 0"),
    (lambda t: t.replace('wheel = "l"', 'wheel = "r"'), "motors[motor_l].wheel", "has a motor already"),
    (lambda t: t.replace('wheel = "l"', 'wheel = "front"'), "motors[motor_l].wheel", "unknown wheel"),
    (lambda t: t.replace('rotor_inertia = "J_r"\n', 'rotor_inertia = "J_r"\ninductance = -0.001\n', 1),
     "motors[motor_r].inductance", "> 0"),
])
def test_bad_motors(tmp_path, edit, field, words):
    text = edit(TEXT)
    assert text != TEXT
    _refused_in_one_line(tmp_path, text, field, words)


def test_zero_inductance_is_accepted(tmp_path):
    text = TEXT.replace('rotor_inertia = "J_r"\n', 'rotor_inertia = "J_r"\ninductance = 0\n', 1)
    spec = load_model(_write(tmp_path, text))
    assert spec.input_labels == ("V_r", "V_l")
    assert spec.structure_hash() == load_model(ROOT / "models" / f"{MODEL}.toml").structure_hash()


def test_cli_refuses_a_motor_on_a_passive_wheel(tmp_path):
    path = _write(tmp_path, _passive_left(TEXT))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "motors[motor_l].wheel" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()



# ---- the winding inductance: the current as a state ----------------------------------
# The model file with L = 2 mH on both motors (L / R = 4 ms), derived here into a folder of
# the test's own: L di/dt = V - R i - k_e n thetadot, T_wheel = eta n k_t i.
L_H = 0.002


def inductive_text(L: float = L_H) -> str:
    t = TEXT.replace('name = "dc_motor"', 'name = "dc_motor_l"', 1)
    t = t.replace("J_r   = {", f'L_a   = {{ value = {L!r}, unit = "H", meaning = "winding inductance", '
                              f'source = "NOT IN PAPER: chosen" }}\nJ_r   = {{', 1)
    return t.replace('rotor_inertia = "J_r"\n', 'rotor_inertia = "J_r"\ninductance = "L_a"\n')


@pytest.fixture(scope="module")
def inductive(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inductive")
    path = folder / "dc_motor_l.toml"
    path.write_text(inductive_text())
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(path), "--out",
                           str(folder / "out")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return wmrgen.Simulator(str(folder / "out" / "dc_motor_l"), wmrgen.Options(dt_output=1e-3))


def test_inductance_makes_the_current_a_state(inductive):
    m = inductive.model
    assert m.state_labels[-2:] == ("i_motor_r", "i_motor_l") and m.input_labels == ("V_r", "V_l")
    assert "L_a" in m.parameter_names


def test_inductive_straight_line_closed_form(inductive):
    """No castor resistance (c_rr = 0), equal voltages V from rest: the robot rolls straight
    and (v, i) obey the linear system
        M_e dv/dt = 2 eta n k_t i / r,   M_e = M + 2 (I_w + n^2 J_r) / r^2,
        L di/dt = V - R i - k_e n v / r,
    solved here by the matrix exponential."""
    from scipy.linalg import expm
    h = hand()
    V = 3.0
    tight = wmrgen.Simulator(inductive.model, wmrgen.Options(dt_output=1e-3, rtol=1e-11, atol=1e-12))
    res = tight.run(torques=Constant(V, V), t_end=0.2, c_rr=0.0)
    assert set(res.mode) == {"noslip"}
    labels = list(inductive.model.state_labels)
    Me = h["M"] + 2 * (h["I_w"] + h["n"] ** 2 * h["J_r"]) / h["r"] ** 2
    A = np.array([[0.0, 2 * h["eta"] * h["n"] * h["kt"] / (h["r"] * Me), 0.0],
                  [-h["ke"] * h["n"] / (h["r"] * L_H), -h["R"] / L_H, V / L_H],
                  [0.0, 0.0, 0.0]])  # (v, i, 1): the constant input as a third state
    for k in range(0, len(res.t), 20):
        v, i, _ = expm(A * res.t[k]) @ np.array([0.0, 0.0, 1.0])
        assert res.x[k, labels.index("xdot_c")] == pytest.approx(v, rel=1e-7, abs=1e-10)
        assert res.x[k, labels.index("i_motor_r")] == pytest.approx(i, rel=1e-7, abs=1e-10)
        assert res.x[k, labels.index("i_motor_l")] == pytest.approx(i, rel=1e-7, abs=1e-10)
    # the current does not jump to V / R: after 1 ms it is V / R (1 - exp(-t R / L)), the RL
    # circuit's rise (the back-EMF is still negligible), 22 % of V / R
    k = int(np.searchsorted(res.t, 1e-3))
    rise = V / h["R"] * (1 - np.exp(-res.t[k] * h["R"] / L_H))
    assert res.x[k, labels.index("i_motor_r")] == pytest.approx(rise, rel=0.01)


def test_inductive_power_balance(inductive):
    """V i = R i^2 + d(L i^2 / 2)/dt + k_e n thetadot i: over a run that slides, turns and
    regenerates, electrical energy in = copper + magnetic + gearbox + the wheels' work,
    and the wheels' work = d(KE) - the ground's work - the resets' energy."""
    h = hand()
    m = inductive.model
    law = TimeSeries([0, 0.05, 3, 3.5, 6], [[0, 0], [12.0, 9.6], [12.0, 9.6], [0, 0], [0, 0]])
    res = inductive.run(torques=law, t_end=6.0, mu=0.4)
    assert res.status == "completed" and res.slipped()
    labels = list(m.state_labels)
    th = res.x[:, [labels.index("thetadot_r"), labels.index("thetadot_l")]]
    i = res.x[:, [labels.index("i_motor_r"), labels.index("i_motor_l")]]
    V = np.asarray(res.data["u"])
    t = res.t

    def integral(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    E_el = integral((V * i).sum(axis=1))
    E_cu = integral((h["R"] * i ** 2).sum(axis=1))
    E_gear = integral(((1 - h["eta"]) * h["n"] * h["kt"] * i * th).sum(axis=1))
    E_mag = 0.5 * L_H * (i ** 2).sum(axis=1)
    W = np.asarray(res.data["work"])
    p = m.parameters(mu=0.4)
    KE = np.array([float(m.function("energy")(x, p)) for x in res.x])
    jumps = np.zeros(len(t))
    for s in res.switches:
        jumps[t > s.time] += s.energy_jump
    scale = np.abs(E_el).max()
    assert np.abs(E_el - E_cu - E_mag - E_gear - W[:, 0]).max() < 1e-4 * scale
    balance = E_el - (E_cu + E_mag + E_gear + (KE - KE[0]) - W[:, 1] - jumps)
    assert np.abs(balance).max() < 1e-4 * scale, (np.abs(balance).max(), scale)
    assert np.abs(i[np.searchsorted(t, 0.5)]).max() > 1.0  # (the motors carry current)


def test_small_inductance_tends_to_the_quasi_static_motor(inductive):
    """As L -> 0 the inductive model approaches models/dc_motor.toml (i = (V - k_e n thetadot) / R):
    the pose error after a voltage step falls about in proportion to L."""
    ref = wmrgen.Simulator(MODEL).run(torques=Constant(6.0, 4.0), t_end=2.0)
    errs = []
    for L in (2e-3, 2e-4, 2e-5):
        res = inductive.run(torques=Constant(6.0, 4.0), t_end=2.0, L_a=L)
        errs.append(np.abs(res.x[-1, :3] - ref.x[-1, :3]).max())
    assert errs[0] > 5 * errs[1] > 25 * errs[2], errs


def test_inductive_export_forms_agree(inductive):
    """The OCP export of the inductive model: the explicit form satisfies the derivation's
    own descriptor residual (its winding rows di/dt - (V - R i - k_e n thetadot) / L included),
    and a wrong current derivative does not."""
    import casadi as ca

    from wmrgen.ocp import export_model
    m = inductive.model
    rng = np.random.default_rng(3)
    for mode in ("noslip", "slip"):
        om = export_model(m, mode=mode)
        f = om.f_expl()
        dae = ca.Function("dae", [om.xdot, om.x, om.u, om.z, om.p], [om.dae_residual_expr])
        outs = om.outputs()
        for _ in range(5):
            x, u = rng.normal(size=len(m.state_labels)), rng.normal(size=2) * 5
            xdot = np.array(f(x, u, om.p_default)).ravel()
            z = (np.array(outs.call({"x": x, "u": u, "p": om.p_default})["constraint_force"]).ravel()
                 if om.z.shape[0] else np.zeros(0))
            r = np.array(dae(xdot, x, u, z, om.p_default)).ravel()
            assert np.abs(r).max() < 1e-9 * (1 + np.abs(xdot).max() + np.abs(z).max(initial=0)), (mode, r)
            bad = xdot.copy()
            bad[-1] += 1.0  # di_l/dt off by 1 A/s: the winding row di/dt - (V - R i - k_e n thetadot) / L sees it
            assert np.abs(np.array(dae(bad, x, u, z, om.p_default)).ravel()[-1]) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("edit, field, words", [
    # an inductance that is 0 by an expression or by a declared rule: the current would divide by 0
    (lambda t: t.replace('inductance = "L_a"', 'inductance = "L_a * 0"', 1), "motors[motor_r].inductance", "> 0"),
    (lambda t: t.replace(f'L_a   = {{ value = {L_H!r}, unit = "H"', 'L_a   = { value = 0.0, rule = "nonnegative", '
                         'unit = "H"', 1), "motors[motor_r].inductance", "> 0"),
    # a parameter named like a state
    (lambda t: t.replace("L_a", "i_motor_r"), "parameters.i_motor_r", "taken by a state or an input"),
])
def test_bad_inductance(tmp_path, edit, field, words):
    text = edit(inductive_text())
    assert text != inductive_text()
    _refused_in_one_line(tmp_path, text, field, words)


def test_runtime_inductance_must_stay_positive(inductive):
    """L = 0 at run time is refused in one line: by the parameter's rule, and by the generated
    condition winding_inductance (which also holds for an inductance written as an expression)."""
    from wmrgen.base.errors import InputError
    with pytest.raises(InputError, match=r"L_a .* must be > 0"):
        inductive.run(torques=Constant(1.0, 1.0), t_end=0.1, L_a=0.0)
    m = inductive.model
    values = np.array(m.function("winding_inductance")(m.parameters())).ravel()
    assert np.allclose(values, L_H) and m.labels("winding_inductance", "winding_inductance") == [
        "inductance_positive_motor_r", "inductance_positive_motor_l"]
