"""A second, independent derivation with sympy.physics.mechanics.

Nothing here uses mechanics.py: frames, points, rigid bodies and the
Lagrangian come from sympy.physics.mechanics, the rolling constraints are the
velocities of the wheels' material contact points, and LagrangesMethod forms
the constrained equations with their multipliers.  Tests compare the
accelerations and constraint forces with the main derivation at random
states; the slip-mode generalized forces are compared the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from wmrgen.model_file import ModelSpec


@dataclass
class IndependentModel:
    q: list
    u: list
    params: dict  # name -> symbol
    torques: list
    forces: list  # contact force components (F_LoR, F_LaR, F_LoL, F_LaL) for the free (slip) form
    noslip: me.LagrangesMethod
    free: me.LagrangesMethod


def build(spec: ModelSpec) -> IndependentModel:
    t = me.dynamicsymbols._t
    x, y, phi, th_r, th_l = me.dynamicsymbols("x y phi theta_r theta_l")
    q = [x, y, phi, th_r, th_l]
    par = {name: sp.Symbol(name, real=True) for name in spec.symbols}

    def w(base, wheel):
        return par[spec.wheel_symbol(base, wheel)]

    T_r, T_l = sp.symbols("T_r T_l", real=True)
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [phi, N.z])
    O = me.Point("O")
    O.set_vel(N, 0)
    C = O.locatenew("C", x * N.x + y * N.y)
    C.set_vel(N, x.diff(t) * N.x + y.diff(t) * N.y)
    P = C.locatenew("P", par["Delta"] * B.x)
    P.v2pt_theory(C, N, B)
    platform = me.RigidBody("platform", P, B, par["m_p"], (me.inertia(B, 0, 0, par["I_p"]), P))

    bodies, contacts, frames = [platform], {}, {}
    side = {"right": -1, "left": 1}
    spin = {"right": th_r, "left": th_l}
    for wheel in ("right", "left"):
        Wf = B.orientnew(f"W_{wheel}", "Axis", [spin[wheel], B.y])
        centre = C.locatenew(f"centre_{wheel}", -par["d"] * B.x + side[wheel] * par["b"] * B.y
                             + w("r", wheel) * N.z)
        centre.v2pt_theory(C, N, B)
        contact = centre.locatenew(f"contact_{wheel}", -w("r", wheel) * N.z)
        contact.v2pt_theory(centre, N, Wf)  # material point of the wheel
        I = me.inertia(Wf, w("I_m", wheel), w("I_w", wheel), w("I_m", wheel))
        bodies.append(me.RigidBody(f"wheel_{wheel}", centre, Wf, w("m_w", wheel), (I, centre)))
        contacts[wheel] = contact
        frames[wheel] = Wf

    L = me.Lagrangian(N, *bodies)
    torque_loads = [(frames["right"], T_r * B.y), (B, -T_r * B.y), (frames["left"], T_l * B.y), (B, -T_l * B.y)]
    v_r, v_l = contacts["right"].vel(N), contacts["left"].vel(N)
    coneqs = [v_r.dot(B.x), v_l.dot(B.x), v_r.dot(B.y)]
    noslip = me.LagrangesMethod(L, q, forcelist=torque_loads, frame=N, nonhol_coneqs=coneqs)
    noslip.form_lagranges_equations()

    F = sp.symbols("F_LoR F_LaR F_LoL F_LaL", real=True)
    contact_loads = [(contacts["right"], F[0] * B.x + F[1] * B.y), (contacts["left"], F[2] * B.x + F[3] * B.y)]
    free = me.LagrangesMethod(L, q, forcelist=torque_loads + contact_loads, frame=N)
    free.form_lagranges_equations()
    return IndependentModel(q, [s.diff(t) for s in q], par, [T_r, T_l], list(F), noslip, free)


def _numeric(model: IndependentModel, expr, qv, uv, pv: dict, extra: dict | None = None):
    sub = {}
    t = me.dynamicsymbols._t
    for s, val in zip(model.q, qv):
        sub[s] = val
    for s, val in zip(model.u, uv):
        sub[s] = val
    sub.update({model.params[k]: v for k, v in pv.items()})
    if extra:
        sub.update(extra)
    # velocities first (they are derivatives of the coordinates)
    expr = me.msubs(expr, {s.diff(t): v for s, v in zip(model.q, uv)})
    return np.array(me.msubs(expr, sub).evalf(), dtype=float)


def noslip_solution(model: IndependentModel, qv, uv, torques, pv: dict):
    """Accelerations (5) and multipliers (3) of the no-slip model at one state."""
    extra = dict(zip(model.torques, torques))
    M = _numeric(model, model.noslip.mass_matrix_full, qv, uv, pv, extra)
    f = _numeric(model, model.noslip.forcing_full, qv, uv, pv, extra).ravel()
    sol = np.linalg.solve(M, f)
    n = len(model.q)
    return sol[n:2 * n], sol[2 * n:]


def free_solution(model: IndependentModel, qv, uv, torques, forces, pv: dict):
    """Accelerations (5) with given contact forces (F_LoR, F_LaR, F_LoL, F_LaL)."""
    extra = dict(zip(model.torques, torques))
    extra.update(dict(zip(model.forces, forces)))
    M = _numeric(model, model.free.mass_matrix, qv, uv, pv, extra)
    f = _numeric(model, model.free.forcing, qv, uv, pv, extra).ravel()
    return np.linalg.solve(M, f)
