"""Normal loads from the balance the structure implies.

The planar model has no vertical, roll or pitch motion, so the ground's normal forces
N_j (wheels and loaded castors) follow from the balance of the vertical force and of
the roll and pitch moments (Newton-Euler for the whole robot).  Moments are taken
about O, the point of the ground below C, with absolute accelerations:

    sum_j r_j x F_j + sum_b r_b x m_b g = sum_b r_b x m_b a_b + sum_b dH_b/dt

(valid for any point O).  The ground forces act at ground level (z = 0), so their
tangential parts have no roll or pitch moment about O; only N_j does (y_j N_j in
roll, -x_j N_j in pitch).  The inertial (d'Alembert) forces m_b a_b act at each
body's height z_b; they are split as h_G sum_b m_b a_b + sum_b (z_b - h_G) m_b a_b,
and by Newton's law sum_b m_b a_b = sum_j F_j + M g_plane, so that a robot whose
bodies share one height (the paper's lumped h, eq. 26) needs no accelerations: the
loads are affine in the total ground force.  dH_b/dt in body-frame components is
I_b omega_b_dot + (phidot e_z) x I_b omega_b: for a wheel spinning at theta_dot this
holds the gyroscopic roll moment -I_w theta_dot phidot and the pitch moment
I_w theta_ddot.

With more load-carrying contacts than balance equations the loads are statically
indeterminate; the model file names the rule: equal_stiffness, a rigid body on equal
springs, whose loads are the least-squares solution N = A^T (A A^T)^-1 b.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .bodies import BIG, Geometry, trig_reduce, velocity
from .lagrangian import gravity_vector


@dataclass
class Loads:
    contacts: list[str]  # load-carrying contacts: the wheels, then the loaded castors
    position: dict[str, tuple[sp.Expr, sp.Expr]]  # contact point (x, y) in the body frame
    rows: tuple[str, ...]  # balance equations used: vertical, roll [, pitch]
    A: sp.Matrix  # A N = b
    b: sp.Matrix  # in the contact forces, the accelerations qdd, the velocities and q
    W: sp.Matrix  # N = W b
    N: dict[str, sp.Expr]  # N_j = (W b)_j
    total_mass: sp.Expr
    com: sp.Matrix  # system mass centre in the body frame (x, y, z)


def normal_loads(G: Geometry) -> Loads:
    S = G.S
    spec = S.spec
    R = G.R
    phi_d = S.qd[2]
    g_plane = gravity_vector(G)
    g_body = R.T * g_plane  # gravity in body-frame components
    M = sum(b.mass for b in G.bodies)
    com = sp.Matrix([sp.cancel(sum(b.mass * b.local[k] for b in G.bodies) / M) for k in range(3)])
    h_G = com[2]

    # Ground forces (body frame) and their points.
    contacts, position, force = [], {}, {}
    for w in spec.wheels:
        contacts.append(w.name)
        position[w.name] = G.wheel_xy[w.name]
        force[w.name] = sp.Matrix([S.F_lo[w.name], S.F_la[w.name], S.N[w.name]])
    for c in spec.loaded_castors:
        contacts.append(c.name)
        position[c.name] = G.castor_xy[c.name]
        force[c.name] = sp.Matrix([S.F_cx[c.name], S.F_cy[c.name], S.N[c.name]])
    total_ground = sum((force[j] for j in contacts), sp.zeros(3, 1))

    # Inertial forces: the split about h_G; Newton's law for the sum.
    lumped = spec.assumptions.lumped_height is not None
    sum_ma = sp.Matrix([total_ground[0] + M * g_body[0], total_ground[1] + M * g_body[1], 0])
    inertial = sp.Matrix([0, 0, 0])  # roll and pitch parts of sum_b r_b x m_b a_b (about O)
    for b in G.bodies:
        v = velocity(b.position, S)
        a_world = v.jacobian(S.q) * sp.Matrix(S.qd) + v.jacobian(S.qd) * sp.Matrix(S.qdd)
        a = (R.T * a_world).applyfunc(sp.expand)
        a[2] = 0
        # (the x, y of the mass centre give r x m a a yaw part only: not needed here)
        dz = sp.expand(b.local[2] - h_G)
        if not lumped and dz != 0:
            inertial += sp.Matrix([0, 0, dz]).cross(b.mass * a)
    inertial += sp.Matrix([0, 0, h_G]).cross(sum_ma)
    # Angular momentum of each body (body-frame components rotate with the platform at phidot).
    H_dot = sp.zeros(3, 1)
    frame = sp.Matrix([0, 0, phi_d])
    for b in G.bodies:
        omega_dot = b.omega_body.jacobian(S.qd) * sp.Matrix(S.qdd)
        H = b.inertia_body * b.omega_body
        gyro = frame.cross(H)
        if b.kind in ("wheel", "rotor") and spec.assumptions.no_wheel_gyroscopics:
            gyro = sp.zeros(3, 1)
        H_dot += b.inertia_body * omega_dot + gyro
    gravity_moment = sum((b.local.cross(b.mass * g_body) for b in G.bodies), sp.zeros(3, 1))
    # sum_j r_j x N_j e_z = required moment
    required = inertial + H_dot - gravity_moment - sum(
        (sp.Matrix([position[j][0], position[j][1], 0]).cross(sp.Matrix([force[j][0], force[j][1], 0]))
         for j in contacts), sp.zeros(3, 1))
    rows = ("vertical", "roll") if spec.assumptions.pitch_ignored else ("vertical", "roll", "pitch")
    row_A = {"vertical": [sp.Integer(1)] * len(contacts), "roll": [position[j][1] for j in contacts],
             "pitch": [-position[j][0] for j in contacts]}
    row_b = {"vertical": -M * g_body[2], "roll": required[0], "pitch": required[1]}
    A = sp.Matrix([row_A[r] for r in rows])
    b = sp.Matrix([sp.expand(row_b[r]) for r in rows]).applyfunc(
        lambda e: sp.expand(sp.trigsimp(sp.cancel(e))) if sp.count_ops(e) <= BIG else trig_reduce(sp.cancel(e)))
    if A.shape[1] == A.shape[0]:
        W = A.inv()
    else:
        W = A.T * (A * A.T).inv()
    W = W.applyfunc(sp.simplify)
    Nexpr = W * b
    N = {j: sp.expand(sp.cancel(sp.expand(Nexpr[k]))) for k, j in enumerate(contacts)}
    return Loads(contacts, position, rows, A, b, W, N, M, com)
