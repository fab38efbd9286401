"""MuJoCo witness of a robot read from its URDF file: the same file `wmrgen import urdf` reads.

Written without derive/ or wmrgen/: MuJoCo parses the URDF itself (mujoco.MjSpec.from_file,
as mujoco.MjModel.from_xml_path would; fusestatic off so that no fixed link is merged into the
world), and this module only adds what a URDF does not say: a free joint on the root link, a
ground plane at the height the caller gives (the wheels' lowest point in the root link's
frame), and explicit contact pairs between the ground and the contact links' collision
geometry (every other collision is switched off).  The bodies, their masses, inertia tensors,
joint axes and the wheel cylinders are MuJoCo's reading of the URDF.

Contacts: a soft constraint (solref = (timeconst, 1), solimp dmin = dmax = imp); the wheel
cylinders touch the plane along a line (MuJoCo gives the rim points); per contact link the
normal load is the sum over its contact points of the normal force (world z).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np


def build(urdf: str | Path, contact_links: Sequence[str], root_height: float, timeconst: float = 0.002,
          timestep: float | None = None, imp: float = 0.95, friction: dict[str, float] | None = None,
          gravity: float = 9.81) -> mujoco.MjModel:
    """The URDF's robot on a ground plane.  contact_links: the links whose collision geometry
    touches the ground (wheels, castors); root_height: how high the root link's origin stands
    above the ground [m]; friction: {link: mu} (absent: frictionless, condim 1)."""
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.compiler.fusestatic = False
    spec.option.timestep = timeconst / 10.0 if timestep is None else timestep
    spec.option.gravity = [0.0, 0.0, -gravity]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.tolerance = 1e-12
    spec.option.iterations = 200
    root = spec.worldbody.first_body()
    root.pos = [0.0, 0.0, root_height]
    root.add_freejoint()
    for g in spec.geoms:
        g.contype, g.conaffinity = 0, 0
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0],
                            contype=0, conaffinity=0)
    friction = friction or {}
    for link in contact_links:
        body = spec.body(link)
        geoms = [g for g in spec.geoms if g.parent.name == link and g.type in (mujoco.mjtGeom.mjGEOM_CYLINDER,
                                                                               mujoco.mjtGeom.mjGEOM_SPHERE)]
        if not geoms or body is None:
            raise ValueError(f"link {link}: no cylinder or sphere collision geometry")
        for k, g in enumerate(geoms):
            g.name = f"{link}_contact{k}"
            mu = friction.get(link)
            spec.add_pair(geomname1="floor", geomname2=g.name, condim=1 if mu is None else 3,
                          friction=[mu or 0.0, mu or 0.0, 0.0, 0.0, 0.0], solref=[timeconst, 1.0],
                          solimp=[imp, imp, 0.001, 0.5, 2.0])
    return spec.compile()


def _loads(m: mujoco.MjModel, d: mujoco.MjData, bodies: dict[int, str]) -> dict[str, float]:
    out = dict.fromkeys(bodies.values(), 0.0)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        for gid in (c.geom1, c.geom2):
            b = int(m.geom_bodyid[gid])
            if b in bodies:
                mujoco.mj_contactForce(m, d, i, f6)
                normal = c.frame[:3]
                out[bodies[b]] += float(f6[0] * abs(normal[2]))
    return out


def rest_loads(urdf: str | Path, contact_links: Sequence[str], root_height: float, timeconst: float = 0.002,
               settle_time: float = 0.5) -> dict[str, float]:
    """The normal load of each contact link [N] at rest on level ground, after settle_time."""
    m = build(urdf, contact_links, root_height, timeconst)
    d = mujoco.MjData(m)
    bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link): link for link in contact_links}
    for _ in range(max(1, round(settle_time / m.opt.timestep))):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    return _loads(m, d, bodies)


def straight_run(urdf: str | Path, contact_links: Sequence[str], root_height: float, torques: dict[str, float],
                 t_end: float, mu: float, timeconst: float = 0.002, settle_time: float = 0.3) -> dict:
    """From rest (after settling), constant torques {joint: T [N m]} on the wheel joints for
    t_end: the root link's forward travel x [m], its heading change [rad] and final speed."""
    m = build(urdf, contact_links, root_height, timeconst, friction=dict.fromkeys(contact_links, mu))
    d = mujoco.MjData(m)
    for _ in range(max(1, round(settle_time / m.opt.timestep))):
        mujoco.mj_step(m, d)
    d.qvel[:] = 0.0
    x0 = d.qpos[:3].copy()
    dofs = {j: int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in torques}
    d.time = 0.0
    for _ in range(max(1, round(t_end / m.opt.timestep))):
        d.qfrc_applied[:] = 0.0
        for j, T in torques.items():
            d.qfrc_applied[dofs[j]] = T
        mujoco.mj_step(m, d)
    q = d.qpos[3:7]  # the root's quaternion (w, x, y, z): its heading
    heading = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    return {"x": float(d.qpos[0] - x0[0]), "y": float(d.qpos[1] - x0[1]), "heading": heading,
            "v": float(d.qvel[0]), "t": float(d.time)}
