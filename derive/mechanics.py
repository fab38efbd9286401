"""First-principles mechanics: kinematics, kinetic energy, Lagrangian,
Euler-Lagrange equations and generalized forces by virtual power.

Nothing here starts from the paper's eq. (9): positions of every body are
written as functions of q, velocities come from differentiation, kinetic
energies from mass and inertia, and the equations of motion from the
Lagrangian.  The paper's printed equations are compared with these in check.py.

Frames: world W (X, Y, Z up); body frame of the platform with e_x forward,
e_y to the left, e_z up.  C is the reference point on the symmetry axis a
distance d ahead of the axle midpoint O_1; the right wheel is at y = -b.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from wmrgen.model_file import WHEEL_SUFFIX, WHEELS
from .symbols import Symbols


def rot_z(phi) -> sp.Matrix:
    c, s = sp.cos(phi), sp.sin(phi)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def simplify_trig(expr):
    """Targeted simplification for the small trigonometric pieces met here."""
    return sp.trigsimp(sp.expand(expr))


@dataclass
class Body:
    """A rigid body of the model: position of its mass centre, angular velocity, inertia."""

    name: str
    mass: sp.Expr
    position: sp.Matrix  # world frame, mass centre
    omega_body: sp.Matrix  # angular velocity in body-frame components
    inertia_body: sp.Matrix  # inertia tensor about the mass centre, body-frame axes
    z: sp.Expr  # height of the mass centre (for the potential energy)


@dataclass
class Mechanics:
    """Everything derived from first principles for one model structure."""

    S: Symbols
    bodies: list[Body]
    kinetic: dict[str, sp.Expr]  # per body and term
    T: sp.Expr  # total kinetic energy
    V: sp.Expr  # potential energy
    L: sp.Expr  # Lagrangian
    M8: sp.Matrix  # Euler-Lagrange mass matrix over all 8 coordinates
    EL_lhs: sp.Matrix  # d/dt dL/dqd - dL/dq, 8 entries, linear in qdd
    C8: sp.Matrix  # EL_lhs with qdd = 0
    Q8: sp.Matrix  # generalized forces of torques and contact forces (8)
    B8: sp.Matrix  # input matrix: Q8 = B8 T + F8
    F8: sp.Matrix  # generalized contact forces in terms of F_Lo, F_La
    rho_rates: dict[str, sp.Expr]  # first-principles definitions of rho_r, rho_l, zeta rates
    contact_velocity: dict[str, sp.Matrix]  # material velocity of each contact point, body frame
    slip: dict[str, sp.Expr]  # delta_r_d, delta_l_d, zeta_d (paper's eqs. 19-21)
    wheel_centre_velocity: dict[str, sp.Matrix]
    platform_velocity_sq: sp.Expr  # xdot_p^2 + ydot_p^2, eq. (6)
    com_body: sp.Matrix  # system mass centre relative to C, body frame (x, y)
    total_mass: sp.Expr
    normal_loads: dict[str, sp.Expr]  # N_r, N_l in terms of lateral friction forces


def _velocity(pos: sp.Matrix, S: Symbols) -> sp.Matrix:
    """Time derivative of a position that depends on q only: (dp/dq) qd."""
    return pos.jacobian(S.q) * sp.Matrix(S.qd)


def derive_mechanics(S: Symbols) -> Mechanics:
    x, y, phi = S.q[0], S.q[1], S.q[2]
    R = rot_z(phi)
    p_C = sp.Matrix([x, y, 0])
    Delta, d, b = S.p("Delta"), S.p("d"), S.p("b")
    g = S.p("g")
    h = S.p("h")
    side = {"right": -1, "left": 1}
    theta = {"right": S.q[3], "left": S.q[4]}
    theta_d = {"right": S.qd[3], "left": S.qd[4]}
    phi_d = S.qd[2]

    # --- Bodies -------------------------------------------------------------
    bodies = [Body(
        "platform", S.p("m_p"), p_C + R * sp.Matrix([Delta, 0, 0]),
        sp.Matrix([0, 0, phi_d]), sp.diag(0, 0, S.p("I_p")), 0,
    )]
    wheel_centre, contact = {}, {}
    for w in WHEELS:
        r_w = S.wheel("r", w)
        offset = sp.Matrix([-d, side[w] * b, 0])
        contact[w] = p_C + R * offset
        wheel_centre[w] = contact[w] + sp.Matrix([0, 0, r_w])
        # Wheel spins about the axle (body e_y: theta_dot > 0 rolls forward) and yaws with the platform.
        I_w, I_m = S.wheel("I_w", w), S.wheel("I_m", w)
        bodies.append(Body(
            f"wheel_{WHEEL_SUFFIX[w]}", S.wheel("m_w", w), wheel_centre[w],
            sp.Matrix([0, theta_d[w], phi_d]), sp.diag(I_m, I_w, I_m), r_w,
        ))
    del theta

    # --- Kinetic and potential energy ----------------------------------------
    kinetic = {}
    for body in bodies:
        v = _velocity(body.position, S)
        kinetic[f"{body.name}.translation"] = sp.expand(sp.Rational(1, 2) * body.mass * (v.T * v)[0])
        kinetic[f"{body.name}.rotation"] = sp.expand(
            sp.Rational(1, 2) * (body.omega_body.T * body.inertia_body * body.omega_body)[0])
    T = sp.expand(sp.trigsimp(sum(kinetic.values())))
    V = sum(body.mass * g * body.z for body in bodies)
    L = T - V

    # --- Euler-Lagrange: d/dt(dL/dqd) - dL/dq --------------------------------
    dL_dqd = sp.Matrix([sp.diff(L, s) for s in S.qd])
    M8 = dL_dqd.jacobian(S.qd)
    # d/dt of dL/dqd(q, qd) = (d/dq) qd + (d/dqd) qdd ; L has no explicit time.
    EL_lhs = dL_dqd.jacobian(S.q) * sp.Matrix(S.qd) + M8 * sp.Matrix(S.qdd) - sp.Matrix([sp.diff(L, s) for s in S.q])
    EL_lhs = EL_lhs.applyfunc(simplify_trig)
    C8 = EL_lhs.subs({s: 0 for s in S.qdd}).applyfunc(simplify_trig)
    M8 = M8.applyfunc(simplify_trig)

    # --- Contact kinematics ------------------------------------------------
    e_x, e_y = R[:, 0], R[:, 1]
    contact_velocity, wheel_centre_velocity = {}, {}
    omega_world = {}
    for w, body in zip(WHEELS, bodies[1:]):
        omega_world[w] = R * body.omega_body
        v_centre = _velocity(wheel_centre[w], S)
        wheel_centre_velocity[w] = sp.Matrix([simplify_trig((e_x.T * v_centre)[0]),
                                              simplify_trig((e_y.T * v_centre)[0])])
        # Material point of the wheel at the contact: v_centre + omega x (contact - centre).
        v_contact = v_centre + omega_world[w].cross(contact[w] - wheel_centre[w])
        contact_velocity[w] = sp.Matrix([simplify_trig((e_x.T * v_contact)[0]),
                                         simplify_trig((e_y.T * v_contact)[0])])

    # Definitions of the paper's extra coordinates (eqs. 2-4): longitudinal speed of
    # each wheel centre and lateral speed of the axle.
    rho_rates = {
        "rho_r": wheel_centre_velocity["right"][0],
        "rho_l": wheel_centre_velocity["left"][0],
        "zeta": wheel_centre_velocity["right"][1],
    }
    assert sp.simplify(wheel_centre_velocity["right"][1] - wheel_centre_velocity["left"][1]) == 0, \
        "the axle is rigid: both wheel centres have the same lateral velocity"
    # Slip velocities (eqs. 19-21): delta_dot = r theta_dot - rho_dot = -(contact longitudinal speed).
    slip = {
        "delta_r": sp.expand(-contact_velocity["right"][0]),
        "delta_l": sp.expand(-contact_velocity["left"][0]),
        "zeta": contact_velocity["right"][1],
    }
    assert sp.simplify(contact_velocity["right"][1] - contact_velocity["left"][1]) == 0, \
        "both contact points share the lateral slip velocity zeta_dot"

    # --- Generalized forces by virtual power ---------------------------------
    # Contact force on wheel w (body components F_Lo, F_La, N) at the contact point;
    # motor torque T_w acts on the wheel about the axle and -T_w on the platform.
    power = 0
    for i, w in enumerate(WHEELS):
        F_world = R * sp.Matrix([S.F_lo[w], S.F_la[w], S.N[w]])
        v_contact_world = _velocity(wheel_centre[w], S) + omega_world[w].cross(contact[w] - wheel_centre[w])
        power += (F_world.T * v_contact_world)[0]
        relative_spin = (R * sp.Matrix([0, 1, 0])).T * (omega_world[w] - sp.Matrix([0, 0, phi_d]))
        power += S.torques[i] * relative_spin[0]
    Q8 = sp.Matrix([simplify_trig(sp.diff(power, s)) for s in S.qd])
    B8 = Q8.jacobian(S.torques)
    F8 = (Q8 - B8 * sp.Matrix(S.torques)).applyfunc(sp.expand)

    # --- Platform velocity identity (eq. 6) ----------------------------------
    v_p = _velocity(bodies[0].position, S)
    platform_velocity_sq = simplify_trig((v_p.T * v_p)[0])

    # --- Normal loads from vertical force and roll-moment balance -----------
    total_mass = sum(body.mass for body in bodies)
    com_body = sp.Matrix([
        sp.expand(sum(body.mass * bx for body, bx in zip(bodies, [Delta, -d, -d])) / total_mass),
        sp.expand(sum(body.mass * by for body, by in zip(bodies, [0, -b, b])) / total_mass),
    ])
    # Moments about the system mass centre G (height h above ground), body x axis (roll):
    # sum_i (y_i - y_G) N_i - (0 - h) F_La_i = 0.  Rigid planar motion: no roll
    # acceleration; products of inertia and the gyroscopic moment of the spinning
    # wheels are neglected, as in the paper.  The castor carries no load (eq. 26).
    roll = sum((side[w] * b - com_body[1]) * S.N[w] + h * S.F_la[w] for w in WHEELS)
    vertical = sum(S.N[w] for w in WHEELS) - total_mass * g
    solution = sp.solve([roll, vertical], [S.N[w] for w in WHEELS], dict=True)[0]
    normal_loads = {w: sp.expand(solution[S.N[w]]) for w in WHEELS}

    return Mechanics(
        S=S, bodies=bodies, kinetic=kinetic, T=T, V=V, L=L, M8=M8, EL_lhs=EL_lhs, C8=C8, Q8=Q8,
        B8=B8, F8=F8, rho_rates=rho_rates, contact_velocity=contact_velocity, slip=slip,
        wheel_centre_velocity=wheel_centre_velocity, platform_velocity_sq=platform_velocity_sq,
        com_body=com_body, total_mass=total_mass, normal_loads=normal_loads,
    )
