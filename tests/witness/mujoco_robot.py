"""Independent 3-D MuJoCo witness of the differential-drive robot of Nandy et al.

Written from the robot's description only: nothing here imports derive/ or
wmrgen/.  The MJCF is built by hand from a plain parameter dict
(`default_params()`, every key documented in PARAM_DOC), and `simulate()` runs it
and returns the planar quantities of the paper (pose of C, body-frame velocities,
wheel rates, slip velocities of eqs. 19-21), the normal loads of the three
contacts from MuJoCo's contact forces, and energies.

Frames and signs
----------------
World: the ground plane is z = 0.  A slope is modelled by tilting gravity, not
the plane, so world x, y are coordinates *in the slope plane* (as in a planar
model on an incline): g_world = g (sin(alpha) cos(psi), sin(alpha) sin(psi),
-cos(alpha)), psi = slope_dir = azimuth of the downhill direction.

Body ("platform") frame: origin at C *on the ground* (z = 0 when the contacts
are not compressed), x forward, y left, z up.  Every height in the parameters
(h, h_p, payload z) is measured from the ground, i.e. it is the body z
coordinate.  The axle is at body x = -d, height r; right wheel at y = -b, left at
y = +b; the castor touches the ground at body x = castor_offset - d, y = 0.

phi: heading of C, angle from world x to the body x axis (projected on the
ground), positive counter-clockwise (about +z), unwrapped.  phidot: the body-z
component of the platform's angular velocity (on level ground this is the yaw
rate).  v_lon, v_lat: velocity of C along body x, y.

Wheels: hinge about body +y for both wheels, so a positive angle/rate/torque is
rolling forward (omega about +y moves a rolling wheel centre along +x).

Slip velocities (paper eqs. 19-21, per wheel): delta_dot = r * thetadot - v_x of
the wheel centre along body x; zeta_dot = velocity of the wheel centre along
body y (the two wheel centres are both at x = -d, so zeta_dot_r = zeta_dot_l up
to the platform's small roll/pitch).

Contact model
-------------
Wheels are spheres of radius r (one contact point, directly below the wheel
centre at distance r along the ground normal, like a thin disc on a plane),
Coulomb friction mu, elliptic cone, condim 3 (no torsional or rolling friction).
Castor: a massless sphere of radius castor_radius fixed to the platform, condim
1 (frictionless: normal force only), i.e. an ideal swivel castor; an optional
rolling resistance c_rr * N_c opposite to the castor point's horizontal velocity
is applied through xfrc_applied (with a one-step lag on N_c).  The contact pairs
are explicit <pair> elements, so friction, condim, solref and solimp are exactly
what is written here (no geom mixing rules).  Stiffness: solref = (timeconst,
dampratio), solimp = (dmin, dmax, width, 0.5, 2); see README.md.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import mujoco
import numpy as np

# ---------------------------------------------------------------- parameters

_BOX = (0.5, 0.45, 0.25)  # platform box used for the default roll/pitch inertias


def _default_roll_pitch(m_p: float, I_p: float) -> tuple[float, float]:
    """Roll and pitch inertias of a uniform box of mass m_p, 0.5 x 0.45 x 0.25 m
    (L x W x H), whose horizontal extent is scaled by s = sqrt(I_p / I_box_yaw)
    so that its yaw inertia equals I_p.  (The unscaled box has roll 0.765 and
    pitch 0.902 kg m^2: with I_p = 5.456 they violate the triangle inequality
    I_roll + I_pitch >= I_yaw, which no body satisfies and MuJoCo rejects.)"""
    L, W, H = _BOX
    s2 = I_p / (m_p / 12.0 * (L * L + W * W))
    return m_p / 12.0 * (s2 * W * W + H * H), m_p / 12.0 * (s2 * L * L + H * H)


PARAM_DOC = {
    "r": "wheel radius [m] (0.096)",
    "b": "half the distance between the wheel contact points [m] (0.207)",
    "d": "distance of the axle midpoint O1 behind C [m] (0.116)",
    "m_w": "mass of each wheel with its motor rotor [kg] (1.556)",
    "I_w": "spin inertia of each wheel about its axle [kg m^2] (0.0708)",
    "I_m": "inertia of each wheel about a diameter (both non-spin axes) [kg m^2] (0.0354)",
    "m_p": "platform mass [kg] (34.648)",
    "Delta": "platform mass centre C_p ahead of C along body x [m] (0.020)",
    "I_p": "platform yaw inertia about the vertical through C_p [kg m^2] (5.45611964)",
    "I_p_roll": "platform inertia about the body x axis through C_p [kg m^2] "
                "(None: box, see _default_roll_pitch -> 2.622)",
    "I_p_pitch": "platform inertia about the body y axis through C_p [kg m^2] (None: box -> 3.195)",
    "h": "height of the SYSTEM mass centre (platform + wheels, no payload) [m] (0.20); used when h_p is None",
    "h_p": "height of C_p [m] (None: solved from h with the wheel centres at height r -> 0.20934)",
    "castor_offset": "castor contact ahead of the axle along the centreline [m] (0.35; body x = castor_offset - d)",
    "castor_radius": "radius of the castor sphere [m] (0.02; its contact point is what matters)",
    "c_rr": "castor rolling-resistance coefficient: force c_rr*N_c opposing its horizontal velocity "
            "[-] (0.0)",
    "c_rr_v_eps": "speed below which the rolling-resistance force is scaled down linearly [m/s] (1e-3)",
    "mu": "wheel-ground Coulomb friction coefficient, isotropic [-] (0.7)",
    "g": "gravity [m/s^2] (9.8)",
    "slope": "slope angle alpha [rad] (0.0)",
    "slope_dir": "azimuth psi of the downhill direction in the world (slope-plane) frame [rad] "
                 "(0.0: downhill along world +x)",
    "payload": "list of dicts {'mass': kg, 'pos': (x, y, z) body frame, z above ground [m], "
               "'inertia': (Ixx, Iyy, Izz) about its own centre, body axes [kg m^2] (default 0, a point mass)} ([])",
}


def default_params() -> dict:
    """The robot of the paper (Sec. IV) plus the witness's own choices; see PARAM_DOC."""
    return {
        "r": 0.096, "b": 0.207, "d": 0.116,
        "m_w": 1.556, "I_w": 0.0708, "I_m": 0.0354,
        "m_p": 34.648, "Delta": 0.020, "I_p": 5.45611964,
        "I_p_roll": None, "I_p_pitch": None,
        "h": 0.20, "h_p": None,
        "castor_offset": 0.35, "castor_radius": 0.02,
        "c_rr": 0.0, "c_rr_v_eps": 1e-3,
        "mu": 0.7, "g": 9.8,
        "slope": 0.0, "slope_dir": 0.0,
        "payload": [],
    }


