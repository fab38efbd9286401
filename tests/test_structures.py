"""The structural models (models/castor, payload, slope, combined) against rigid-body
statics and balances worked out by hand in this file, from the model files' numbers.

Nothing here is taken from derive/: the masses, positions and angles are read from the
TOML files with tomllib, and every expected value is a force or moment balance written
out below.  The generated model (through the public wmrgen API) must reproduce them.

Body frame: x forward, y left, z up, origin C on the ground; the axle at x = -d, the
wheels at y = -+b (right, left), the castor contact at x = x_c0; heights above the
ground.  On a slope of inclination a whose steepest descent points along the world angle
beta, gravity has the components m g sin(a) (cos(beta - phi), sin(beta - phi)) in the
body's (forward, left) directions and m g cos(a) into the plane.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import wmrgen
from wmrgen.torques import Constant

from .conftest import ROOT

STRUCTURAL = ["castor", "payload", "slope", "combined"]


def model_file(name: str) -> dict:
    return tomllib.loads((ROOT / "models" / f"{name}.toml").read_text(encoding="utf-8"))


def number(expr, values: dict) -> float:
    """A model-file expression of the simple kinds these files use: a number, a
    parameter name, or minus a parameter name."""
    if isinstance(expr, (int, float)):
        return float(expr)
    e = str(expr).strip()
    if e.startswith("-"):
        return -number(e[1:], values)
    return values[e] if e in values else float(e)


def hand_data(name: str, p: dict | None = None) -> dict:
    """Total mass, mass centre, lever arms and gravity directions from the model file."""
    f = model_file(name)
    v = {k: float(e["value"]) for k, e in f["parameters"].items()}
    v.update(p or {})
    bodies = [(number(f["platform"]["mass"], v), [number(c, v) for c in f["platform"]["com"]])]
    for pl in f.get("payloads", []):
        bodies.append((number(pl["mass"], v), [number(c, v) for c in pl["com"]]))
    axle_x = {a["name"]: number(a["x"], v) for a in f["axles"]}
    wheels = []
    for w in f["wheels"]:
        x, y, r = axle_x[w["axle"]], number(w["y"], v), number(w["radius"], v)
        bodies.append((number(w["mass"], v), [x, y, r]))
        wheels.append(dict(name=w["name"], x=x, y=y, r=r, I_w=number(w["spin_inertia"], v)))
    m = sum(b[0] for b in bodies)
    com = [sum(b[0] * b[1][k] for b in bodies) / m for k in range(3)]
    ground = f.get("ground", {})
    alpha = number(ground.get("slope", "0"), v)
    beta = number(ground.get("slope_direction", "0"), v)
    castor_x = number(f["castors"][0]["x"], v)
    return dict(m=m, com=com, g=number(ground.get("gravity", "g"), v), alpha=alpha, beta=beta,
                wheels=wheels, castor_x=castor_x, bodies=bodies, v=v)


def static_holding(name: str) -> tuple[np.ndarray, np.ndarray]:
    """At rest, heading phi = 0, held by the wheel torques: (N_r, N_l, N_c) and (T_r, T_l).

    Gravity on the body: F = m g (sin a cos b, sin a sin b, -cos a) at the mass centre
    (x_G, y_G, h).  The ground holds it with the normal loads N_i at (x_i, y_i, 0), the
    wheels' longitudinal forces F_r, F_l at the wheel contacts and one lateral force F_y
    at the axle (the rolling constraint); the castor rolls freely (no force at rest).
      vertical:           N_r + N_l + N_c = m g cos a
      roll  (about x):    b (N_l - N_r) = m g cos a y_G + h F_gy
      pitch (about y):    -d (N_r + N_l) + x_c0 N_c = x_G m g cos a + h F_gx
      forward:            F_r + F_l + F_gx = 0
      lateral:            F_y + F_gy = 0
      yaw (about z):      b (F_r - F_l) - d F_y + x_G F_gy - y_G F_gx = 0
      wheel spin:         T_i = r F_i   (no spin acceleration)
    """
    h = hand_data(name)
    m, (xG, yG, zG), g, a, b_dir = h["m"], h["com"], h["g"], h["alpha"], h["beta"]
    Fgx, Fgy, W = m * g * math.sin(a) * math.cos(b_dir), m * g * math.sin(a) * math.sin(b_dir), m * g * math.cos(a)
    right, left = h["wheels"]
    b, d, L = left["y"], -left["x"], h["castor_x"]
    Nc = (W * (xG + d) + zG * Fgx) / (L + d)
    dN = (W * yG + zG * Fgy) / b
    Nr, Nl = (W - Nc - dN) / 2, (W - Nc + dN) / 2
    Fy = -Fgy
    # F_r + F_l = -Fgx;  F_r - F_l = (d F_y - x_G F_gy + y_G F_gx) / b
    s, diff = -Fgx, (d * Fy - xG * Fgy + yG * Fgx) / b
    Fr, Fl = (s + diff) / 2, (s - diff) / 2
    return np.array([Nr, Nl, Nc]), np.array([right["r"] * Fr, left["r"] * Fl])


@pytest.mark.parametrize("name", STRUCTURAL)
def test_static_loads_and_holding_torques(name):
    """The generated model at rest with the hand's holding torques: no acceleration at
    all, and the hand's three normal loads (to rounding)."""
    model = wmrgen.Model(name)
    N_hand, T_hold = static_holding(name)
    x = np.zeros(len(model.state_labels))
    xdot = model.rhs("noslip", x, T_hold)
    assert np.abs(xdot[8:]).max() < 1e-12, f"{name}: held at rest but accelerates: {xdot[8:]}"
    N = np.ravel(model.outputs("noslip", x, T_hold)["normal_load"])
    assert np.allclose(N, N_hand, rtol=1e-12, atol=1e-9), (name, N, N_hand)
    assert np.isclose(N.sum(), hand_data(name)["m"] * hand_data(name)["g"] * math.cos(hand_data(name)["alpha"]))


