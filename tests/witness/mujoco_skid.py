"""Four-wheel skid-steer witness: MuJoCo, smoothed Coulomb friction per contact point.

Written from the robot's description only (nothing here imports derive/ or wmrgen/): a
rigid platform on four wheels at body (+-a, -+b), axles along body y, each wheel a sphere
of radius r on its own hinge, driven by its own motor; the right side's torque T_right is
split equally between its two wheels (each wheel gets T_right / 2), the left side's
likewise.  Frames as in mujoco_robot.py: C on the ground midway between the axles, x
forward, y left, z up; a positive torque rolls a wheel forward.

Contacts: the four wheel-ground pairs are normal-only (condim 1) with solimp dmin = dmax
(a constant impedance), so at rest and in slow load changes each contact is a linear
spring of the same stiffness (MuJoCo's soft constraint: force = k imp r / R_ii with
R_ii = (1 - imp) / imp * A_ii, and A_ii, the contact's inverse effective mass, is the same
for the four contacts of this doubly symmetric layout).  The platform is a rigid body on
four equal springs: the loads are statically indeterminate for a rigid contact, and
equal springs share them by the least-squares rule.  Tangential force per wheel, each
step: F = -mu N v_t / sqrt(|v_t|^2 + eps^2) at the wheel's material point on the ground
below its centre, N that contact's normal load of the previous step (as in
mujoco_robot.py's coulomb_eps); Euler integrator.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

WHEELS = ("fr", "fl", "rr", "rl")  # front right, front left, rear right, rear left


def default_params() -> dict:
    """The skid-steer robot: masses, inertias, geometry [SI].  I_p is the yaw inertia of a
    uniform 0.7 x 0.5 m box; its roll and pitch inertias (the witness's own choice: the
    planar model has none) are those of the same box 0.2 m high."""
    m_p = 40.0
    return {"m_p": m_p, "I_p": 2.4667, "I_p_roll": m_p * (0.5 ** 2 + 0.2 ** 2) / 12,
            "I_p_pitch": m_p * (0.7 ** 2 + 0.2 ** 2) / 12, "h_p": 0.25,
            "m_w": 2.0, "I_w": 0.0272, "I_m": 0.0136, "r": 0.165, "a": 0.256, "b": 0.28,
            "mu": 0.7, "g": 9.8}


def resolve_params(params: dict | None = None) -> dict:
    p = default_params()
    for k, v in (params or {}).items():
        if k not in p:
            raise KeyError(f"unknown parameter {k!r}; known: {', '.join(p)}")
        p[k] = float(v)
    return p


def wheel_positions(p: dict) -> dict:
    """Body (x, y) of each wheel's centre (and contact point)."""
    a, b = p["a"], p["b"]
    return {"fr": (a, -b), "fl": (a, b), "rr": (-a, -b), "rl": (-a, b)}


def build_mjcf(params: dict | None = None, timeconst: float = 0.002, timestep: float | None = None,
               imp: float = 0.95) -> str:
    p = resolve_params(params)
    dt = timeconst / 10.0 if timestep is None else timestep
    r = p["r"]
    bodies, pairs, sensors, motors = [], [], [], []
    for w, (x, y) in wheel_positions(p).items():
        bodies.append(f"""      <body name="wheel_{w}" pos="{x!r} {y!r} {r!r}">
        <joint name="spin_{w}" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{p['m_w']!r}" diaginertia="{p['I_m']!r} {p['I_w']!r} {p['I_m']!r}"/>
        <geom name="wheel_{w}" type="sphere" size="{r!r}" contype="0" conaffinity="0"/>
      </body>""")
        pairs.append(f'    <pair geom1="floor" geom2="wheel_{w}" condim="1" friction="0 0 0 0 0" '
                     f'solref="{timeconst!r} 1" solimp="{imp!r} {imp!r} 0.001 0.5 2"/>')
        sensors.append(f'    <contact name="cf_{w}" geom1="floor" geom2="wheel_{w}" data="found force" '
                       f'reduce="netforce"/>')
        motors.append(f'    <motor name="T_{w}" joint="spin_{w}" gear="1"/>')
    nl = "\n"
    return f"""<mujoco model="skid_witness">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt!r}" gravity="0 0 {-p['g']!r}" integrator="Euler" solver="Newton" iterations="200"
          tolerance="1e-12" ls_iterations="100"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="0"/>
    <body name="platform" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="0 0 {p['h_p']!r}" mass="{p['m_p']!r}"
                diaginertia="{p['I_p_roll']!r} {p['I_p_pitch']!r} {p['I_p']!r}"/>
{nl.join(bodies)}
    </body>
  </worldbody>
  <contact>
{nl.join(pairs)}
  </contact>
  <sensor>
{nl.join(sensors)}
  </sensor>
  <actuator>
{nl.join(motors)}
  </actuator>
</mujoco>
"""