def resolve_params(params: dict | None = None) -> dict:
    """Defaults overlaid with `params`; fills h_p, I_p_roll, I_p_pitch; rejects unknown keys."""
    p = default_params()
    for k, v in (params or {}).items():
        if k not in p:
            raise KeyError(f"unknown parameter {k!r}; known: {', '.join(p)}")
        p[k] = copy.deepcopy(v)
    if p["h_p"] is None:
        m = p["m_p"] + 2 * p["m_w"]
        p["h_p"] = (m * p["h"] - 2 * p["m_w"] * p["r"]) / p["m_p"]
    roll, pitch = _default_roll_pitch(p["m_p"], p["I_p"])
    if p["I_p_roll"] is None:
        p["I_p_roll"] = roll
    if p["I_p_pitch"] is None:
        p["I_p_pitch"] = pitch
    for pl in p["payload"]:
        if set(pl) - {"mass", "pos", "inertia"}:
            raise KeyError(f"payload keys are mass, pos, inertia; got {sorted(pl)}")
    return p


DEFAULT_CONTACT = {"timeconst": 0.002, "dampratio": 1.0, "dmin": 0.9, "dmax": 0.95, "width": 0.001,
                   "impratio": 1.0, "friction_timeconst": None}
CONTACT_DOC = {
    "timeconst": "solref[0]: contact time constant [s]; smaller = stiffer (0.002)",
    "dampratio": "solref[1]: damping ratio of the contact spring-damper [-] (1.0)",
    "dmin": "solimp[0]: constraint impedance at zero penetration (0.9)",
    "dmax": "solimp[1]: impedance at penetration >= width (0.95)",
    "width": "solimp[2]: penetration over which impedance goes from dmin to dmax [m] (0.001)",
    "impratio": "opt.impratio: frictional-to-normal impedance ratio of the elliptic cone (1.0)",
    "friction_timeconst": "solreffriction[0] of the wheel pairs [s] (None: = timeconst); the sliding lift-off "
                          "shrinks with timeconst / friction_timeconst, see README.md",
}


