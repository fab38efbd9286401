"""Energies, the Lagrangian, the Euler-Lagrange equations and the generalized forces.

Nothing here starts from the paper's eq. (9): the kinetic energy is summed over the
bodies of bodies.py (translation of the mass centre and rotation, 1/2 omega^T I omega),
the equations of motion follow from the Lagrangian, and the generalized forces of the
wheel torques, the ground forces and gravity follow from virtual power / the potential.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .bodies import Geometry, simplify_trig, velocity


@dataclass
class Dynamics:
    kinetic: dict[str, sp.Expr]  # per body and term
    T: sp.Expr  # total kinetic energy
    V: sp.Expr  # potential energy (constant on level ground)
    M: sp.Matrix  # d^2 T / d qd^2 over all coordinates
    EL_lhs: sp.Matrix  # d/dt dT/dqd - dT/dq, linear in qdd
    C: sp.Matrix  # EL_lhs with qdd = 0
    Q: sp.Matrix  # generalized forces of the torques and the ground forces (virtual power)
    B: sp.Matrix  # Q = B T + F
    F: sp.Matrix  # generalized ground forces, linear in the contact-force symbols
    Q_gravity: sp.Matrix  # -dV/dq: zero on level ground


def gravity_vector(G: Geometry) -> sp.Matrix:
    """Gravity in the ground plane's frame: an in-plane part g sin(slope) along the
    direction of steepest descent, and -g cos(slope) along the plane's normal."""
    S = G.S
    g = S.expr(S.spec.ground.gravity)
    if S.spec.ground.slope is None:
        return sp.Matrix([0, 0, -g])
    a, beta = S.expr(S.spec.ground.slope), S.expr(S.spec.ground.slope_direction)
    return sp.Matrix([g * sp.sin(a) * sp.cos(beta), g * sp.sin(a) * sp.sin(beta), -g * sp.cos(a)])


def dynamics(G: Geometry) -> Dynamics:
    S = G.S
    kinetic = {}
    for body in G.bodies:
        v = velocity(body.position, S)
        kinetic[f"{body.name}.translation"] = sp.expand(sp.Rational(1, 2) * body.mass * (v.T * v)[0])
        kinetic[f"{body.name}.rotation"] = sp.expand(
            sp.Rational(1, 2) * (body.omega_body.T * body.inertia_body * body.omega_body)[0])
    T = sp.expand(sp.trigsimp(sum(kinetic.values())))
    gvec = gravity_vector(G)
    V = sp.expand(-sum(body.mass * (gvec.T * sp.Matrix([body.position[0], body.position[1], body.local[2]]))[0]
                       for body in G.bodies))
    Q_gravity = sp.Matrix([-sp.diff(V, s) for s in S.q]).applyfunc(simplify_trig)

    # d/dt of dT/dqd(q, qd) = (d/dq) qd + (d/dqd) qdd (no explicit time).
    dT_dqd = sp.Matrix([sp.diff(T, s) for s in S.qd])
    M = dT_dqd.jacobian(S.qd)
    EL = dT_dqd.jacobian(S.q) * sp.Matrix(S.qd) + M * sp.Matrix(S.qdd) - sp.Matrix([sp.diff(T, s) for s in S.q])
    EL = EL.applyfunc(simplify_trig)
    C = EL.subs({s: 0 for s in S.qdd}).applyfunc(simplify_trig)
    M = M.applyfunc(simplify_trig)

    # Virtual power of the ground forces (body components F_Lo, F_La, N at the material
    # contact point), of the motor torques (T on the wheel about its axle, -T on the
    # platform) and of the castor forces (at the castor point).
    R = G.R
    power = sp.Integer(0)
    for w in S.spec.wheels:
        F_world = R * sp.Matrix([S.F_lo[w.name], S.F_la[w.name], S.N[w.name]])
        centre = G.wheel_centre[w.name]
        omega = G.wheel_omega_world[w.name]
        v_contact = velocity(centre, S) + omega.cross(G.wheel_contact[w.name] - centre)
        power += (F_world.T * v_contact)[0]
        relative_spin = (R * sp.Matrix([0, 1, 0])).T * (omega - sp.Matrix([0, 0, S.qd[2]]))
        power += S.torque[w.name] * relative_spin[0]
    for c in S.spec.loaded_castors:
        F_world = R * sp.Matrix([S.F_cx[c.name], S.F_cy[c.name], S.N[c.name]])
        power += (F_world.T * velocity(G.castor_point[c.name], S))[0]
    Q = sp.Matrix([simplify_trig(sp.diff(power, s)) for s in S.qd])
    B = Q.jacobian(S.torques) if S.torques else sp.zeros(len(S.q), 0)
    F = (Q - B * sp.Matrix(S.torques)).applyfunc(sp.expand) if S.torques else Q.applyfunc(sp.expand)
    return Dynamics(kinetic, T, V, M, EL, C, Q, B, F, Q_gravity)
