"""A model file (TOML) from a robot's URDF: `wmrgen import urdf ROBOT.urdf --out robot.toml`.

The URDF is read with urdf_parser_py (the ``urdf`` extra); nothing here needs SymPy.  The
mapping, in the root link's frame (REP 103: x forward, y left, z up):

- the **platform** is the first link with a mass, from the root along fixed joints (the
  root itself, or e.g. base_link below a massless base_footprint): its inertial's mass,
  mass centre and the inertia about the vertical through that centre;
- a **wheel** is a continuous or revolute joint whose child has a ``<cylinder>`` collision:
  the joint axis and the cylinder's axis along the body y axis, the cylinder centred on the
  axle; its radius, its link's mass, and the inertias about the axle (spin) and about the
  vertical diameter (yaw), both through the wheel's mass centre on the axle.  Wheels at one
  x share an axle; every wheel is driven (a side's wheels share one drive when a side has
  more than one);
- the **ground** is the plane through the wheels' lowest points (they must agree); the body
  frame's origin C is the root link's origin dropped onto it;
- a **castor** is a link with a ``<sphere>`` collision whose bottom touches that ground
  (fixed, or on a continuous/revolute joint through the sphere's centre); its mass, if any,
  stays on the robot as a payload (a model-file castor is massless);
- every other link with a mass, fixed to the platform, is a **payload** at its 3-D mass
  centre.

Every number becomes a named parameter with its unit and a ``source`` naming the URDF
element.  What cannot be mapped (a mesh-only wheel, a wheel axis across the body, a steered
wheel, a prismatic or floating joint ...) raises UrdfImportError, one line naming the joint
or link.  The model file then passes the model-file checks (wmrgen.base.reader.load_model)
before it is written.
"""

from __future__ import annotations

import contextlib
import math
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .base.errors import ModelFileError, OwnershipError, UrdfImportError

TOL = 1e-3  # m: how far a wheel's contact, a castor's bottom or a mass centre may be off (1 mm)
AXIS_TOL = 1e-2  # |sin| of the angle a wheel axis may make with the body y axis (rpy 1.57 for pi/2 passes)
DEFAULT_MU = 0.7
DEFAULT_GRAVITY = 9.81
MOVING = ("continuous", "revolute")