def _f(x: float) -> str:
    return repr(float(x))


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def build_mjcf(params: dict | None = None, contact: dict | None = None, timestep: float | None = None,
               smooth_friction: bool = False) -> str:
    """The MJCF text of the robot (resolved parameters, contact dict as in simulate).
    smooth_friction: the wheel-ground pairs get condim 1 (normal force only), the
    tangential force being applied by simulate's smoothed Coulomb law instead of
    MuJoCo's elliptic cone."""
    p = resolve_params(params)
    c = {**DEFAULT_CONTACT, **(contact or {})}
    unknown = set(c) - set(DEFAULT_CONTACT)
    if unknown:
        raise KeyError(f"unknown contact keys {sorted(unknown)}; known: {', '.join(DEFAULT_CONTACT)}")
    if timestep is None:
        timestep = c["timeconst"] / 10.0
    al, psi, g = p["slope"], p["slope_dir"], p["g"]
    grav = (g * math.sin(al) * math.cos(psi), g * math.sin(al) * math.sin(psi), -g * math.cos(al))
    r, b, d = p["r"], p["b"], p["d"]
    rc = p["castor_radius"]
    solref = _v(c["timeconst"], c["dampratio"])
    tf = c["timeconst"] if c["friction_timeconst"] is None else c["friction_timeconst"]
    solreffriction = _v(tf, 1.0)
    solimp = _v(c["dmin"], c["dmax"], c["width"], 0.5, 2.0)
    mu = p["mu"]
    fric = _v(mu, mu, 0, 0, 0)
    wheel_condim = "3"
    if smooth_friction:  # normal only: the friction is an applied force (_Robot.wheel_friction)
        wheel_condim, fric = "1", "0 0 0 0 0"
    payload_xml = []
    for i, pl in enumerate(p["payload"]):
        x, y, z = pl["pos"]
        I = pl.get("inertia", (0.0, 0.0, 0.0))
        # MuJoCo needs a strictly positive inertia for a body's inertial; a point
        # mass gets 1e-9 kg m^2 (negligible against the platform's ~1-5 kg m^2).
        I = tuple(max(float(v), 1e-9) for v in I)
        payload_xml.append(
            f'      <body name="payload{i}" pos="{_v(x, y, z)}">\n'
            f'        <inertial pos="0 0 0" mass="{_f(pl["mass"])}" diaginertia="{_v(*I)}"/>\n'
            f'      </body>')
    wheel = []
    for side, y in (("r", -b), ("l", b)):
        wheel.append(f"""      <body name="wheel_{side}" pos="{_v(-d, y, r)}">
        <joint name="spin_{side}" type="hinge" axis="0 1 0" damping="0" armature="0" frictionloss="0"/>
        <inertial pos="0 0 0" mass="{_f(p['m_w'])}" diaginertia="{_v(p['I_m'], p['I_w'], p['I_m'])}"/>
        <geom name="wheel_{side}" type="sphere" size="{_f(r)}" contype="0" conaffinity="0" rgba=".2 .2 .2 1"/>
      </body>""")
    xml = f"""<mujoco model="wmr_witness">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" gravity="{_v(*grav)}" cone="elliptic" impratio="{_f(c['impratio'])}"
          integrator="Euler" solver="Newton" iterations="200" tolerance="1e-12" ls_iterations="100">
    <flag energy="enable"/>
  </option>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="0"/>
    <body name="platform" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="{_v(p['Delta'], 0.0, p['h_p'])}" mass="{_f(p['m_p'])}"
                diaginertia="{_v(p['I_p_roll'], p['I_p_pitch'], p['I_p'])}"/>
      <geom name="chassis" type="box" size="0.25 0.225 0.05" pos="{_v(p['Delta'], 0, p['h_p'])}"
            contype="0" conaffinity="0" mass="0" rgba=".6 .6 .8 .5"/>
      <site name="C" pos="0 0 0"/>
      <site name="castor_point" pos="{_v(p['castor_offset'] - d, 0, 0)}"/>
      <geom name="castor" type="sphere" size="{_f(rc)}" pos="{_v(p['castor_offset'] - d, 0, rc)}"
            contype="0" conaffinity="0" mass="0"/>
{chr(10).join(wheel)}
{chr(10).join(payload_xml)}
    </body>
  </worldbody>
  <contact>
    <pair geom1="floor" geom2="wheel_r" condim="{wheel_condim}" friction="{fric}" solref="{solref}"
          solreffriction="{solreffriction}" solimp="{solimp}"/>
    <pair geom1="floor" geom2="wheel_l" condim="{wheel_condim}" friction="{fric}" solref="{solref}"
          solreffriction="{solreffriction}" solimp="{solimp}"/>
    <pair geom1="floor" geom2="castor" condim="1" friction="0 0 0 0 0" solref="{solref}" solimp="{solimp}"/>
  </contact>
  <sensor>
    <contact name="cf_r" geom1="floor" geom2="wheel_r" data="found force" reduce="netforce"/>
    <contact name="cf_l" geom1="floor" geom2="wheel_l" data="found force" reduce="netforce"/>
    <contact name="cf_c" geom1="floor" geom2="castor" data="found force" reduce="netforce"/>
  </sensor>
  <actuator>
    <motor name="T_r" joint="spin_r" gear="1"/>
    <motor name="T_l" joint="spin_l" gear="1"/>
  </actuator>
</mujoco>
"""
    return xml


