"""A second, independent derivation with sympy.physics.mechanics.

Nothing here uses derive/mechanics or derive/model: frames, points, rigid bodies and
the Lagrangian come from sympy.physics.mechanics, built from the model file's own
data (the expressions are turned into SymPy here, separately), the rolling
constraints are the velocities of the wheels' material contact points, and
LagrangesMethod forms the constrained equations with their multipliers.  Gravity on a
slope enters as a force on every body in the plane; castor forces as given loads at
the castor points.  Tests compare the accelerations and constraint forces with the
main derivation at random states, and the slip-mode dynamics with the contact forces
the main derivation computes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from wmrgen.base.spec import ModelSpec


def _sym(tree: tuple, par: dict[str, sp.Symbol]) -> sp.Expr:
    kind = tree[0]
    if kind == "num":
        return sp.nsimplify(tree[1]) if float(tree[1]).is_integer() else sp.Float(tree[1])
    if kind == "par":
        return par[tree[1]]
    if kind == "neg":
        return -_sym(tree[1], par)
    if kind == "sqrt":
        return sp.sqrt(_sym(tree[1], par))
    a, b = _sym(tree[1], par), _sym(tree[2], par)
    return {"+": a + b, "-": a - b, "*": a * b, "/": a / b, "**": a ** b}[kind]


@dataclass
class IndependentModel:
    q: list
    u: list
    params: dict  # name -> symbol
    torques: list  # one per driven wheel
    forces: list  # ground force components, per wheel (F_lo, F_la) then per castor (F_x, F_y)
    noslip: me.LagrangesMethod
    free: me.LagrangesMethod


def build(spec: ModelSpec) -> IndependentModel:
    t = me.dynamicsymbols._t
    x, y, phi = me.dynamicsymbols("x y phi")
    thetas = me.dynamicsymbols(" ".join(f"theta_{w.name}" for w in spec.wheels))
    thetas = list(thetas) if isinstance(thetas, (list, tuple)) else [thetas]
    q = [x, y, phi, *thetas]
    par = {p.symbol: sp.Symbol(p.symbol, real=True) for p in spec.parameters}

    def e(quantity):
        return _sym(quantity.tree, par)

    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [phi, N.z])
    O = me.Point("O")
    O.set_vel(N, 0)
    C = O.locatenew("C", x * N.x + y * N.y)
    C.set_vel(N, x.diff(t) * N.x + y.diff(t) * N.y)
    bodies, gravity_loads = [], []
    if spec.ground.slope is not None:
        g = e(spec.ground.gravity)
        a, beta = e(spec.ground.slope), e(spec.ground.slope_direction)
        g_plane = g * sp.sin(a) * (sp.cos(beta) * N.x + sp.sin(beta) * N.y)
    else:
        g_plane = None
    for k, body in enumerate(spec.bodies):
        P = C.locatenew(f"P{k}", e(body.com[0]) * B.x + e(body.com[1]) * B.y)
        P.v2pt_theory(C, N, B)
        bodies.append(me.RigidBody(body.name, P, B, e(body.mass), (me.inertia(B, 0, 0, e(body.yaw_inertia)), P)))
        if g_plane is not None:
            gravity_loads.append((P, e(body.mass) * g_plane))
    axle_x = {ax.name: e(ax.x) for ax in spec.axles}
    contacts, frames = {}, {}
    for w, th in zip(spec.wheels, thetas):
        Wf = B.orientnew(f"W_{w.name}", "Axis", [th, B.y])
        centre = C.locatenew(f"centre_{w.name}", axle_x[w.axle] * B.x + e(w.y) * B.y + e(w.radius) * N.z)
        centre.v2pt_theory(C, N, B)
        contact = centre.locatenew(f"contact_{w.name}", -e(w.radius) * N.z)
        contact.v2pt_theory(centre, N, Wf)  # material point of the wheel
        inertia = me.inertia(Wf, e(w.yaw_inertia), e(w.spin_inertia), e(w.yaw_inertia))
        bodies.append(me.RigidBody(f"wheel_{w.name}", centre, Wf, e(w.mass), (inertia, centre)))
        if g_plane is not None:
            gravity_loads.append((centre, e(w.mass) * g_plane))
        contacts[w.name] = contact
        frames[w.name] = Wf
    castor_points = {}
    for c in spec.loaded_castors:
        P = C.locatenew(f"castor_{c.name}", e(c.x) * B.x + e(c.y) * B.y)
        P.v2pt_theory(C, N, B)
        castor_points[c.name] = P

    L = me.Lagrangian(N, *bodies)
    torques = [sp.Symbol(f"T_{w.name}", real=True) for w in spec.wheels if w.driven]
    torque_of = {w.name: sp.Symbol(f"T_{w.name}", real=True) for w in spec.wheels if w.driven}
    torque_loads = []
    for w in spec.wheels:
        if w.name in torque_of:
            torque_loads += [(frames[w.name], torque_of[w.name] * B.y), (B, -torque_of[w.name] * B.y)]
    rolling = []
    for w in spec.wheels:
        rolling.append(contacts[w.name].vel(N).dot(B.x))
    for ax in spec.axles:
        first = next(w.name for w in spec.wheels if w.axle == ax.name)
        rolling.append(contacts[first].vel(N).dot(B.y))
    F = []
    contact_loads = []
    for w in spec.wheels:
        f_lo, f_la = sp.symbols(f"F_lo_{w.name} F_la_{w.name}", real=True)
        F += [f_lo, f_la]
        contact_loads.append((contacts[w.name], f_lo * B.x + f_la * B.y))
    castor_loads = []
    for c in spec.loaded_castors:
        fx, fy = sp.symbols(f"F_x_{c.name} F_y_{c.name}", real=True)
        F += [fx, fy]
        castor_loads.append((castor_points[c.name], fx * B.x + fy * B.y))
    base = torque_loads + gravity_loads + castor_loads
    noslip = me.LagrangesMethod(L, q, forcelist=base if base else None, frame=N, nonhol_coneqs=rolling)
    noslip.form_lagranges_equations()
    free = me.LagrangesMethod(L, q, forcelist=base + contact_loads, frame=N)
    free.form_lagranges_equations()
    return IndependentModel(q, [s.diff(t) for s in q], par, torques, F, noslip, free)


def _numeric(model: IndependentModel, expr, qv, uv, pv: dict, extra: dict | None = None):
    sub = {}
    t = me.dynamicsymbols._t
    for s, val in zip(model.q, qv):
        sub[s] = val
    sub.update({model.params[k]: v for k, v in pv.items()})
    if extra:
        sub.update(extra)
    expr = me.msubs(expr, {s.diff(t): v for s, v in zip(model.q, uv)})
    return np.array(me.msubs(expr, sub).evalf(), dtype=float)


def noslip_solution(model: IndependentModel, qv, uv, torques, pv: dict, castor_forces=()):
    """Accelerations and multipliers (one per wheel, then one per axle) of the rolling
    model at one state; castor_forces: (F_x, F_y) per loaded castor, given."""
    extra = dict(zip(model.torques, torques))
    n_wheel_forces = len(model.forces) - 2 * (len(castor_forces) // 2 if castor_forces else 0)
    extra.update(dict(zip(model.forces[n_wheel_forces:], castor_forces)))
    M = _numeric(model, model.noslip.mass_matrix_full, qv, uv, pv, extra)
    f = _numeric(model, model.noslip.forcing_full, qv, uv, pv, extra).ravel()
    sol = np.linalg.solve(M, f)
    n = len(model.q)
    return sol[n:2 * n], sol[2 * n:]


def free_solution(model: IndependentModel, qv, uv, torques, forces, pv: dict):
    """Accelerations with given ground forces (per wheel F_lo, F_la; per castor F_x, F_y)."""
    extra = dict(zip(model.torques, torques))
    extra.update(dict(zip(model.forces, forces)))
    M = _numeric(model, model.free.mass_matrix, qv, uv, pv, extra)
    f = _numeric(model, model.free.forcing, qv, uv, pv, extra).ravel()
    return np.linalg.solve(M, f)
