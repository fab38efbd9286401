"""Body-frame structure of the dynamics, derived and asserted (not assumed).

With body-frame velocities nu = (v_lon, v_lat, phidot, thetadot_<w>...), v = T(phi) nu
with T a rotation of (xdot_c, ydot_c):

* the mass matrix T^T M T is constant and the velocity terms are free of phi: the
  dynamics are invariant under rotation (gravity on a slope is the only phi term);
* the contact velocities are w = A_b nu with a constant matrix A_b.  Its rows: the
  longitudinal velocity of each wheel's contact point, the lateral velocity of each
  axle (all wheels on a rigid axle share it: the paper's zeta_dot), and the x, y
  velocity of each loaded castor;
* the generalized ground forces are T^T F = A_b^T Lambda, Lambda the force of each row
  (a wheel's F_Lo, an axle's total lateral force, a castor's force components);
* the balance right-hand side of the normal loads is affine in Lambda and in nu_dot:
  b = b0(nu, phi) + R_lambda Lambda + G_nu nu_dot, with constant R_lambda, G_nu.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .bodies import Geometry, centre_velocities, contact_velocities, simplify_trig
from .lagrangian import Dynamics
from .loads import Loads


@dataclass(frozen=True)
class Row:
    """A contact row: one component of a contact velocity."""

    name: str  # lon_<wheel>, lat_<axle>, x_<castor>, y_<castor>
    kind: str  # "lon", "lat", "castor_x", "castor_y"
    owner: str  # the wheel, axle or castor


@dataclass
class BodyFrame:
    nu: list[sp.Symbol]
    nu_dot: list[sp.Symbol]
    T: sp.Matrix  # v = T nu
    Mb: sp.Matrix  # constant body-frame mass matrix
    cb: sp.Matrix  # body-frame velocity terms, functions of nu
    Bb: sp.Matrix  # body-frame input matrix
    gb: sp.Matrix  # body-frame gravity (zero on level ground; depends on phi on a slope)
    rows: list[Row]
    Ab: sp.Matrix  # w = Ab nu
    lam: list[sp.Symbol]  # the row forces Lambda
    b0: sp.Matrix  # load balance: b = b0 + R_lam Lambda + G_nu nu_dot
    R_lam: sp.Matrix
    G_nu: sp.Matrix
    rates_nu: dict[str, sp.Expr]  # rho_<w> and zeta_<a> rates in terms of nu
    contact_velocity: dict[str, sp.Matrix]  # body-frame contact velocities in the world velocities
    centre_velocity: dict[str, sp.Matrix]


def contact_rows(S) -> list[Row]:
    spec = S.spec
    rows = [Row(f"lon_{w.name}", "lon", w.name) for w in spec.wheels]
    rows += [Row(f"lat_{a.name}", "lat", a.name) for a in spec.axles]
    for c in spec.loaded_castors:
        rows += [Row(f"x_{c.name}", "castor_x", c.name), Row(f"y_{c.name}", "castor_y", c.name)]
    return rows


def body_frame(G: Geometry, D: Dynamics, L: Loads) -> BodyFrame:
    S = G.S
    spec = S.spec
    phi = S.phi
    nv = S.n_v
    c, s = sp.cos(phi), sp.sin(phi)
    wheel_names = [w.name for w in spec.wheels]
    nu = [sp.Symbol("v_lon", real=True), sp.Symbol("v_lat", real=True), S.qd[2], *S.qd[3:nv]]
    nu_dot = [sp.Symbol("v_lon_d", real=True), sp.Symbol("v_lat_d", real=True), S.qdd[2], *S.qdd[3:nv]]
    T = sp.diag(sp.Matrix([[c, -s], [s, c]]), *([1] * (nv - 2)))
    T_dot = sp.diff(T, phi) * S.qd[2]
    v_of_nu = dict(zip(S.v, T * sp.Matrix(nu)))

    n = len(S.q)
    assert D.M[nv:, :].is_zero_matrix and D.M[:, nv:].is_zero_matrix, "rho and zeta carry no kinetic energy"
    assert all(sp.simplify(e) == 0 for e in D.EL_lhs[nv:]), "the Lagrangian is free of rho and zeta"
    assert all(e == 0 for e in D.Q[nv:n]), "no force does work on rho or zeta"
    Mv, Cv = D.M[:nv, :nv], D.C[:nv, :]
    Mb = (T.T * Mv * T).applyfunc(simplify_trig)
    assert all(not e.has(phi) for e in Mb), "the body-frame mass matrix must be constant"
    cb = (T.T * (Mv * T_dot * sp.Matrix(nu) + Cv.xreplace(v_of_nu))).applyfunc(simplify_trig)
    assert all(not e.has(phi) for e in cb), "the body-frame velocity terms must be free of phi"
    Bb = (T.T * D.B[:nv, :]).applyfunc(simplify_trig)
    gb = (T.T * D.Q_gravity[:nv, :]).applyfunc(simplify_trig)

    cv = contact_velocities(G)
    rows = contact_rows(S)
    w_exprs = []
    for r in rows:
        if r.kind == "lon":
            w_exprs.append(cv[r.owner][0])
        elif r.kind == "lat":
            on_axle = [w.name for w in spec.wheels if w.axle == r.owner]
            for other in on_axle[1:]:
                assert sp.simplify(cv[other][1] - cv[on_axle[0]][1]) == 0, \
                    "wheels on one rigid axle share the lateral slip velocity"
            w_exprs.append(cv[on_axle[0]][1])
        else:
            w_exprs.append(cv[r.owner][0 if r.kind == "castor_x" else 1])
    w_nu = sp.Matrix([simplify_trig(e.xreplace(v_of_nu)) for e in w_exprs])
    Ab = w_nu.jacobian(nu)
    assert all(not e.has(phi) for e in Ab) and (w_nu - Ab * sp.Matrix(nu)).applyfunc(sp.expand).is_zero_matrix

    lam = [sp.Symbol(f"Lambda_{r.name}", real=True) for r in rows]
    # Each row force in terms of the contact-force symbols; one per row (the first
    # wheel of an axle takes the axle's total minus the others').
    force_of = {}
    for r, L_r in zip(rows, lam):
        if r.kind == "lon":
            force_of[S.F_lo[r.owner]] = L_r
        elif r.kind == "lat":
            on_axle = [w.name for w in spec.wheels if w.axle == r.owner]
            force_of[S.F_la[on_axle[0]]] = L_r - sum(S.F_la[o] for o in on_axle[1:])
        elif r.kind == "castor_x":
            force_of[S.F_cx[r.owner]] = L_r
        else:
            force_of[S.F_cy[r.owner]] = L_r
    Qb = (T.T * D.F[:nv, :]).applyfunc(simplify_trig)
    Qb_lam = Qb.xreplace(force_of).applyfunc(sp.expand)
    assert (Qb_lam - Ab.T * sp.Matrix(lam)).applyfunc(sp.expand).is_zero_matrix, \
        "the generalized ground forces are A_b^T Lambda"

    # Load balance in Lambda and nu_dot.
    qdd_world = T * sp.Matrix(nu_dot) + T_dot * sp.Matrix(nu)
    acc = {S.qdd[0]: qdd_world[0], S.qdd[1]: qdd_world[1]}
    b = L.b.xreplace(force_of).xreplace(acc).xreplace(v_of_nu).applyfunc(simplify_trig)
    others = {S.F_la[w.name] for w in spec.wheels} | {S.qdd[k] for k in range(nv, n)}
    assert not any(e.has(*others) for e in b), "the loads depend on the row forces and nu_dot only"
    R_lam = b.jacobian(lam)
    G_nu = b.jacobian(nu_dot)
    assert all(not e.free_symbols & (set(lam) | set(nu_dot) | set(nu) | {phi}) for e in list(R_lam) + list(G_nu))
    b0 = (b - R_lam * sp.Matrix(lam) - G_nu * sp.Matrix(nu_dot)).applyfunc(simplify_trig)
    if spec.ground.slope is None:
        assert all(not e.has(phi) for e in b0), "on level ground the loads do not depend on the heading"

    ctr = centre_velocities(G)
    rates_nu = {}
    for w in spec.wheels:
        rates_nu[f"rho_{w.name}"] = simplify_trig(ctr[w.name][0].xreplace(v_of_nu))
    for a in spec.axles:
        first = next(w.name for w in spec.wheels if w.axle == a.name)
        rates_nu[spec.lateral_label(a.name)] = simplify_trig(ctr[first][1].xreplace(v_of_nu))
    del wheel_names
    return BodyFrame(nu, nu_dot, T, Mb, cb, Bb, gb, rows, Ab, lam, b0, R_lam, G_nu, rates_nu, cv, ctr)