def build_model(params: dict | None = None, contact: dict | None = None,
                timestep: float | None = None, smooth_friction: bool = False) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(params, contact, timestep, smooth_friction))


# ---------------------------------------------------------------- simulation

OUT_KEYS = ("t", "x", "y", "z", "phi", "roll", "pitch", "v_lon", "v_lat", "phidot",
             "theta_r", "theta_l", "thetadot_r", "thetadot_l",
             "N_r", "N_l", "N_c", "F_lon_r", "F_lat_r", "F_lon_l", "F_lat_l",
             "depth_r", "depth_l", "depth_c",
             "N_r_avg", "N_l_avg", "N_c_avg", "F_lon_r_avg", "F_lat_r_avg", "F_lon_l_avg", "F_lat_l_avg",
             "delta_dot_r", "delta_dot_l", "zeta_dot_r", "zeta_dot_l", "slip_speed_r", "slip_speed_l",
             "vc_lon_r", "vc_lat_r", "vc_lon_l", "vc_lat_l",
             "kinetic_energy", "potential_energy", "work", "T_r", "T_l")


OUT_DOC = {
    "t": "time [s] (0 = end of settling)",
    "x, y": "position of C in the world (slope-plane) frame [m]",
    "z": "height of C's frame origin (on the ground at rest, minus the settled penetration) [m]",
    "phi": "heading of the body x axis from world x, counter-clockwise, unwrapped [rad]",
    "roll, pitch": "platform roll about body x, pitch about body y (positive = nose down) [rad]",
    "v_lon, v_lat": "velocity of C along body x, body y [m/s]",
    "phidot": "platform angular velocity about body z [rad/s]",
    "theta_r, theta_l, thetadot_r, thetadot_l": "wheel hinge angles [rad] and rates [rad/s], "
                                                 "positive = rolling forward",
    "N_r, N_l, N_c": "normal loads of the right-wheel, left-wheel, castor contacts at the sample (mj_contactForce, "
                     "normal component, summed per geom pair) [N]",
    "F_lon_r, F_lat_r, F_lon_l, F_lat_l": "tangential ground force on each wheel along body x, y [N]",
    "*_avg": "the same seven forces averaged over the steps of the preceding output interval (impulse / sample_dt) [N]",
    "depth_r, depth_l, depth_c": "penetration of each contact [m]",
    "delta_dot_r, delta_dot_l": "longitudinal slip r*thetadot - (wheel-centre velocity along body x) [m/s] "
                                "(paper eqs. 19, 20)",
    "zeta_dot_r, zeta_dot_l": "wheel-centre velocity along body y [m/s] (paper eq. 21)",
    "vc_lon_*, vc_lat_*": "velocity of the wheel's material point at the contact along body x, y [m/s] "
                          "(rigid planar rolling: -delta_dot, zeta_dot; includes roll rate and penetration)",
    "slip_speed_r, slip_speed_l": "horizontal speed of that material point [m/s]",
    "kinetic_energy, potential_energy": "MuJoCo's energies (potential: gravity, tilted on a slope) [J]",
    "work": "cumulative motor work sum_i T_i * (change of theta_i) over the steps [J]",
    "T_r, T_l": "applied torques at the sample [N m]",
}
_AVG_KEYS = ("N_r_avg", "N_l_avg", "N_c_avg", "F_lon_r_avg", "F_lat_r_avg", "F_lon_l_avg", "F_lat_l_avg")
_CONTACT_KEYS = ("N_r", "N_l", "N_c", "F_lon_r", "F_lat_r", "F_lon_l", "F_lat_l", "depth_r", "depth_l", "depth_c")