# ---------------------------------------------------------------------------------------
# Rigid transforms (the URDF's origins: xyz, then roll-pitch-yaw about fixed x, y, z)
# ---------------------------------------------------------------------------------------
def _rotation(rpy) -> np.ndarray:
    r, p, y = (float(a) for a in (rpy or (0.0, 0.0, 0.0)))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class Frame:
    """A frame in the root link's frame: origin p, axes the columns of R."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def then(self, origin) -> Frame:
        """The frame of a URDF <origin> given in this frame (None: the same frame)."""
        if origin is None:
            return self
        xyz = np.array([float(c) for c in (origin.xyz or (0, 0, 0))])
        return Frame(self.R @ _rotation(origin.rpy), self.p + self.R @ xyz)


def _inertia_in(frame: Frame, inertial) -> np.ndarray:
    """The inertia tensor about the link's mass centre, in the root frame's axes."""
    i = inertial.inertia
    if i is None:
        return np.zeros((3, 3))
    local = np.array(i.to_matrix(), dtype=float)
    return frame.R @ local @ frame.R.T


# ---------------------------------------------------------------------------------------
# What the URDF maps to
# ---------------------------------------------------------------------------------------
@dataclass
class _Param:
    name: str
    value: float
    unit: str
    meaning: str
    source: str
    rule: str | None = None


@dataclass
class _Body:
    link: str
    mass: float
    com: np.ndarray         # root frame
    inertia: np.ndarray     # about the mass centre, root axes


@dataclass
class _Wheel:
    joint: str
    link: str
    centre: np.ndarray      # root frame
    radius: float
    body: _Body
    collision_index: int


@dataclass
class _Castor:
    link: str
    bottom: np.ndarray      # root frame: the sphere's lowest point
    radius: float


def _identifier(text: str, fallback: str) -> str:
    s = re.sub(r"[^a-z0-9_]+", "_", text.lower()).strip("_")
    s = re.sub(r"_+", "_", s)
    if not s or not s[0].isalpha():
        s = f"{fallback}_{s}" if s else fallback
    return s


def _num(v: float) -> float:
    """A value as written: 12 significant digits (no 0.30000000000000004 from the transforms)."""
    out = float(f"{v:.12g}")
    return 0.0 if out == 0.0 else out


def _vec(v) -> str:
    return "(" + ", ".join(f"{_num(c):g}" for c in v) + ")"


class _Importer:
    def __init__(self, robot, where: str, fixed: set[str], mu: float, gravity: float, rolling_resistance: float,
                 shared_side_drives: bool | None):
        self.robot, self.where, self.fixed = robot, where, fixed
        self.mu, self.gravity, self.c_rr, self.shared = mu, gravity, rolling_resistance, shared_side_drives
        self.links = {lk.name: lk for lk in robot.links}
        self.children: dict[str, list] = {}
        for j in robot.joints:
            self.children.setdefault(j.parent, []).append(j)
        for name in fixed:
            if name not in {j.name for j in robot.joints}:
                raise self.fail(f"--fixed {name}: the URDF has no joint of that name")

    def fail(self, message: str) -> UrdfImportError:
        return UrdfImportError(f"{self.where}: {message}")

    # -- the tree ------------------------------------------------------------------------
    def root(self) -> str:
        parents = {j.child for j in self.robot.joints}
        roots = [lk.name for lk in self.robot.links if lk.name not in parents]
        if len(roots) != 1:
            raise self.fail(f"the URDF must have exactly one root link, found {len(roots)}: {roots}")
        return roots[0]

    def _body(self, link, frame: Frame) -> _Body | None:
        inertial = link.inertial
        if inertial is None or inertial.mass is None or float(inertial.mass) == 0.0:
            return None
        mass = float(inertial.mass)
        if not mass > 0 or not math.isfinite(mass):
            raise self.fail(f"link {link.name}: inertial/mass must be > 0, got {mass!r}")
        f = frame.then(inertial.origin)
        return _Body(link.name, mass, f.p, _inertia_in(f, inertial))

    def walk(self):
        """Every link with its frame and the joint that carries it, classified."""
        root = self.root()
        self.root_name = root
        rigid: list[tuple[str, Frame]] = []       # links rigidly fixed to the root
        wheels: list[_Wheel] = []
        spheres: list[tuple[str, Frame, str, np.ndarray]] = []  # (link, frame, its joint, the joint's axis)
        stack = [(root, Frame())]
        while stack:
            name, frame = stack.pop()
            rigid.append((name, frame))
            for j in self.children.get(name, []):
                child = frame.then(j.origin)
                kind = "fixed" if j.name in self.fixed else j.type
                if kind == "fixed":
                    stack.append((j.child, child))
                elif kind in MOVING:
                    self._moving(j, child, wheels, spheres)
                elif kind == "prismatic":
                    raise self.fail(f"joint {j.name}: a prismatic joint (a suspension or a lift) cannot be mapped: "
                                    f"the platform is one rigid body (treat it as fixed with --fixed {j.name})")
                else:
                    raise self.fail(f"joint {j.name}: a {kind} joint cannot be mapped (only fixed, continuous and "
                                    f"revolute joints are)")
        return rigid, wheels, spheres

    def _geometry(self, link):
        """The link's collision geometries: [(index, origin, geometry)]."""
        out = []
        for k, c in enumerate(getattr(link, "collisions", None) or []):
            if c is not None and c.geometry is not None:
                out.append((k, c.origin, c.geometry))
        return out

    def _moving(self, j, frame: Frame, wheels: list, spheres: list) -> None:
        from urdf_parser_py import urdf as U
        link = self.links[j.child]
        for sub in self.children.get(j.child, []):
            below = self.links[sub.child]
            if sub.type != "fixed" and sub.name not in self.fixed:
                raise self.fail(f"joint {sub.name} turns on the moving joint {j.name}: a steered wheel (or a wheel "
                                f"on a swing arm) cannot be mapped")
            if self._body(below, frame) is not None or self._geometry(below):
                raise self.fail(f"link {below.name}: fixed to the turning link {j.child} of joint {j.name}; only "
                                f"a single wheel link (or castor sphere) can turn on a joint")
        axis = frame.R @ np.array([float(c) for c in (j.axis or (1.0, 0.0, 0.0))])
        norm = float(np.linalg.norm(axis))
        if not (math.isfinite(norm) and norm > TOL):  # a zero axis would make every later test NaN
            raise self.fail(f"joint {j.name}: its axis {_vec(axis)} is not a direction (zero or not finite)")
        axis = axis / norm
        geoms = self._geometry(link)
        cylinders = [g for g in geoms if isinstance(g[2], U.Cylinder)]
        balls = [g for g in geoms if isinstance(g[2], U.Sphere)]
        if balls and not cylinders:
            spheres.append((link.name, frame, j.name, axis))
            return
        if not cylinders:
            kinds = sorted({type(g[2]).__name__.lower() for g in geoms})
            what = f"only {'/'.join(kinds)} collision geometry" if kinds else "no collision geometry"
            raise self.fail(f"joint {j.name} turns link {link.name}, which has {what}: a wheel needs a <cylinder> "
                            f"collision (its radius) (if it is not a wheel, treat it as fixed with --fixed {j.name})")
        if len(cylinders) > 1:
            raise self.fail(f"link {link.name}: {len(cylinders)} cylinder collisions; a wheel has one")
        lateral = math.hypot(axis[0], axis[2])
        if lateral > AXIS_TOL:
            what = ("a vertical axis (a steering joint)" if abs(axis[2]) > 0.9 else "an axis not along the body y axis")
            raise self.fail(f"joint {j.name}: turns about {what}, {_vec(axis)} in {self.root_name}'s frame: only "
                            f"wheels on axles across the body (y) can be mapped (if it is not a wheel, treat it as "
                            f"fixed with --fixed {j.name})")
        k, origin, cyl = cylinders[0]
        cframe = frame.then(origin)
        caxis = cframe.R[:, 2]  # a URDF cylinder's axis is its own z axis
        if math.hypot(caxis[0], caxis[2]) > AXIS_TOL:
            raise self.fail(f"link {link.name}: collision[{k}] cylinder's axis {_vec(caxis)} is not along the wheel "
                            f"axle (joint {j.name}, body y)")
        off = cframe.p - frame.p
        off_axis = off - axis * float(off @ axis)
        if np.linalg.norm(off_axis) > TOL:
            raise self.fail(f"link {link.name}: collision[{k}] cylinder is {np.linalg.norm(off_axis):.4g} m off the "
                            f"axle of joint {j.name}: an eccentric wheel cannot be mapped")
        radius = float(cyl.radius)
        if not radius > 0:
            raise self.fail(f"link {link.name}: collision[{k}] cylinder radius must be > 0, got {radius!r}")
        body = self._body(link, frame)
        if body is None:
            raise self.fail(f"link {link.name}: the wheel of joint {j.name} has no inertial (mass and inertia): a "
                            f"wheel needs its mass and spin inertia")
        c_off = body.com - frame.p
        if np.linalg.norm(c_off - axis * float(c_off @ axis)) > TOL:
            raise self.fail(f"link {link.name}: its mass centre is off the axle of joint {j.name}: an unbalanced "
                            f"wheel cannot be mapped")
        along = float((body.com - cframe.p) @ axis)
        if abs(along) > TOL:
            raise self.fail(f"link {link.name}: its mass centre is {abs(along):.4g} m along the axle from its "
                            f"cylinder's centre: a model-file wheel has its mass in its mid-plane")
        # the wheel's centre: the cylinder's centre (on the axle)
        wheels.append(_Wheel(j.name, link.name, cframe.p, radius, body, k))

    # -- the model -----------------------------------------------------------------------
    def build(self, name: str | None, base: str | None) -> tuple[str, list[str]]:
        from urdf_parser_py import urdf as U
        rigid, wheels, spheres = self.walk()
        if not wheels:
            raise self.fail("no wheel: no continuous or revolute joint turns a link with a <cylinder> collision")
        # the ground: the wheels' lowest points
        contacts = [w.centre[2] - w.radius for w in wheels]
        z0 = contacts[0]
        for w, z in zip(wheels, contacts):
            if abs(z - z0) > TOL:
                raise self.fail(f"joint {w.joint}: its wheel's lowest point (z = {_num(z):g} m) is not on the ground "
                                f"of joint {wheels[0].joint}'s wheel (z = {_num(z0):g} m in {self.root_name}'s frame)")
        ground = float(np.mean(contacts))
        frames = dict(rigid)
        # castors: spheres that touch the ground, on fixed links or turning about their centre
        castors: list[_Castor] = []
        castor_links: set[str] = set()
        for lname, frame in rigid:
            for _k, origin, g in self._geometry(self.links[lname]):
                if isinstance(g, U.Sphere):
                    c = self._castor(lname, frame.then(origin), g, ground, None, None)
                    if c is not None:
                        castors.append(c)
                        castor_links.add(lname)
        for lname, frame, joint, axis in spheres:
            found = False
            for _k, origin, g in self._geometry(self.links[lname]):
                if isinstance(g, U.Sphere):
                    c = self._castor(lname, frame.then(origin), g, ground, joint, (frame, axis))
                    if c is not None:
                        castors.append(c)
                        found = True
            if not found:
                raise self.fail(f"joint {joint} turns link {lname}, whose sphere does not touch the ground of the "
                                f"wheels: neither a wheel nor a castor (treat it as fixed with --fixed {joint})")
            castor_links.add(lname)
            frames[lname] = frame
        # the bodies
        if base is not None:
            if base not in frames or base not in {n for n, _ in rigid}:
                raise self.fail(f"--base {base}: not a link fixed to the root link {self.root_name}")
            platform = self._body(self.links[base], frames[base])
            if platform is None:
                raise self.fail(f"link {base}: the platform link has no inertial mass")
        else:
            platform = self._first_massive(self.root_name, frames)
        payloads: list[_Body] = []
        for lname, frame in rigid + [(s[0], s[1]) for s in spheres]:
            if lname == platform.link:
                continue
            b = self._body(self.links[lname], frame)
            if b is not None:
                payloads.append(b)
        return self.write(name, platform, payloads, wheels, castors, ground, castor_links)

    def _first_massive(self, root: str, frames: dict) -> _Body:
        """The root, else the first link with a mass along fixed joints (breadth first)."""
        queue = [root]
        while queue:
            lname = queue.pop(0)
            b = self._body(self.links[lname], frames[lname])
            if b is not None:
                return b
            queue += [j.child for j in self.children.get(lname, [])
                      if (j.type == "fixed" or j.name in self.fixed) and j.child in frames]
        raise self.fail(f"no link fixed to the root link {root} has an inertial mass: no platform")

    def _castor(self, lname, frame: Frame, sphere, ground: float, joint, turning) -> _Castor | None:
        radius = float(sphere.radius)
        bottom = frame.p - np.array([0.0, 0.0, radius])
        if abs(bottom[2] - ground) > TOL:
            return None
        if turning is not None:  # a ball on a joint: it must turn about its own centre
            jf, axis = turning
            off = frame.p - jf.p
            if np.linalg.norm(off - axis * float(off @ axis)) > TOL:
                raise self.fail(f"link {lname}: its sphere is off the axis of joint {joint}: it would not stay on "
                                f"the ground as it turns")
        return _Castor(lname, bottom, radius)

    # -- writing -------------------------------------------------------------------------
    def write(self, name, platform: _Body, payloads, wheels, castors, ground, castor_links):
        root = self.root_name
        params: list[_Param] = []
        used: set[str] = set()

        def par(stem, value, unit, meaning, source, rule=None) -> str:
            pname, k = stem, 2
            while pname in used:
                pname, k = f"{stem}_{k}", k + 1
            used.add(pname)
            params.append(_Param(pname, _num(value), unit, meaning, source, rule))
            return pname

        pos_note = f"in {root}'s frame"
        height_note = f"above the ground plane (z = {_num(ground):g} m in {root}'s frame: the wheels' lowest points)"

        def body_fields(b: _Body, stem: str, what: str):
            m = par(f"m_{stem}", b.mass, "kg", f"mass of {what}", f"URDF link {b.link}/inertial/mass")
            com = [par(f"x_{stem}", b.com[0], "m", f"{what}: mass centre ahead of C",
                       f"URDF link {b.link}/inertial/origin (x {pos_note})"),
                   par(f"y_{stem}", b.com[1], "m", f"{what}: mass centre left of C",
                       f"URDF link {b.link}/inertial/origin (y {pos_note})"),
                   par(f"z_{stem}", b.com[2] - ground, "m", f"{what}: mass-centre height",
                       f"URDF link {b.link}/inertial/origin (z {height_note})")]
            return m, com

        # platform
        m_p, com_p = body_fields(platform, "p", f"the platform (link {platform.link})")
        izz = float(platform.inertia[2, 2])
        if not izz > 0:
            raise self.fail(f"link {platform.link}: inertial/inertia gives no yaw inertia (about the vertical through "
                            f"its mass centre): {izz!r}")
        I_p = par("I_p", izz, "kg m^2", "platform yaw inertia about the vertical through its mass centre",
                  f"URDF link {platform.link}/inertial/inertia (about the body z axis, rotated by the inertial and "
                  f"joint origins)")
        roll, pitch = float(platform.inertia[0, 0]), float(platform.inertia[1, 1])
        # payloads
        pay_rows = []
        taken: set[str] = set()

        def unique(stem: str) -> str:
            n = stem
            while n in taken:
                n += "_"
            taken.add(n)
            return n

        for b in payloads:
            pname = unique(_identifier(b.link, "payload"))
            what = f"link {b.link}" + (" (a castor: its mass stays on the robot)"
                                       if b.link in castor_links else "")
            m, com = body_fields(b, pname, what)
            iz = float(b.inertia[2, 2])
            I_b = par(f"I_{pname}", max(iz, 0.0), "kg m^2", f"yaw inertia of {what} about its mass centre",
                      f"URDF link {b.link}/inertial/inertia (about the body z axis)" if iz > 0 else
                      f"URDF link {b.link}/inertial: no inertia given (0)")
            pay_rows.append((pname, m, com, I_b))
        # axles: wheels at one x (right before left in each axle, front axle first)
        # (grouped by x within TOL first, then each group ordered by y: two wheels of one axle whose x
        # differs by rounding must not be ordered by that difference)
        groups: list[list[_Wheel]] = []
        for w in sorted(wheels, key=lambda w: -w.centre[0]):
            if groups and abs(groups[-1][0].centre[0] - w.centre[0]) <= TOL:
                groups[-1].append(w)
            else:
                groups.append([w])
        groups = [sorted(g, key=lambda w: w.centre[1]) for g in groups]
        wheels = [w for g in groups for w in g]
        if len(groups) == 1:
            axle_names = ["axle"]
        elif len(groups) == 2:
            axle_names = ["front", "rear"]
        else:
            axle_names = [f"axle_{k + 1}" for k in range(len(groups))]
        axle_rows = []
        for an, grp in zip(axle_names, groups):
            x = float(np.mean([w.centre[0] for w in grp]))
            joints = ", ".join(w.joint for w in grp)
            axle_rows.append((an, par(f"x_{an}", x, "m", f"axle {an}: position ahead of C",
                                      f"URDF joint{'s' if len(grp) > 1 else ''} {joints}/origin "
                                      f"(x of the wheel centres {pos_note})")))
        # per-wheel values; a number every wheel shares becomes one parameter (as in models/*.toml), so
        # that changing it changes every wheel, and the derivation stays as small as the robot is simple
        rows: list[dict[str, Any]] = []
        for an, grp in zip(axle_names, groups):
            for w in grp:
                wn = unique(_identifier(re.sub(r"_?joint$", "", w.joint), "wheel"))
                spin = float(w.body.inertia[1, 1])
                yaw = float(w.body.inertia[2, 2])
                for what, v in (("spin (about the axle)", spin), ("yaw (about the vertical)", yaw)):
                    if not v > 0:
                        raise self.fail(f"link {w.link}: inertial/inertia gives no {what} inertia: {v!r}")
                rows.append(dict(name=wn, axle=an, w=w, y_value=w.centre[1], radius=w.radius, mass=w.body.mass,
                                 spin=spin, yaw=yaw))

        fields = {
            "radius": ("r_w", "r", "m", "wheel radius", "positive",
                       lambda w: f"collision[{w.collision_index}]/geometry/cylinder/radius"),
            "mass": ("m_w", "m", "kg", "wheel mass", None, lambda w: "inertial/mass"),
            "spin": ("I_w", "Is", "kg m^2", "wheel inertia about the axle", None,
                     lambda w: "inertial/inertia (about the axle, body y)"),
            "yaw": ("I_m", "Iy", "kg m^2", "wheel inertia about a vertical diameter", None,
                    lambda w: "inertial/inertia (about the body z axis)"),
        }
        for key, (shared_name, stem, unit, meaning, rule, element) in fields.items():
            values = {_num(r[key]) for r in rows}
            if len(values) == 1:
                src = (f"URDF link{'s' if len(rows) > 1 else ''} {', '.join(r['w'].link for r in rows)}/"
                       f"{element(rows[0]['w'])}")
                pname = par(shared_name, rows[0][key], unit, meaning + (" (every wheel)" if len(rows) > 1 else ""),
                            src, rule)
                for r in rows:
                    r[f"{key}_text"] = pname
            else:
                for r in rows:
                    r[f"{key}_text"] = par(f"{stem}_{r['name']}", r[key], unit, f"wheel {r['name']}: {meaning}",
                                           f"URDF link {r['w'].link}/{element(r['w'])}", rule)
        half = {_num(abs(r["y_value"])) for r in rows}
        if len(half) == 1 and all(abs(r["y_value"]) > TOL for r in rows) and len(rows) > 1:
            srcs = ", ".join(f"{r['w'].joint}/origin" for r in rows)
            b = par("b", abs(rows[0]["y_value"]), "m", "half the track: each wheel's contact point from the centreline",
                    f"URDF joints {srcs} (y of the wheel centres {pos_note})", "positive")
            for r in rows:
                r["y_text"] = f"-{b}" if r["y_value"] < 0 else b
        else:
            for r in rows:
                w = r["w"]
                r["y_text"] = par(f"y_{r['name']}", r["y_value"], "m", f"wheel {r['name']}: contact point left of C",
                                  f"URDF joint {w.joint}/origin and link {w.link}/collision[{w.collision_index}]/"
                                  f"origin (y of the wheel centre {pos_note})")
        wheel_rows = [dict(name=r["name"], axle=r["axle"], y_value=r["y_value"], y=r["y_text"],
                           radius=r["radius_text"], mass=r["mass_text"], spin=r["spin_text"], yaw=r["yaw_text"])
                      for r in rows]
        mu = par("mu", self.mu, "1", "Coulomb friction coefficient of the wheels (static = kinetic)",
                 "NOT IN URDF: the importer's default (--mu)")
        castor_rows = []
        for c in castors:
            cn = unique(_identifier(re.sub(r"_?link$", "", c.link), "castor"))
            castor_rows.append((cn, par(f"x_{cn}", c.bottom[0], "m", f"castor {cn}: contact point ahead of C",
                                        f"URDF link {c.link}/collision sphere (its lowest point, x {pos_note})"),
                                par(f"y_{cn}", c.bottom[1], "m", f"castor {cn}: contact point left of C",
                                    f"URDF link {c.link}/collision sphere (its lowest point, y {pos_note})")))
        c_rr = (par("c_rr", self.c_rr, "1", "castor rolling-resistance coefficient",
                    "NOT IN URDF: the importer's default (--rolling-resistance)") if castors else None)
        g = par("g", self.gravity, "m/s^2", "gravitational acceleration", "NOT IN URDF: standard gravity (--gravity)")
        # drives: one per side when a side has more than one wheel (the torque laws give right, left pairs)
        right = [r["name"] for r in wheel_rows if r["y_value"] < 0]
        left = [r["name"] for r in wheel_rows if r["y_value"] > 0]
        shared = self.shared if self.shared is not None else (len(right) > 1 or len(left) > 1)
        contacts = len(wheel_rows) + len(castor_rows)

        model_name = name or _identifier(self.robot.name or "robot", "robot")
        if not re.fullmatch(r"[a-z][a-z0-9_]*", model_name):
            raise UrdfImportError(f"--name {model_name!r}: must be a lower-case identifier")
        description = (f"{self.robot.name} imported from its URDF ({_count(len(wheel_rows), 'wheel')}, "
                       f"{_count(len(castor_rows), 'castor')}, {_count(len(pay_rows), 'payload')})")
        out = [f"# Imported from {Path(self.where).name} by `wmrgen import urdf` (robot {self.robot.name!r}).",
               f"# Body frame: the root link {root}'s axes; C is its origin dropped onto the ground plane through",
               f"# the wheels' lowest points (z = {_num(ground):g} m in {root}'s frame).",
               f"# Not in the model file: the platform's roll and pitch inertias (ixx {_num(roll):g}, iyy "
               f"{_num(pitch):g} kg m^2 about",
               "# its mass centre in the body axes); the wheel friction, the castor rolling resistance and",
               "# gravity are not in a URDF: their values are the importer's defaults."]
        out += ["", "[model]", f"name = {_q(model_name)}",
                f"description = {_q(description)}",
                "", "[parameters]"]
        width = max(len(p.name) for p in params)
        for p in params:
            rule = f", rule = {_q(p.rule)}" if p.rule else ""
            out.append(f"{p.name.ljust(width)} = {{ value = {p.value!r}, unit = {_q(p.unit)}, meaning = "
                       f"{_q(p.meaning)}, source = {_q(p.source)}{rule} }}")
        out += ["", "[assumptions]"]
        if contacts > 3:
            out += [f"# {contacts} load-carrying contacts, three balance equations: equal suspension stiffness",
                    'indeterminate_loads = "equal_stiffness"']
        out += ["", "[ground]", f"gravity = {_q(g)}", "", "[platform]", f"mass = {_q(m_p)}",
                f"com = [{', '.join(_q(c) for c in com_p)}]", f"yaw_inertia = {_q(I_p)}"]
        for pname, m, com, I_b in pay_rows:
            out += ["", "[[payloads]]", f"name = {_q(pname)}", f"mass = {_q(m)}",
                    f"com = [{', '.join(_q(c) for c in com)}]", f"yaw_inertia = {_q(I_b)}"]
        for an, xname in axle_rows:
            out += ["", "[[axles]]", f"name = {_q(an)}", f"x = {_q(xname)}"]
        for r in wheel_rows:
            out += ["", "[[wheels]]", f"name = {_q(r['name'])}", f"axle = {_q(r['axle'])}", f"y = {_q(r['y'])}",
                    f"radius = {_q(r['radius'])}", f"mass = {_q(r['mass'])}", f"spin_inertia = {_q(r['spin'])}",
                    f"yaw_inertia = {_q(r['yaw'])}", f"friction = {_q(mu)}"]
        for cn, xname, yname in castor_rows:
            out += ["", "[[castors]]", f"name = {_q(cn)}", f"x = {_q(xname)}", f"y = {_q(yname)}",
                    f"rolling_resistance = {_q(c_rr)}"]
        if shared:
            for side, names in (("right", right), ("left", left)):
                if names:
                    out += ["", "[[drives]]", f"name = {_q(side)}", f"wheels = [{', '.join(_q(n) for n in names)}]"]
        notes = [f"platform: link {platform.link}", f"wheels: {', '.join(w.joint for w in wheels)}",
                 f"castors: {', '.join(c.link for c in castors) or 'none'}",
                 f"payloads: {', '.join(b.link for b in payloads) or 'none'}"]
        return "\n".join(out) + "\n", notes


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def _q(text: object) -> str:
    """A TOML basic string."""
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