def test_the_structures_change_the_loads():
    """The test above can tell the structures apart: the payload loads the left wheel,
    the slope (facing downhill) loads the castor, the castor carries about a third."""
    castor, payload, slope = (static_holding(n)[0] for n in ("castor", "payload", "slope"))
    assert castor[0] == pytest.approx(castor[1]) and castor[2] > 100.0
    assert payload[1] - payload[0] > 40.0
    assert slope[2] > castor[2] * 1.01 and static_holding("slope")[1][0] < 0  # braking torque holds it


def test_slope_standstill_stays_at_rest():
    """On the slope, facing downhill, the holding torques keep the robot at rest for 5 s
    on the simulator (zero torque would roll it down: g sin(a) = 0.85 m/s^2)."""
    _, T = static_holding("slope")
    sim = wmrgen.Simulator("slope")
    held = sim.run(torques=Constant(*T), t_end=5.0)
    assert held.status == "completed" and set(held.mode) == {"noslip"}
    assert np.abs(held.x[:, :3]).max() < 1e-9 and np.abs(held.x[:, 8:]).max() < 1e-9


def test_slope_free_roll_has_its_closed_form():
    """Zero torque on the slope, facing downhill: a straight line with constant
    acceleration a.  Spin balance of each wheel: the ground pushes it back by
    I_w a / r^2; forward balance m a = m g sin(a_s) - c_rr N_c - 2 I_w a / r^2; the castor
    load follows the pitch balance with the d'Alembert forces -m_i a at the bodies'
    heights and the wheels' d'Alembert torques -I_w a / r:
        (x_c0 + d) N_c = m g cos(a_s) (x_G + d) + h m g sin(a_s) - a (sum m_i z_i + 2 I_w / r)
    Linear in a.  The castor's resistance is regularized, c_rr N_c v / sqrt(v^2 + eps^2)
    (eps: the castor's resistance_speed, 1 mm/s by default), so the hand's motion is the
    one-degree-of-freedom ODE
        v' (m + 2 I_w / r^2 - c_rr B s(v)) = m g sin(a_s) - c_rr A s(v),  s(v) = v / sqrt(v^2 + eps^2),
    with A - B v' the castor load, integrated here to 1e-12; after a few eps / a (ms) it is
    a t^2 / 2 plus the run-ahead of the impulse the castor did not take while v < eps."""
    name = "slope"
    h = hand_data(name)
    m, (xG, _, zG), g, al = h["m"], h["com"], h["g"], h["alpha"]
    right, left = h["wheels"]
    r, d, L, I_w, c_rr = left["r"], -left["x"], h["castor_x"], left["I_w"], h["v"]["c_rr"]
    Fgx, Wn = m * g * math.sin(al), m * g * math.cos(al)
    A = (Wn * (xG + d) + zG * Fgx) / (L + d)
    B = (sum(mi * pos[2] for mi, pos in h["bodies"]) + 2 * I_w / r) / (L + d)
    a = (Fgx - c_rr * A) / (m + 2 * I_w / r ** 2 - c_rr * B)
    eps = float(model_file(name)["castors"][0].get("resistance_speed", 0.001))
    M0 = m + 2 * I_w / r ** 2

    def hand(t, y):
        sv = y[1] / math.sqrt(y[1] ** 2 + eps ** 2)
        return [y[1], (Fgx - c_rr * A * sv) / (M0 - c_rr * B * sv)]

    free = wmrgen.Simulator(name).run(torques=Constant(0.0, 0.0), t_end=1.0)
    assert set(free.mode) == {"noslip"}
    sol = solve_ivp(hand, (0.0, 1.0), [0.0, 0.0], t_eval=free.t, rtol=1e-12, atol=1e-15, method="DOP853")
    sel = free.t >= 0.1
    assert np.allclose(free.x[sel, 0], sol.y[0][sel], rtol=1e-8), np.abs(free.x[sel, 0] / sol.y[0][sel] - 1).max()
    assert np.allclose(free.x[:, 8], sol.y[1], rtol=1e-8, atol=1e-12)
    # the constant acceleration once s(v) = 1, and the regularization's run-ahead is seen:
    # without it the test would fail (3e-4 of x at 1 s)
    late = free.t >= 0.5
    assert np.allclose(np.diff(free.x[late, 8]) / np.diff(free.t[late]), a, rtol=1e-6)
    assert np.abs(free.x[-1, 0] / (a / 2) - 1) > 1e-4
    assert np.abs(free.x[:, 1]).max() < 1e-12 and np.abs(free.x[:, 2]).max() < 1e-12
    N_c = np.ravel(free.normal_load[-1])[2]
    assert N_c == pytest.approx(A - B * a, rel=1e-3)