class _Robot:
    """Model + data + ids, and the readout of one sampled state."""

    def __init__(self, params, contact, timestep, coulomb_eps=None):
        self.p = resolve_params(params)
        self.eps = None if coulomb_eps is None else float(coulomb_eps)
        if self.eps is not None and not self.eps > 0.0:
            raise ValueError(f"coulomb_eps must be > 0 (a speed, m/s), got {coulomb_eps!r}")
        self.m = build_model(self.p, contact, timestep, smooth_friction=self.eps is not None)
        self.d = mujoco.MjData(self.m)
        m = self.m
        name = lambda t, n: mujoco.mj_name2id(m, t, n)  # noqa: E731
        self.body_p = name(mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.body_w = {s: name(mujoco.mjtObj.mjOBJ_BODY, f"wheel_{s}") for s in "rl"}
        self.geom_key = {name(mujoco.mjtObj.mjOBJ_GEOM, "wheel_r"): "r",
                         name(mujoco.mjtObj.mjOBJ_GEOM, "wheel_l"): "l",
                         name(mujoco.mjtObj.mjOBJ_GEOM, "castor"): "c"}
        self.key_index = {g: "rlc".index(k) for g, k in self.geom_key.items()}
        self.floor = name(mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.sens_adr = m.sensor_adr[name(mujoco.mjtObj.mjOBJ_SENSOR, "cf_r")]
        assert [m.sensor_adr[name(mujoco.mjtObj.mjOBJ_SENSOR, f"cf_{k}")] for k in "rlc"] == \
            [self.sens_adr, self.sens_adr + 4, self.sens_adr + 8]
        self.site_castor = name(mujoco.mjtObj.mjOBJ_SITE, "castor_point")
        jr, jl = (name(mujoco.mjtObj.mjOBJ_JOINT, f"spin_{s}") for s in "rl")
        self.qadr = {"r": m.jnt_qposadr[jr], "l": m.jnt_qposadr[jl]}
        self.vadr = {"r": m.jnt_dofadr[jr], "l": m.jnt_dofadr[jl]}
        self._f6 = np.zeros(6)
        self._v6 = np.zeros(6)
        self.N_c_last = 0.0
        # smoothed Coulomb friction (coulomb_eps given): the normal loads N_r, N_l of the
        # last step, and per wheel the horizontal slip velocity of the contact point and
        # the friction force (world frame) of the last wheel_friction call
        self.N_w_last = np.zeros(2)
        self.slip_v = np.zeros((2, 2))
        self.F_w = np.zeros((2, 2))

    def contacts(self) -> np.ndarray:
        """Contact forces on the robot at the current mjData, via
        mj_contactForce.  Returns [N_r, N_l, N_c, F_lon_r, F_lat_r, F_lon_l,
        F_lat_l, depth_r, depth_l, depth_c]: normal loads summed over the
        contacts of each geom pair (the normal component in the contact frame),
        the tangential force on each wheel projected on the platform's x and y
        axes, and the deepest penetration of each pair."""
        m, d = self.m, self.d
        out = np.zeros(10)
        R = d.xmat[self.body_p].reshape(3, 3)
        ex, ey = R[:, 0], R[:, 1]
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom1, con.geom2
            # mj_contactForce returns the force that geom1 exerts on geom2 in
            # the contact frame, whose first row is the normal from geom1 to
            # geom2 (the normal component is >= 0 whichever geom is first).
            if g1 == self.floor:
                g, sign = g2, 1.0
            elif g2 == self.floor:
                g, sign = g1, -1.0
            else:
                continue
            k = self.key_index[g]
            mujoco.mj_contactForce(m, d, i, self._f6)
            fr = con.frame.reshape(3, 3)
            out[k] += self._f6[0]
            out[7 + k] = max(out[7 + k], -con.dist)
            if k < 2:
                ft = sign * (self._f6[1] * fr[1] + self._f6[2] * fr[2])
                out[3 + 2 * k] += ft @ ex
                out[4 + 2 * k] += ft @ ey
        return out

    def sensor_forces(self) -> np.ndarray:
        """The same loads from the 'netforce' contact sensors (world-frame
        sum of the forces of each pair, floor on robot), cheap enough to read
        after every step: after mj_step they are the forces that step applied.
        Returns [N_r, N_l, N_c, F_lon_r, F_lat_r, F_lon_l, F_lat_l]; the normal
        is the floor's normal, world +z."""
        d = self.d
        f = d.sensordata[self.sens_adr:self.sens_adr + 12].reshape(3, 4)[:, 1:]
        R = d.xmat[self.body_p].reshape(3, 3)
        ft = f[:2].copy()
        ft[:, 2] = 0.0
        lon = ft @ R[:, 0]
        lat = ft @ R[:, 1]
        return np.array([f[0, 2], f[1, 2], f[2, 2], lon[0], lat[0], lon[1], lat[1]])

    def read(self, T) -> dict:
        m, d = self.m, self.d
        R = d.xmat[self.body_p].reshape(3, 3)  # columns: body axes in world
        ex, ey, ez = R[:, 0], R[:, 1], R[:, 2]
        pos = d.xpos[self.body_p]
        # velocity of the body origin C, world orientation ([rot; lin])
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self.body_p, self._v6, 0)
        w, vC = self._v6[:3].copy(), self._v6[3:].copy()
        rec = {
            "x": pos[0], "y": pos[1], "z": pos[2],
            "phi": math.atan2(ex[1], ex[0]),
            "roll": math.atan2(ey[2], ez[2]),
            "pitch": -math.asin(max(-1.0, min(1.0, ex[2]))),
            "v_lon": vC @ ex, "v_lat": vC @ ey, "phidot": w @ ez,
        }
        con = self.contacts()
        if self.eps is not None:  # condim 1: the tangential forces are the applied smoothed friction
            con[3:7] = self.applied_tangential()
        for j, s in enumerate("rl"):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self.body_w[s], self._v6, 0)
            ww, vw = self._v6[:3], self._v6[3:]
            thd = d.qvel[self.vadr[s]]
            rec[f"theta_{s}"] = d.qpos[self.qadr[s]]
            rec[f"thetadot_{s}"] = thd
            rec[f"delta_dot_{s}"] = self.p["r"] * thd - vw @ ex
            rec[f"zeta_dot_{s}"] = vw @ ey
            # velocity of the wheel's material point at the contact (the point
            # of the sphere below its centre at the compressed radius r - depth)
            vp = vw + np.cross(ww, (0.0, 0.0, -(self.p["r"] - con[7 + j])))
            rec[f"vc_lon_{s}"] = vp @ ex
            rec[f"vc_lat_{s}"] = vp @ ey
            rec[f"slip_speed_{s}"] = math.hypot(vp[0], vp[1])
        for j, key in enumerate(_CONTACT_KEYS):
            rec[key] = con[j]
        self.N_c_last = con[2]
        rec["kinetic_energy"] = d.energy[1]
        rec["potential_energy"] = d.energy[0]
        rec["T_r"], rec["T_l"] = T
        return rec

    def wheel_friction(self) -> None:
        """xfrc_applied of the smoothed Coulomb law at each wheel (coulomb_eps given).

        At the wheel's material point P on the ground plane below its centre (the
        sphere's contact point), with v_t the horizontal velocity of P and N the
        wheel's normal load of the previous step (the netforce contact sensor read
        after it: a lag of one step, O(dt)):  F = -mu N v_t / sqrt(|v_t|^2 + eps^2),
        applied at P on the wheel body (force and its moment about the wheel centre).
        Needs the velocities of the current state (after mj_step1 or mj_forward)."""
        m, d = self.m, self.d
        mu, eps2 = self.p["mu"], self.eps * self.eps
        for j, s in enumerate("rl"):
            b = self.body_w[s]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, self._v6, 0)
            wx, wy = self._v6[0], self._v6[1]
            hc = d.xpos[b, 2]  # height of the centre above the plane: P = centre - (0, 0, hc)
            # v_P = v_centre + omega x (0, 0, -hc), horizontal part
            vx = self._v6[3] - hc * wy
            vy = self._v6[4] + hc * wx
            N = self.N_w_last[j]
            k = -mu * N / math.sqrt(vx * vx + vy * vy + eps2) if N > 0.0 else 0.0
            Fx, Fy = k * vx, k * vy
            self.slip_v[j] = vx, vy
            self.F_w[j] = Fx, Fy
            f = d.xfrc_applied[b]
            f[0], f[1], f[2] = Fx, Fy, 0.0
            # moment about the centre (the wheel's mass centre) of F at P: (0, 0, -hc) x F
            f[3], f[4], f[5] = hc * Fy, -hc * Fx, 0.0

    def step(self) -> None:
        """One time step with the applied forces: castor rolling resistance and, with
        coulomb_eps, the smoothed wheel friction computed from this step's state
        (mj_step1: kinematics and velocities; then the forces; mj_step2: the
        contact solve and the semi-implicit Euler update)."""
        m, d = self.m, self.d
        if self.eps is None:
            self.castor_resistance()
            mujoco.mj_step(m, d)
            return
        mujoco.mj_step1(m, d)
        self.castor_resistance()
        self.wheel_friction()
        mujoco.mj_step2(m, d)
        f = d.sensordata[self.sens_adr:self.sens_adr + 12]
        # the normal loads this step applied (world z = the ground normal)
        self.N_w_last[0], self.N_w_last[1], self.N_c_last = f[3], f[7], f[11]

    def applied_tangential(self) -> np.ndarray:
        """[F_lon_r, F_lat_r, F_lon_l, F_lat_l] of the smoothed friction of the last
        wheel_friction call, along the platform's x, y axes [N]."""
        R = self.d.xmat[self.body_p].reshape(3, 3)
        ex, ey = R[:2, 0], R[:2, 1]
        F = self.F_w
        return np.array([F[0] @ ex, F[0] @ ey, F[1] @ ex, F[1] @ ey])

    def castor_resistance(self) -> None:
        """xfrc_applied for the castor rolling resistance (uses the last N_c
        and the castor-point velocity of the last kinematics pass)."""
        m, d, p = self.m, self.d, self.p
        d.xfrc_applied[self.body_p] = 0.0
        if p["c_rr"] == 0.0 or self.N_c_last <= 0.0:
            return
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self.site_castor, self._v6, 0)
        v = self._v6[3:].copy()
        v[2] = 0.0  # horizontal (in the ground plane)
        speed = float(np.linalg.norm(v))
        # |F| = c_rr N_c min(1, speed / eps): continuous through rest
        F = -p["c_rr"] * self.N_c_last * v / max(speed, p["c_rr_v_eps"])
        point = d.site_xpos[self.site_castor]
        d.xfrc_applied[self.body_p, :3] = F
        d.xfrc_applied[self.body_p, 3:] = np.cross(point - d.xipos[self.body_p], F)