# ---------------------------------------------------------------------------------------
# The public function
# ---------------------------------------------------------------------------------------
def _read_urdf(path: Path):
    try:
        from urdf_parser_py import urdf as U
        from urdf_parser_py.xml_reflection import core
    except ImportError:
        raise UrdfImportError("importing a URDF needs urdf_parser_py: pip install 'wmrgen[urdf]'") from None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UrdfImportError(f"{path}: cannot read the URDF ({exc.strerror})") from None
    if b"<xacro:" in data:
        raise UrdfImportError(f"{path}: a xacro file (it has <xacro:...> elements): expand it to a URDF first, "
                              f"`xacro {path.name} > robot.urdf`")
    complaints: list[str] = []
    old = core.on_error
    core.on_error = complaints.append  # the parser's notes on unknown elements: not printed
    try:
        with contextlib.redirect_stdout(None):
            robot = U.URDF.from_xml_string(data)
    except Exception as exc:  # the parser raises ParseError, AssertionError, ValueError, XML errors
        text = " ".join(str(exc).split())
        raise UrdfImportError(f"{path}: not a readable URDF: {text}") from None
    finally:
        core.on_error = old
    return robot


def import_urdf(urdf: str | Path, out: str | Path | None = None, *, name: str | None = None, base: str | None = None,
                fixed: tuple[str, ...] | list[str] = (), mu: float = DEFAULT_MU, gravity: float = DEFAULT_GRAVITY,
                rolling_resistance: float = 0.0, shared_side_drives: bool | None = None,
                force: bool = False) -> str:
    """The model file (TOML text) for a URDF; written to `out` when given.

    name: the model's name (default: the URDF robot's name as an identifier); base: the
    platform link (default: the first link with a mass from the root along fixed joints);
    fixed: joints to treat as fixed (a lidar's spinning head, an arm); mu, gravity,
    rolling_resistance: the numbers a URDF does not hold; shared_side_drives: one drive per
    side (default: when a side has more than one wheel).  The text passes the model-file
    checks before it is written; `out` is written atomically and an existing file is
    replaced only with force.  Raises UrdfImportError (one line, naming the joint or link)."""
    path = Path(urdf)
    robot = _read_urdf(path)
    for what, v in (("mu", mu), ("gravity", gravity), ("rolling_resistance", rolling_resistance)):
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (what == "gravity" and v == 0):
            raise UrdfImportError(f"{what} must be a finite number >= 0{' (> 0 for gravity)' * (what == 'gravity')}, "
                                  f"got {v!r}")
    imp = _Importer(robot, str(path), set(fixed), float(mu), float(gravity), float(rolling_resistance),
                    shared_side_drives)
    text, _notes = imp.build(name, base)
    _check(text, path, out, "" if "\n[[castors]]\n" in text else
           " (no castor found in the URDF: a castor is a link with a <sphere> collision whose bottom is on the "
           "wheels' ground)")
    if out is not None:
        from .base.owned import write_atomic, write_new
        target = Path(out)
        exists = f"{target} exists: refusing to overwrite it (pass --force, or choose another file)"
        if target.exists() and not force:
            raise OwnershipError(exists)
        if target.exists() and target.is_dir():
            raise OwnershipError(f"{target} is a folder")
        if force:
            write_atomic(target, text.encode("utf-8"))
        else:
            try:  # (a file that appears meanwhile is not replaced either)
                write_new(target, text.encode("utf-8"))
            except FileExistsError:
                raise OwnershipError(exists) from None
    return text


def _check(text: str, urdf: Path, out, hint: str) -> None:
    """The model-file checks (types, tipping, load balance) on the text, before it is written."""
    from .base.reader import load_model
    fname = Path(out).name if out is not None else "imported.toml"
    with tempfile.TemporaryDirectory(prefix="wmrgen-urdf-") as tmp:
        p = Path(tmp) / fname
        p.write_text(text, encoding="utf-8")
        try:
            load_model(p)
        except ModelFileError as exc:
            raise UrdfImportError(f"{urdf}: the imported model is refused by the model-file checks: "
                                  f"{exc.field}: {exc.message}{hint}") from None
