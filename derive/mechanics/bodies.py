"""Kinematics from first principles: where every body and contact point is, as a
function of the coordinates q, and how fast it moves.

Frames: world W (X, Y in the ground plane, Z up from it); body frame of the platform
with e_x forward, e_y to the left, e_z up, origin C on the ground.  Each wheel turns
on its axle (body e_y, theta_dot > 0 rolls forward) and yaws with the platform; its
material contact point lies a radius below its centre.  A castor is a massless
point that follows the platform (its swivel is frictionless).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..model.symbols import Symbols


def rot_z(phi) -> sp.Matrix:
    c, s = sp.cos(phi), sp.sin(phi)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


BIG = 60  # operations above which trigsimp gives way to the polynomial reduction below


def trig_reduce(expr):
    """cos^2 + sin^2 = 1 applied exactly and fast: every angle's cos and sin become symbols
    c, s, the numerator and denominator are reduced modulo c^2 + s^2 - 1 (a Groebner
    basis: what is left has degree <= 1 in c), and c, s go back.  Canonical, and
    milliseconds where trigsimp takes seconds on the big expressions of a payload or a
    slope."""
    trig = sorted(expr.atoms(sp.cos, sp.sin), key=sp.default_sort_key)
    angles = sorted({t.args[0] for t in trig}, key=sp.default_sort_key)
    if not angles:
        return sp.expand(expr)
    cs = [(sp.Dummy(f"c{k}"), sp.Dummy(f"s{k}")) for k in range(len(angles))]
    fwd = {}
    for (c, s_), a in zip(cs, angles):
        fwd[sp.cos(a)], fwd[sp.sin(a)] = c, s_
    num, den = sp.fraction(sp.together(expr.subs(fwd)))
    basis = [c ** 2 + s_ ** 2 - 1 for c, s_ in cs]
    gens = [v for pair in cs for v in pair]
    num = sp.reduced(sp.expand(num), basis, *gens)[1]
    den = sp.reduced(sp.expand(den), basis, *gens)[1]
    back = {v: k for k, v in fwd.items()}
    return sp.expand(num.subs(back)) / sp.expand(den.subs(back)) if den != 1 else sp.expand(num.subs(back))


def simplify_trig(expr):
    """Targeted simplification for the trigonometric pieces met here (trigsimp on small
    ones, which keeps the paper's model in its familiar form; trig_reduce on big ones)."""
    e = sp.expand(expr)
    if sp.count_ops(e) > BIG:
        return trig_reduce(e)
    return sp.trigsimp(e)


def velocity(pos: sp.Matrix, S: Symbols) -> sp.Matrix:
    """Time derivative of a position that depends on q only: (dp/dq) qd."""
    return pos.jacobian(S.q) * sp.Matrix(S.qd)


@dataclass
class Body:
    """A rigid body: position of its mass centre (world), angular velocity and inertia
    tensor (body-frame components), and its height above the ground."""

    name: str
    kind: str  # "platform", "payload", "wheel", "rotor" (a motor's, massless: its mass is the wheel's)
    mass: sp.Expr
    position: sp.Matrix
    omega_body: sp.Matrix
    inertia_body: sp.Matrix
    local: sp.Matrix  # mass centre in the body frame (x, y, z)


@dataclass
class Geometry:
    S: Symbols
    R: sp.Matrix
    bodies: list[Body]
    wheel_centre: dict[str, sp.Matrix]  # world
    wheel_contact: dict[str, sp.Matrix]  # world, on the ground
    wheel_omega_world: dict[str, sp.Matrix]
    castor_point: dict[str, sp.Matrix]  # world
    wheel_xy: dict[str, tuple[sp.Expr, sp.Expr]]  # contact point in the body frame
    castor_xy: dict[str, tuple[sp.Expr, sp.Expr]]
    axle_x: dict[str, sp.Expr]


def geometry(S: Symbols) -> Geometry:
    spec = S.spec
    x, y, phi = S.q[0], S.q[1], S.q[2]
    R = rot_z(phi)
    p_C = sp.Matrix([x, y, 0])
    phi_d = S.qd[2]
    lumped = spec.assumptions.lumped_height
    bodies = []
    for b in spec.bodies:
        z = S.expr(lumped) if lumped is not None else S.expr(b.com[2])
        local = sp.Matrix([S.expr(b.com[0]), S.expr(b.com[1]), z])
        bodies.append(Body(b.name, "platform" if b is spec.platform else "payload", S.expr(b.mass),
                           p_C + R * sp.Matrix([local[0], local[1], 0]), sp.Matrix([0, 0, phi_d]),
                           sp.diag(0, 0, S.expr(b.yaw_inertia)), local))
    axle_x = {a.name: S.expr(a.x) for a in spec.axles}
    wheel_centre, wheel_contact, omega_world, wheel_xy = {}, {}, {}, {}
    for w in spec.wheels:
        r_w = S.expr(w.radius)
        xy = (axle_x[w.axle], S.expr(w.y))
        wheel_xy[w.name] = xy
        wheel_contact[w.name] = p_C + R * sp.Matrix([xy[0], xy[1], 0])
        wheel_centre[w.name] = wheel_contact[w.name] + sp.Matrix([0, 0, r_w])
        _, theta_d = S.theta(w.name)
        omega_body = sp.Matrix([0, theta_d, phi_d])
        omega_world[w.name] = R * omega_body
        I_w, I_m = S.expr(w.spin_inertia), S.expr(w.yaw_inertia)
        z = S.expr(lumped) if lumped is not None else r_w
        bodies.append(Body(f"wheel_{w.name}", "wheel", S.expr(w.mass), wheel_centre[w.name], omega_body,
                           sp.diag(I_m, I_w, I_m), sp.Matrix([xy[0], xy[1], z])))
        motor = spec.motor(w.name)
        if motor is not None:
            # The motor's rotor: an axis parallel to the axle, turning at n thetadot relative to the
            # platform (in the wheel's sense: a coaxial, e.g. planetary, gearmotor).  Its mass and
            # its inertia about the other axes are part of the wheel's (mass, yaw_inertia); its
            # kinetic energy (1/2) J_r (n thetadot)^2 is the reflected inertia n^2 J_r on the wheel
            # spin, its angular momentum J_r n thetadot enters the pitch and roll balances.
            n, J_r = S.expr(motor.gear_ratio), S.expr(motor.rotor_inertia)
            bodies.append(Body(f"rotor_{w.name}", "rotor", sp.Integer(0), wheel_centre[w.name],
                               sp.Matrix([0, n * theta_d, phi_d]), sp.diag(0, J_r, 0), sp.Matrix([xy[0], xy[1], z])))
    castor_point, castor_xy = {}, {}
    for c in spec.loaded_castors:
        xy = (S.expr(c.x), S.expr(c.y))
        castor_xy[c.name] = xy
        castor_point[c.name] = p_C + R * sp.Matrix([xy[0], xy[1], 0])
    return Geometry(S, R, bodies, wheel_centre, wheel_contact, omega_world, castor_point, wheel_xy, castor_xy,
                    axle_x)


def contact_velocities(G: Geometry) -> dict[str, sp.Matrix]:
    """Body-frame (longitudinal, lateral) velocity of every wheel's material contact
    point, v_centre + omega x (contact - centre), and of every castor point."""
    S, R = G.S, G.R
    e_x, e_y = R[:, 0], R[:, 1]
    out = {}
    for name, centre in G.wheel_centre.items():
        v = velocity(centre, S) + G.wheel_omega_world[name].cross(G.wheel_contact[name] - centre)
        out[name] = sp.Matrix([simplify_trig((e_x.T * v)[0]), simplify_trig((e_y.T * v)[0])])
    for name, point in G.castor_point.items():
        v = velocity(point, S)
        out[name] = sp.Matrix([simplify_trig((e_x.T * v)[0]), simplify_trig((e_y.T * v)[0])])
    return out


def centre_velocities(G: Geometry) -> dict[str, sp.Matrix]:
    """Body-frame (longitudinal, lateral) velocity of every wheel centre."""
    S, R = G.S, G.R
    e_x, e_y = R[:, 0], R[:, 1]
    out = {}
    for name, centre in G.wheel_centre.items():
        v = velocity(centre, S)
        out[name] = sp.Matrix([simplify_trig((e_x.T * v)[0]), simplify_trig((e_y.T * v)[0])])
    return out