def _torque_fn(torques) -> tuple[Callable[[float], tuple[float, float]], bool]:
    if callable(torques):
        return (lambda t: tuple(float(v) for v in torques(t))), False
    Tr, Tl = (float(v) for v in torques)
    return (lambda t: (Tr, Tl)), True


def _quat_yaw(phi: float) -> np.ndarray:
    return np.array([math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)])


def settle(robot: _Robot, phi0: float, settle_time: float) -> None:
    """Put the robot on the ground at heading phi0 (contacts just touching),
    lock the wheels with a large (implicitly integrated) joint damping and let
    the contacts settle with zero torque; then zero every velocity, unlock."""
    m, d = robot.m, robot.d
    mujoco.mj_resetData(m, d)
    d.qpos[0:3] = 0.0
    d.qpos[3:7] = _quat_yaw(phi0)
    damping = m.dof_damping.copy()
    for s in "rl":
        m.dof_damping[robot.vadr[s]] = 1e4
    d.ctrl[:] = 0.0
    n = max(1, round(settle_time / m.opt.timestep))
    if robot.eps is None:
        mujoco.mj_step(m, d, n)
    else:  # the smoothed friction holds the robot (on a slope it creeps at ~eps tan(alpha) / mu)
        for _ in range(n):
            robot.step()
    m.dof_damping[:] = damping
    d.qvel[:] = 0.0
    d.qacc_warmstart[:] = 0.0
    d.time = 0.0