def test_steady_turn_loads_with_wheel_gyroscopics():
    """The castor model in a steady rolling right turn (V = 1 m/s at C, phidot = -1.5
    rad/s, castor resistance off): the torques of the hand's balance keep the body
    velocities constant, and the loads follow the d'Alembert balances with the wheels'
    gyroscopic moment.

    Every point p of the body moves with body velocity (V - W y_p, d W + W x_p) and
    accelerates by a_p = (-W^2 (d + x_p), W (V - W y_p)).  Forces and yaw about C:
        (T_r + T_l) / r = -m W^2 (d + x_G),   (T_r - T_l) / r = m W V (x_G + d) / b
    Roll about the ground line under the centreline: the d'Alembert forces at the
    heights of the bodies and each wheel's d'Alembert torque +I_w thetadot W about x
    (its spin momentum along y turns with W about z):
        N_l - N_r = -[m h W V + I_w W (thetadot_r + thetadot_l)] / b
    Pitch about the wheel-contact line: (x_c0 + d) N_c = m g (x_G + d) + W^2 sum_i m_i z_i (d + x_i)
    (the wheels' d'Alembert forces act at x = -d, no lever).
    """
    name = "castor"
    model = wmrgen.Model(name)
    p = model.parameters(c_rr=0.0)
    h = hand_data(name, {"c_rr": 0.0})
    m, (xG, _, zG), g = h["m"], h["com"], h["g"]
    right, left = h["wheels"]
    r, b, d, L = left["r"], left["y"], -left["x"], h["castor_x"]
    V, W = 1.0, -1.5
    Fx, dF = -m * W ** 2 * (d + xG), m * W * V * (xG + d) / b
    T = np.array([r / 2 * (Fx + dF), r / 2 * (Fx - dF)])
    wr, wl = (V + b * W) / r, (V - b * W) / r
    labels = list(model.state_labels)
    x = np.zeros(len(labels))
    x[labels.index("xdot_c")], x[labels.index("ydot_c")], x[labels.index("phidot")] = V, d * W, W
    x[labels.index("thetadot_r")], x[labels.index("thetadot_l")] = wr, wl
    xd = model.rhs("noslip", x, T, p)
    ax, ay = xd[labels.index("xdot_c")], xd[labels.index("ydot_c")]
    # body-frame velocity rates at phi = 0: (a_x + W v_lat, a_y - W V)
    rates = np.array([ax + W * d * W, ay - W * V, xd[labels.index("phidot")],
                      xd[labels.index("thetadot_r")], xd[labels.index("thetadot_l")]])
    assert np.abs(rates).max() < 1e-10, rates
    N = np.ravel(model.outputs("noslip", x, T, p)["normal_load"])
    with_gyro = -(m * zG * W * V + right["I_w"] * W * (wr + wl)) / b
    assert N[1] - N[0] == pytest.approx(with_gyro, rel=1e-10)
    assert abs((N[1] - N[0]) - (-(m * zG * W * V) / b)) > 10.0  # the gyroscopic part is 20 N here
    pitch = sum(mi * pos[2] * (d + pos[0]) for mi, pos in h["bodies"])
    assert N[2] == pytest.approx((m * g * (xG + d) + W ** 2 * pitch) / (L + d), rel=1e-10)
    assert N.sum() == pytest.approx(m * g, rel=1e-12)


