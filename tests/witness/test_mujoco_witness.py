"""Evidence that the MuJoCo witness (mujoco_robot.py) is the robot it claims to be.

Every expected value here is computed by hand in this file from the robot's
data (rigid-body statics and d'Alembert balances); nothing is taken from
derive/ or wmrgen/.  Runs in about 15 s on the project's 2-core machine.

Notation: body frame x forward, y left, z up, origin C on the ground; axle at
x = -d, wheels at y = -+b (right, left), castor contact at x = L - d with
L = castor_offset; heights are above the ground.  m = total mass, (x_G, y_G, h)
the system mass centre.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")  # pinned: pip install mujoco==4.1.0

from . import mujoco_robot as mr


def mass_centre(p):
    """(m, x_G, y_G, h) of platform + wheels + payload (p resolved)."""
    items = [(p["m_p"], p["Delta"], 0.0, p["h_p"]),
             (p["m_w"], -p["d"], -p["b"], p["r"]),
             (p["m_w"], -p["d"], p["b"], p["r"])]
    items += [(pl["mass"], *pl["pos"]) for pl in p["payload"]]
    m = sum(i[0] for i in items)
    return (m, sum(i[0] * i[1] for i in items) / m, sum(i[0] * i[2] for i in items) / m,
            sum(i[0] * i[3] for i in items) / m)


def static_loads(p):
    """Closed-form static loads (N_r, N_l, N_c) of the three contacts.

    Gravity in the body frame is m g (sin(a), 0, -cos(a)) when the robot faces
    downhill on a slope a (a = 0: level).  The tangential wheel forces act on
    the ground at the wheel contacts; the castor is frictionless.
    Moment balance about the line through the two wheel contacts (the body y
    axis through (-d, 0, 0)):
        L N_c = m g [ (x_G + d) cos(a) + h sin(a) ]
    (the downhill component m g sin(a) acts at height h and pitches the robot
    forward; the wheel forces pass through the line).  Moment balance about the
    centreline (body x axis, castor on it):
        b (N_l - N_r) = m g cos(a) y_G
    and the normal force balance N_r + N_l + N_c = m g cos(a).
    """
    m, xG, yG, h = mass_centre(p)
    a, g, L, b, d = p["slope"], p["g"], p["castor_offset"], p["b"], p["d"]
    Nc = m * g * ((xG + d) * math.cos(a) + h * math.sin(a)) / L
    s = m * g * math.cos(a) - Nc
    dN = m * g * math.cos(a) * yG / b
    return (s - dN) / 2, (s + dN) / 2, Nc


def rel(a, b):
    return abs(a - b) / abs(b)


# ------------------------------------------------------------------ readout


def test_default_geometry_and_contact_readouts():
    """The built model has the stated masses, the stated mass-centre height and
    one contact per pair; the per-step readout (contact sensors, world frame)
    equals the mj_contactForce readout (contact frames); a forward torque gives forward traction."""
    p = mr.resolve_params(None)
    h = mass_centre(p)[3]
    model = mr.build_model(p)
    assert abs(mr.mujoco.mj_getTotalmass(model) - (34.648 + 2 * 1.556)) < 1e-9
    assert abs(h - 0.20) < 1e-12 and abs(p["h_p"] - 0.2093405) < 1e-6
    # inertia of the platform body as compiled (no balanceinertia fix-ups)
    ip = model.body_inertia[mr.mujoco.mj_name2id(model, mr.mujoco.mjtObj.mjOBJ_BODY, "platform")]
    assert np.allclose(ip, [p["I_p_roll"], p["I_p_pitch"], 5.45611964], rtol=1e-12)

    robot = mr._Robot(None, mr.DEFAULT_CONTACT, None)
    mr.settle(robot, 0.4, 0.3)
    mr._set_initial(robot, dict(phi=0.4, v_lon=1.0, phidot=-1.5, v_lat=-1.5 * p["d"],
                                thetadot_r=(1.0 - 1.5 * p["b"]) / p["r"], thetadot_l=(1.0 + 1.5 * p["b"]) / p["r"]))
    robot.d.ctrl[:] = (3.0, 5.0)
    mr.mujoco.mj_step(robot.m, robot.d, 500)
    mr.mujoco.mj_forward(robot.m, robot.d)
    assert robot.d.ncon == 3  # sphere-plane: exactly one contact per pair
    a = robot.contacts()  # mj_contactForce, contact frames
    b = robot.sensor_forces()  # netforce contact sensors, world frame
    # two independent readouts of the same solver output: equal to rounding
    assert np.allclose(a[:7], b, rtol=1e-9, atol=1e-9)
    # T_r, T_l > 0 roll the robot forward: traction on both wheels points forward
    assert a[3] > 1.0 and a[5] > 1.0


# ------------------------------------------------------------------ a. statics


@pytest.mark.parametrize("payload", [[], [{"mass": 5.0, "pos": (0.10, 0.12, 0.30)}]],
                         ids=["bare", "offset-payload"])
def test_static_loads_level(payload):
    """At rest on level ground the three loads equal the hand statics.

    Tolerance 1e-3 relative (the brief asks 1 %): the only difference between
    the rigid statics and MuJoCo is the contact compliance; penetrations are
    ~2e-6 m at timeconst 0.002 and tilt the robot by ~1e-5 rad, changing the
    lever arms by ~1e-5 relative (measured agreement: ~1e-4).  The payload case
    makes N_l != N_r (by 24 N, 20 % of a wheel load), so the roll balance is
    tested too, not only the symmetric split."""
    params = {"payload": payload}
    p = mr.resolve_params(params)
    want = static_loads(p)
    out = mr.simulate(params, (0.0, 0.0), 0.2)
    for key, w in zip(("N_r", "N_l", "N_c"), want):
        got = out[key]
        assert np.all(np.abs(got - w) <= 1e-3 * abs(w)), (key, got.min(), got.max(), w)
    # and it stays at rest
    assert np.abs(out["v_lon"]).max() < 1e-9 and np.abs(out["phidot"]).max() < 1e-9
    if payload:
        assert want[1] - want[0] > 20.0


def test_static_loads_on_slope():
    """On a 5 deg slope, facing downhill, held by wheel torques.

    Holding: each wheel's spin balance T - r F_lon = 0 and the downhill force
    balance 2 F_lon + m g sin(a) = 0 give T_r = T_l = -m g sin(a) r / 2 (a
    braking torque: the ground pushes the wheels uphill).  Held by torques
    rather than locked wheels so that nothing but the public API is used; the
    robot then creeps at the soft-friction creep speed only (asserted below).
    The contacts are settled with the wheels locked, so the first 0.1 s (50
    contact time constants) re-establishes the friction force; loads are
    compared after that, to 1e-3 relative (reasoning as for level ground;
    measured ~1e-6).  The slope changes N_c by +13.6 %, far outside the
    tolerance, so the test can tell a slope from level ground."""
    alpha = math.radians(5.0)
    params = {"slope": alpha, "slope_dir": 0.0}
    p = mr.resolve_params(params)
    m = mass_centre(p)[0]
    T = -m * p["g"] * math.sin(alpha) * p["r"] / 2
    out = mr.simulate(params, (T, T), 1.0, x0={"phi": 0.0})
    want = static_loads(p)
    level = static_loads(mr.resolve_params(None))
    assert rel(want[2], level[2]) > 0.1
    sel = out["t"] >= 0.1
    for key, w in zip(("N_r", "N_l", "N_c"), want):
        got = out[key][sel]
        assert np.all(np.abs(got - w) <= 1e-3 * abs(w)), (key, got.min(), got.max(), w)
    # traction: each wheel carries half the downhill weight component
    assert np.allclose(out["F_lon_r"][sel], -m * p["g"] * math.sin(alpha) / 2, rtol=1e-3)
    # held: creep below 1 mm/s and 1 mm in 1 s (free rolling would reach
    # g sin(a) * 1 s ~ 0.6 m/s)
    assert np.abs(out["v_lon"]).max() < 1e-3 and np.abs(out["x"]).max() < 1e-3


# ------------------------------------------------------------------ b. convergence


def test_stiff_contact_convergence_case_III():
    """Case III (T_r = 3, T_l = 5 N m, mu = 0.7, from rest, 5 s) at contact
    time constants 0.02, 0.005, 0.002 s (timestep timeconst / 10): the
    differences between successive stiffnesses shrink.

    MuJoCo's soft contact deviates from the rigid contact by the penetration
    (~ timeconst^2) and the friction creep (~ timeconst), so differences should
    shrink at least in proportion to the change in timeconst: first order
    predicts D(0.005, 0.002) / D(0.02, 0.005) = 0.003 / 0.015 = 0.2.  We
    require < 0.5 (measured 0.11-0.26), and the stiffest pair to be small in
    absolute terms (measured: 1.0 cm, 0.9 mrad, 0.54 N including the onset
    transient, 0.02 N after 0.1 s)."""
    tcs = (0.02, 0.005, 0.002)
    runs = [mr.simulate({"mu": 0.7}, (3.0, 5.0), 5.0, contact={"timeconst": tc}) for tc in tcs]
    for o in runs:
        assert len(o["t"]) == 501 and abs(o["t"][-1] - 5.0) < 1e-9

    def diffs(a, b):
        late = a["t"] >= 0.1
        return {
            "position": np.hypot(a["x"] - b["x"], a["y"] - b["y"]).max(),
            "heading": np.abs(a["phi"] - b["phi"]).max(),
            "loads": max(np.abs(a[k] - b[k]).max() for k in ("N_r", "N_l", "N_c")),
            "loads_after_0.1s": max(np.abs(a[k] - b[k])[late].max() for k in ("N_r", "N_l", "N_c")),
        }

    d1 = diffs(runs[0], runs[1])
    d2 = diffs(runs[1], runs[2])
    for k in d1:
        assert d2[k] < 0.5 * d1[k], (k, d1[k], d2[k])
    assert d2["position"] < 0.02 and d2["heading"] < 2e-3
    assert d2["loads"] < 1.0 and d2["loads_after_0.1s"] < 0.1
    # the run is a real turning manoeuvre (the differences are not small
    # because nothing happens): ~19 m travelled, ~75 deg of heading change
    assert np.hypot(runs[2]["x"][-1], runs[2]["y"][-1]) > 15.0
    assert runs[2]["phi"][-1] < -1.2


# ------------------------------------------------------------------ c. gyroscopic roll moment


def test_gyroscopic_roll_moment_in_steady_turn():
    """Steady turn: V = 1 m/s (C's forward speed), phidot = -1.5 rad/s (right
    turn), rolling.  Loads against hand-computed d'Alembert balances.

    Steady-turn torques (rigid, rolling, constant body velocities).  With
    v_lat = d*W (no lateral slip at the axle) every point p moves with body
    velocity (V - W y_p, d W + W x_p) and accelerates by
    a_p = (-W^2 (d + x_p), W (V - W y_p)).  Spin balance of each wheel:
    F_lon_i = T_i / r.  Force and yaw-moment balance about C:
        (T_r + T_l) / r = -m W^2 (d + x_G)
        (T_r - T_l) / r = m W V (x_G + d) / b
    Roll balance about the ground line under the centreline (body x axis),
    d'Alembert forces -m_i a_i at the mass centres and d'Alembert torques
    -dH_i/dt of the wheels.  Each wheel spins at thetadot about body y, which
    turns at W about z: dH/dt = W z x (I_w thetadot y) = -I_w thetadot W x, so
    its d'Alembert torque is +I_w thetadot W about x.  Hence
        b (N_l - N_r) + m h W V + I_w W (thetadot_r + thetadot_l) = 0
    i.e. N_l - N_r = -[m h W V + I_w W (thetadot_r + thetadot_l)] / b: in a
    right turn both terms load the outer (left) wheel; the gyroscopic term is
    ~2 I_w / (r m h) = 20 % of the centripetal one.
    Pitch balance about the wheel-contact line (castor load):
        L N_c = m g (x_G + d) + W^2 m_p h_p (d + Delta)
    (the wheels' d'Alembert forces act at x = -d, no lever).

    Tolerances: the measured V, W, thetadot are put into the formulas, so the
    remaining differences are contact compliance (roll tilt ~1e-5 rad) and
    creep (~1e-3 m/s against 1 m/s); measured agreement 1e-4.  We require 1 %
    for N_l - N_r, and the value without the gyroscopic term must be off by
    more than 10 % (it is 16 % off).  The castor's centrifugal increase (6.4 N,
    4.6 % of N_c) must match to 2 % (measured 0.3 %)."""
    p = mr.resolve_params(None)
    m, xG, _, h = mass_centre(p)
    r, b, d, g, L = p["r"], p["b"], p["d"], p["g"], p["castor_offset"]
    V, W = 1.0, -1.5
    Fx = -m * W ** 2 * (d + xG)
    dF = m * W * V * (xG + d) / b
    T = (r / 2 * (Fx + dF), r / 2 * (Fx - dF))
    x0 = {"v_lon": V, "v_lat": d * W, "phidot": W, "thetadot_r": (V + b * W) / r, "thetadot_l": (V - b * W) / r}
    o = mr.simulate({"mu": 0.7}, T, 2.0, x0=x0, contact={"timeconst": 0.002})
    sel = o["t"] >= 0.5  # the loads settle within ~50 contact time constants
    Vm, Wm = o["v_lon"][sel], o["phidot"][sel]
    # it is a steady, rolling turn (assumptions of the formulas)
    assert np.abs(Vm - V).max() < 0.01 and np.abs(Wm - W).max() < 0.01 * abs(W)
    assert max(np.abs(o[k][sel]).max() for k in ("delta_dot_r", "delta_dot_l", "zeta_dot_r")) < 5e-3
    thsum = o["thetadot_r"][sel] + o["thetadot_l"][sel]
    with_gyro = -(m * h * Wm * Vm + p["I_w"] * Wm * thsum) / b
    without = -(m * h * Wm * Vm) / b
    dN = o["N_l"][sel] - o["N_r"][sel]
    assert np.all(np.abs(dN - with_gyro) <= 0.01 * np.abs(with_gyro)), np.abs(dN / with_gyro - 1).max()
    assert np.all(np.abs(dN - without) > 0.10 * np.abs(without))
    assert np.all(dN > 50.0)  # outer (left) wheel loaded
    Nc_static = m * g * (xG + d) / L
    Nc_turn = (m * g * (xG + d) + Wm ** 2 * p["m_p"] * p["h_p"] * (d + p["Delta"])) / L
    inc = o["N_c"][sel] - Nc_static
    assert np.all(np.abs(inc - (Nc_turn - Nc_static)) <= 0.02 * (Nc_turn - Nc_static))
    # vertical balance: nothing else carries load
    tot = o["N_r"][sel] + o["N_l"][sel] + o["N_c"][sel]
    assert np.allclose(tot, m * g, rtol=1e-4)


# ------------------------------------------------------------------ d. large mu, energy


def test_large_mu_rolling_and_energy():
    """mu = 2, Case III torques, from rest, 5 s: no-slip limit and energy.

    Slip: with the friction far from saturation the only slip is MuJoCo's
    regularised-friction creep, proportional to the friction time constant
    (measured max 1.2e-3 m/s at 0.002 s, 3.0e-3 at 0.005 s) against wheel
    centre speeds up to 8 m/s.  We require max |delta_dot|, |zeta_dot| and the
    contact-point slip speed < 2e-3 m/s at 0.002 (a sliding wheel in this
    manoeuvre slips at 0.1-30 m/s, see the mu = 0.15 case in convergence.py).

    Energy: Delta(KE + PE) = W_torque - E_diss, with W_torque = sum T_i *
    Delta theta_i (exact for the piecewise-constant torques of the steps) and
    E_diss >= 0 the contact dissipation (creep x traction, normal damping).
    Measured E_diss / W = 1.56e-4 at timeconst 0.002 and 3.9e-4 at 0.005: we
    require 0 <= E_diss <= 5e-4 W at 0.002, and that it shrinks with the time
    constant like a first-order contact artefact: ratio 0.002/0.005 predicted
    0.4, accepted in [0.25, 0.6].  A lower bound of -1e-6 W allows for
    rounding only; energy creation would be a defect."""
    res = {}
    for tc in (0.005, 0.002):
        o = mr.simulate({"mu": 2.0}, (3.0, 5.0), 5.0, contact={"timeconst": tc})
        Wt = o["work"][-1]
        dE = (o["kinetic_energy"][-1] - o["kinetic_energy"][0]) + (o["potential_energy"][-1] - o["potential_energy"][0])
        res[tc] = (o, Wt, Wt - dE)
    o, Wt, diss = res[0.002]
    slip = max(np.abs(o[k]).max() for k in ("delta_dot_r", "delta_dot_l", "zeta_dot_r", "zeta_dot_l",
                                            "slip_speed_r", "slip_speed_l"))
    assert slip < 2e-3, slip
    assert max(o["thetadot_l"].max() * o["params"]["r"], o["v_lon"].max()) > 7.0  # it really drives
    assert Wt > 1500.0
    assert -1e-6 * Wt <= diss <= 5e-4 * Wt, diss / Wt
    ratio = diss / res[0.005][2]
    assert 0.25 <= ratio <= 0.6, ratio


def test_sliding_wheels_obey_coulomb():
    """mu = 0.15 (Case III torques): the wheels spin, and where a wheel is
    loaded and sliding fast the traction is on the Coulomb limit and opposes
    the contact-point slip.

    Saturation |F_t| = mu N is exact on the elliptic cone boundary (measured
    1 - 4e-7); required to 1e-3.  Direction: MuJoCo's friction opposes
    (J a + b v), so at slip speeds where b v dominates the accelerations
    (b = 2 / (0.95 timeconst) = 420 /s here, slip > 0.5 m/s: b v > 200 m/s^2)
    it must oppose v to within cos > 0.99.  The sample set must be non-empty
    for both wheels (otherwise the test would pass vacuously)."""
    mu = 0.15
    o = mr.simulate({"mu": mu}, (3.0, 5.0), 2.0, contact={"timeconst": 0.005})
    for s in "rl":
        F = np.stack([o[f"F_lon_{s}"], o[f"F_lat_{s}"]], 1)
        v = np.stack([o[f"vc_lon_{s}"], o[f"vc_lat_{s}"]], 1)
        N = o[f"N_{s}"]
        speed = np.linalg.norm(v, axis=1)
        sat = (N > 10.0) & (speed > 0.05)
        fast = (N > 10.0) & (speed > 0.5) if s == "l" else sat & (speed > 0.2)
        assert sat.sum() >= 10 and fast.sum() >= 3, (s, sat.sum(), fast.sum())
        util = np.linalg.norm(F[sat], axis=1) / (mu * N[sat])
        assert np.all(np.abs(util - 1.0) < 1e-3), (s, util.min(), util.max())
        cos = -(F[fast] * v[fast]).sum(1) / np.linalg.norm(F[fast], axis=1) / speed[fast]
        assert cos.min() > 0.99, (s, cos.min())
    # the left wheel spins up: rolling would keep r*thetadot - v ~ 1e-3
    assert o["delta_dot_l"][-1] > 2.0


def test_castor_rolling_resistance():
    """Optional castor rolling resistance c_rr: coasting straight at 1 m/s
    with zero torque, the kinetic energy lost equals the work of the force
    c_rr * N_c opposing the castor's velocity, c_rr * mean(N_c) * distance
    (N_c varies by 1 %: the braking force pitches the robot forward).
    Measured agreement 5e-5 relative (the rest is contact dissipation, ~1e-4 J
    over 2 s at this speed); required 1e-3.  With c_rr = 0 the robot must not
    lose more than 1e-3 of that (so the force is really applied)."""
    x0 = {"v_lon": 1.0, "thetadot_r": 1 / 0.096, "thetadot_l": 1 / 0.096}
    o = mr.simulate({"c_rr": 0.02}, (0.0, 0.0), 2.0, x0=x0)
    lost = o["kinetic_energy"][0] - o["kinetic_energy"][-1]
    want = 0.02 * o["N_c"].mean() * o["x"][-1]
    assert want > 4.0 and abs(lost - want) <= 1e-3 * want, (lost, want)
    free = mr.simulate(None, (0.0, 0.0), 2.0, x0=x0)
    assert free["kinetic_energy"][0] - free["kinetic_energy"][-1] < 1e-3 * want
    assert np.abs(o["phidot"]).max() < 1e-9  # on the centreline: no yaw


# ------------------------------------------------------------------ f. smoothed Coulomb friction


def test_smoothed_coulomb_braking_slide():
    """coulomb_eps (wheel contacts normal-only, friction applied by the smoothed law):
    the robot launched at v0 = 1 m/s with the wheels not turning, zero torque, mu = 0.3.
    Both contact points slide forward at v - r thetadot until the wheels roll.

    Rigid Coulomb, both wheels at N (symmetry): the ground pulls each wheel back by mu N,
    so m dv/dt = -2 mu N and I_w dthetadot/dt = mu N r; the slip s = v - r thetadot
    falls at mu N (2 / m + r^2 / I_w) (N from the witness), reaching K eps at
    t = (v0 - K eps) / that rate.  Whatever N: the friction impulse J taken from the
    linear momentum m v is given to the spins, I_w thetadot = (J / 2) r per wheel, and the
    slide ends when v = r thetadot: v_f = v0 / (1 + 2 I_w / (m r^2)) (= 0.7108 m/s).
    Pitch balance about the wheel-contact line during the slide (d'Alembert force
    m |dv/dt| at height h, nose down; the spin accelerations' -I_w thetaddot, nose up):
    L N_c = m g (x_G + d) + m |dv/dt| h - 2 I_w thetaddot.
    Measured: v_f to 5e-7, the re-grip time to 2e-4, N_c to 1e-5 at eps = 2 mm/s; required
    1e-4, 2e-3, 1e-3 (the smoothing leaves O(eps) creep: F = mu N (1 - eps^2 / 2 s^2))."""
    p = mr.resolve_params(None)
    m, xG, _, h = mass_centre(p)
    r, Iw, L, d, g, mu = p["r"], p["I_w"], p["castor_offset"], p["d"], p["g"], 0.3
    eps, K = 0.002, 8.0
    o = mr.simulate({"mu": mu}, (0.0, 0.0), 0.4, x0={"v_lon": 1.0}, contact={"timeconst": 4e-4}, timestep=4e-5,
                    coulomb_eps=eps, sample_dt=0.002, record_steps=True)
    st = o["steps"]
    t_grip = [st["t"][np.argmax(st[f"slip_speed_{s}"] < K * eps)] for s in "rl"]
    assert t_grip[0] == t_grip[1] and 0.1 < t_grip[0] < 0.3  # both re-grip together, mid-run
    slide = (o["t"] > 0.02) & (o["t"] < t_grip[0] - 0.01)
    N = 0.5 * (o["N_r_avg"][slide] + o["N_l_avg"][slide]).mean()
    assert N < 0.95 * static_loads(p)[0]  # braking moves load onto the castor
    t_hand = (1.0 - K * eps) / (mu * N * (2 / m + r * r / Iw))
    assert abs(t_grip[0] / t_hand - 1) < 2e-3, (t_grip[0], t_hand)
    v_f = 1.0 / (1 + 2 * Iw / (m * r * r))
    assert abs(o["v_lon"][-1] / v_f - 1) < 1e-4 and abs(r * o["thetadot_r"][-1] / v_f - 1) < 1e-4
    Nc = (m * g * (xG + d) + (2 * mu * N) * h - 2 * Iw * (mu * N * r / Iw)) / L
    assert np.all(np.abs(o["N_c_avg"][slide] / Nc - 1) < 1e-3), (o["N_c_avg"][slide].min(), Nc)
    # the tangential readouts are the applied law: backwards, mu N while sliding fast
    fast = slide & (o["slip_speed_r"] > 50 * eps)
    assert fast.sum() > 20
    assert np.allclose(o["F_lon_r"][fast], -mu * o["N_r"][fast], rtol=1e-3)