def _set_initial(robot: _Robot, x0: dict) -> None:
    allowed = {"x", "y", "phi", "v_lon", "v_lat", "phidot", "thetadot_r", "thetadot_l"}
    bad = set(x0) - allowed
    if bad:
        raise KeyError(f"unknown x0 keys {sorted(bad)}; known: {sorted(allowed)}")
    m, d = robot.m, robot.d
    d.qpos[0] = x0.get("x", 0.0)
    d.qpos[1] = x0.get("y", 0.0)
    for s in "rl":
        d.qpos[robot.qadr[s]] = 0.0  # spheres with axisymmetric inertia: the angle is immaterial
    mujoco.mj_kinematics(m, d)
    R = d.xmat[robot.body_p].reshape(3, 3)
    vb = np.array([x0.get("v_lon", 0.0), x0.get("v_lat", 0.0), 0.0])
    # free joint: qvel[0:3] = linear velocity of the body origin (world frame),
    # qvel[3:6] = angular velocity in the body frame
    d.qvel[0:3] = R @ vb
    d.qvel[3:6] = (0.0, 0.0, x0.get("phidot", 0.0))
    d.qvel[robot.vadr["r"]] = x0.get("thetadot_r", 0.0)
    d.qvel[robot.vadr["l"]] = x0.get("thetadot_l", 0.0)