def simulate(params: dict | None, torques, t_end: float, coulomb_eps: float, timestep: float,
             timeconst: float, sample_dt: float = 0.01, settle_time: float = 0.3) -> dict:
    """Run from rest.  torques: (T_right, T_left) [N m] or t -> (T_right, T_left), each side's
    torque split equally between its two wheels.  Returns numpy arrays on the output grid:
    t, x, y, phi (pose of C), v_lon, phidot, N_<w> (normal loads, step before the sample), and
    'steps': per step t and slip_speed_<w> (|v_t| of the friction law)."""
    p = resolve_params(params)
    m = mujoco.MjModel.from_xml_string(build_mjcf(p, timeconst, timestep))
    d = mujoco.MjData(m)
    fn: Callable = torques if callable(torques) else (lambda t: torques)
    body_p = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
    bw = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"wheel_{w}") for w in WHEELS]
    sadr = [m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"cf_{w}")] for w in WHEELS]
    side = [0, 1, 0, 1]  # fr, fl, rr, rl: right, left
    mu, eps2 = p["mu"], coulomb_eps ** 2
    N = np.zeros(4)
    v6 = np.zeros(6)
    slip = np.zeros(4)

    def step(T):
        mujoco.mj_step1(m, d)
        for k in range(4):
            d.ctrl[k] = 0.5 * T[side[k]]
            b = bw[k]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, v6, 0)
            hc = d.xpos[b, 2]
            # material point below the centre, P = centre - (0, 0, hc): v_P = v + omega x (0, 0, -hc)
            vx, vy = v6[3] - hc * v6[1], v6[4] + hc * v6[0]
            slip[k] = math.hypot(vx, vy)
            c = -mu * N[k] / math.sqrt(vx * vx + vy * vy + eps2) if N[k] > 0 else 0.0
            Fx, Fy = c * vx, c * vy
            f = d.xfrc_applied[b]
            f[0], f[1], f[2] = Fx, Fy, 0.0
            f[3], f[4], f[5] = hc * Fy, -hc * Fx, 0.0  # its moment about the centre: (0, 0, -hc) x F
        mujoco.mj_step2(m, d)
        for k in range(4):
            N[k] = d.sensordata[sadr[k] + 3]  # the normal load this step applied (world z)

    mujoco.mj_resetData(m, d)
    for _ in range(max(1, round(settle_time / m.opt.timestep))):
        step((0.0, 0.0))
    d.qvel[:] = 0.0
    d.qpos[0:2] = 0.0
    d.time = 0.0
    dt = m.opt.timestep
    k = max(1, round(sample_dt / dt))
    n = math.floor(t_end / (k * dt) + 1e-9) + 1
    keys = ("t", "x", "y", "phi", "v_lon", "phidot", *(f"N_{w}" for w in WHEELS))
    out = {key: np.empty(n) for key in keys}
    steps = {"t": np.empty((n - 1) * k), **{f"slip_speed_{w}": np.empty((n - 1) * k) for w in WHEELS}}

    def sample(j):
        mujoco.mj_forward(m, d)
        R = d.xmat[body_p].reshape(3, 3)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body_p, v6, 0)
        vals = (d.time, d.xpos[body_p, 0], d.xpos[body_p, 1], math.atan2(R[1, 0], R[0, 0]),
                v6[3:] @ R[:, 0], v6[:3] @ R[:, 2], *N)
        for key, v in zip(keys, vals):
            out[key][j] = v

    sample(0)
    i = 0
    for j in range(1, n):
        for _ in range(k):
            t = d.time
            step(fn(t))
            steps["t"][i] = t
            for q, w in enumerate(WHEELS):
                steps[f"slip_speed_{w}"][i] = slip[q]
            i += 1
        sample(j)
    out["phi"] = np.unwrap(out["phi"])
    out["steps"] = steps
    return out