@pytest.mark.parametrize("name", ["slope", "combined", "payload"])
def test_energy_balance_along_a_trajectory(name):
    """Kinetic plus potential energy changes by the work of the torques plus the work of
    the ground (friction and castor resistance) plus the energy the resets remove; the
    ground never does positive work.  Case III's torques, sliding at low mu (combined,
    mu_r/mu_l scaled) so that sliding work and resets take part."""
    sim = wmrgen.Simulator(name)
    model = sim.model
    names = model.parameter_names
    over = {k: 0.12 for k in names if k.startswith("mu")}
    res = sim.run(torques=Constant(3.0, 5.0), t_end=4.0, **over)
    assert res.status in ("completed", "tipped")
    p = model.parameters(**over)
    pe_f, ke_f = model.function("potential_energy"), model.function("energy")
    E = np.array([float(ke_f(x, p)) + float(pe_f(x, p)) for x in res.x])
    W = res.data["work"]
    jumps = np.zeros(len(res.t))
    for s in res.switches:
        jumps[res.t > s.time] += s.energy_jump
    balance = (E - E[0]) - (W[:, 0] + W[:, 1]) - jumps
    scale = np.abs(W).max() + np.abs(E - E[0]).max()
    assert np.abs(balance).max() <= 1e-6 * scale, (name, np.abs(balance).max(), scale)
    assert np.all(np.diff(W[:, 1]) <= 1e-9 * scale), "the ground did positive work"
    assert res.slipped(), f"{name}: the run should slide at mu = 0.12"