def simulate(params: dict | None, torques, t_end: float, x0: dict | None = None,
             contact: dict | None = None, timestep: float | None = None, sample_dt: float = 0.01,
             settle_time: float | None = None, average: bool = True, coulomb_eps: float | None = None,
             record_steps: bool = False) -> dict:
    """Simulate the robot from rest (contacts settled) or from x0.

    params: dict of overrides of default_params() (see PARAM_DOC); None = defaults.
    torques: (T_r, T_l) in N m, or a callable t -> (T_r, T_l), evaluated at the
        start of every time step (piecewise constant over a step).
    t_end: simulated time [s] after t = 0.
    x0: None (at rest) or a dict with any of x, y, phi, v_lon, v_lat, phidot,
        thetadot_r, thetadot_l (missing = 0); the contacts are settled at rest
        first, then these velocities are imposed at t = 0.
    contact: overrides of DEFAULT_CONTACT (see CONTACT_DOC).
    timestep: MuJoCo step [s]; default timeconst / 10.
    sample_dt: output grid [s]; rounded to a whole number k of steps.
    settle_time: settling before t = 0 [s]; default max(0.3, 100 * timeconst).
    average: also return the step-averaged contact forces (*_avg keys: mean
        of the forces of the k steps of the preceding output interval, i.e.
        impulse / sample_dt); needs a Python loop over the steps (about 2x
        slower).  With average=False the *_avg keys repeat the instantaneous
        values.
    coulomb_eps: None (MuJoCo's elliptic friction cone, condim 3) or a speed eps
        [m/s]: the wheel contacts are normal-only (condim 1) and each step applies
        the smoothed Coulomb force -mu N v_t / sqrt(|v_t|^2 + eps^2) at each wheel's
        contact point (_Robot.wheel_friction; README "Sliding witness").  The
        explicit force needs timestep << m_eff eps / (mu N) (m_eff ~ 6 kg, the
        wheel's spin inertia seen at the contact): the caller chooses it.
    record_steps: also return 'steps', a dict of per-step arrays 't' (the state
        the step's forces were computed from) and 'slip_speed_r', 'slip_speed_l'
        (|v_t| of the friction law; only with coulomb_eps).

    Returns a dict of numpy arrays on the output grid t = 0, sample_dt, ...,
    keys in OUT_KEYS (units in OUT_DOC), plus 'model' (the MjModel), 'params'
    (the resolved parameter dict), 'contact' (the contact dict) and 'timestep'.
    """
    c = {**DEFAULT_CONTACT, **(contact or {})}
    robot = _Robot(params, c, timestep, coulomb_eps)
    if record_steps and coulomb_eps is None:
        raise ValueError("record_steps needs coulomb_eps (the per-step slip speeds are the friction law's)")
    m, d = robot.m, robot.d
    fn, constant = _torque_fn(torques)
    x0 = dict(x0 or {})
    if settle_time is None:
        settle_time = max(0.3, 100.0 * c["timeconst"])
    settle(robot, x0.get("phi", 0.0), settle_time)
    _set_initial(robot, x0)

    dt = m.opt.timestep
    k = max(1, round(sample_dt / dt))
    n_samples = math.floor(t_end / (k * dt) + 1e-9) + 1
    out = {key: np.empty(n_samples) for key in OUT_KEYS}
    work = 0.0
    per_step = average or (not constant) or robot.p["c_rr"] != 0.0 or robot.eps is not None
    smooth = robot.eps is not None
    if record_steps:
        n_steps = (n_samples - 1) * k
        steps = {"t": np.empty(n_steps), "slip_speed_r": np.empty(n_steps), "slip_speed_l": np.empty(n_steps)}
        i_step = 0
    ar, al = robot.qadr["r"], robot.qadr["l"]
    n_avg = len(_AVG_KEYS)

    def sample(j, avg):
        T = fn(d.time)
        d.ctrl[:] = T
        if smooth:
            mujoco.mj_forward(m, d)  # velocities of this state for the friction law ...
            robot.castor_resistance()
            robot.wheel_friction()
        else:
            robot.castor_resistance()
        mujoco.mj_forward(m, d)  # ... and the contact forces with these applied forces
        rec = robot.read(T)
        rec["t"] = d.time
        rec["work"] = work
        for key in OUT_KEYS:
            if key not in _AVG_KEYS:
                out[key][j] = rec[key]
        for i, key in enumerate(_AVG_KEYS):
            out[key][j] = rec[key[:-4]] if avg is None else avg[i]

    sample(0, None)
    for j in range(1, n_samples):
        if per_step:
            acc = np.zeros(n_avg)
            for _ in range(k):
                T = fn(d.time)
                d.ctrl[:] = T
                th_r, th_l = d.qpos[ar], d.qpos[al]
                if smooth:
                    robot.step()  # sets N_w_last, N_c_last from the sensors
                    if record_steps:
                        steps["t"][i_step] = d.time - dt
                        steps["slip_speed_r"][i_step] = math.hypot(*robot.slip_v[0])
                        steps["slip_speed_l"][i_step] = math.hypot(*robot.slip_v[1])
                        i_step += 1
                    if average:
                        f = robot.sensor_forces()
                        f[3:7] = robot.applied_tangential()
                        acc += f
                else:
                    robot.castor_resistance()
                    mujoco.mj_step(m, d)
                    # the sensors now hold the contact forces this step applied
                    if average or robot.p["c_rr"] != 0.0:
                        f = robot.sensor_forces()
                        acc += f
                        robot.N_c_last = f[2]
                work += T[0] * (d.qpos[ar] - th_r) + T[1] * (d.qpos[al] - th_l)
            sample(j, acc / k if average else None)
        else:
            T = fn(d.time)
            d.ctrl[:] = T
            th_r, th_l = d.qpos[ar], d.qpos[al]
            mujoco.mj_step(m, d, k)
            work += T[0] * (d.qpos[ar] - th_r) + T[1] * (d.qpos[al] - th_l)
            sample(j, None)
    out["phi"] = np.unwrap(out["phi"])
    if record_steps:
        out["steps"] = steps
    out["model"] = m
    out["params"] = robot.p
    out["contact"] = c
    out["timestep"] = dt
    return out


def total_mass(params: dict | None = None) -> float:
    p = resolve_params(params)
    return p["m_p"] + 2 * p["m_w"] + sum(pl["mass"] for pl in p["payload"])
