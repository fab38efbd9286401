"""Body-frame structure and the explicit dynamics of every contact mode.

Structure exploited (each fact is derived and asserted, not assumed):

* With body-frame velocities nu = (v_lon, v_lat, phidot, thetadot_r, thetadot_l),
  v = T(phi) nu with T a rotation, the mass matrix T^T M T is constant and the
  velocity terms are free of phi: the dynamics are rotation invariant.
* The contact slip velocities are w = A_b nu with a constant 3x5 matrix A_b
  (rows: right longitudinal, left longitudinal, shared lateral), and the
  generalized contact forces are T^T Q = A_b^T Lambda with
  Lambda = (F_LoR, F_LoL, F_LaR + F_LaL).
* The normal loads are affine in the total lateral force only.

A mode says which contacts stick.  Sticking contacts contribute constraint
rows of A_b (their multipliers are the constraint forces); sliding contacts
contribute Coulomb forces of magnitude mu*N opposing their slip velocity,
which are linear in the normal loads, which are affine in the total lateral
force.  Eliminating in that order leaves a linear system of at most 3x3 for
the constraint forces (the Schur complement A_S M_b^-1 A_b^T P); no 8x8 (or
5x5) symbolic inverse is ever formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .mechanics import Mechanics, simplify_trig
from wmrgen.model_file import WHEEL_SUFFIX, WHEELS
from .program import IsZero, Program, SafeSqrt, Sign, solve_small

# mode name -> contacts that stick
MODES = {
    "slip": (),
    "noslip": ("right", "left"),
    "slip_r": ("left",),  # right wheel slips (longitudinally), left wheel rolls
    "slip_l": ("right",),  # left wheel slips (longitudinally), right wheel rolls
}
MODE_DOC = {
    "slip": "both contacts slide: Coulomb traction at each wheel (paper, Sec. II-D)",
    "noslip": "both wheels roll without slipping (paper, Sec. II-E, eqs. 31-33)",
    "slip_r": "right wheel slides longitudinally, left wheel rolls and holds the lateral force "
              "(not in the paper: a single wheel spinning or skidding)",
    "slip_l": "left wheel slides longitudinally, right wheel rolls and holds the lateral force "
              "(not in the paper: a single wheel spinning or skidding)",
}
ROW_LON = {"right": 0, "left": 1}
ROW_LAT = 2
CONTACT_ROWS = ("right longitudinal", "left longitudinal", "lateral")


@dataclass
class BodyFrame:
    nu: list[sp.Symbol]  # body-frame velocities (v_lon, v_lat, phidot, thetadot_r, thetadot_l)
    T: sp.Matrix  # v = T nu
    T_dot: sp.Matrix  # dT/dt (in terms of phidot)
    Mb: sp.Matrix  # constant body-frame mass matrix
    cb: sp.Matrix  # body-frame velocity terms, functions of nu
    Ab: sp.Matrix  # contact slip-velocity matrix, w = Ab nu
    Bb: sp.Matrix
    N_const: dict[str, sp.Expr]  # normal loads at zero lateral force
    N_lat: dict[str, sp.Expr]  # d N / d (total lateral force)
    rho_rates_nu: dict[str, sp.Expr]


def _free_of_phi(expr, phi) -> bool:
    return not expr.has(phi)


def body_frame(mech: Mechanics) -> BodyFrame:
    S = mech.S
    phi = S.phi
    c, s = sp.cos(phi), sp.sin(phi)
    nu = [sp.Symbol("v_lon", real=True), sp.Symbol("v_lat", real=True), S.qd[2], S.qd[3], S.qd[4]]
    T = sp.diag(sp.Matrix([[c, -s], [s, c]]), 1, 1, 1)
    T_dot = sp.diff(T, phi) * S.qd[2]
    v_of_nu = dict(zip(S.v, T * sp.Matrix(nu)))

    M5 = mech.M8[:5, :5]
    C5 = mech.C8[:5, :]
    assert mech.M8[5:, :].is_zero_matrix and mech.M8[:, 5:].is_zero_matrix, \
        "rho and zeta carry no kinetic energy of their own"
    assert all(sp.simplify(e) == 0 for e in mech.EL_lhs[5:]), "Lagrangian is free of rho, zeta"
    Mb = (T.T * M5 * T).applyfunc(simplify_trig)
    assert all(_free_of_phi(e, phi) for e in Mb), "body-frame mass matrix must be constant"
    cb = (T.T * (M5 * T_dot * sp.Matrix(nu) + C5.xreplace(v_of_nu))).applyfunc(simplify_trig)
    assert all(_free_of_phi(e, phi) for e in cb), "body-frame velocity terms must be free of phi"

    w = [mech.contact_velocity["right"][0], mech.contact_velocity["left"][0], mech.contact_velocity["right"][1]]
    w_nu = sp.Matrix([simplify_trig(e.xreplace(v_of_nu)) for e in w])
    Ab = w_nu.jacobian(nu)
    assert all(_free_of_phi(e, phi) for e in Ab) and (w_nu - Ab * sp.Matrix(nu)).is_zero_matrix

    Bb = (T.T * mech.B8[:5, :]).applyfunc(simplify_trig)
    lam = sp.Matrix([S.F_lo["right"], S.F_lo["left"], S.F_la["right"] + S.F_la["left"]])
    Qb = (T.T * mech.F8[:5, :]).applyfunc(simplify_trig)
    assert (Qb - Ab.T * lam).applyfunc(sp.expand).is_zero_matrix, \
        "generalized contact forces are A_b^T (F_LoR, F_LoL, F_LaR + F_LaL)"

    lat_total = sp.Symbol("F_La_total", real=True)
    N_const, N_lat = {}, {}
    for wheel in WHEELS:
        Nw = sp.expand(mech.normal_loads[wheel].xreplace({S.F_la["right"]: lat_total - S.F_la["left"]}))
        assert not Nw.has(S.F_la["left"]), "normal loads depend on the total lateral force only"
        N_lat[wheel] = sp.simplify(sp.diff(Nw, lat_total))
        N_const[wheel] = sp.simplify(Nw.subs(lat_total, 0))
        assert sp.expand(Nw - N_const[wheel] - N_lat[wheel] * lat_total) == 0

    rho_rates_nu = {k: simplify_trig(v.xreplace(v_of_nu)) for k, v in mech.rho_rates.items()}
    return BodyFrame(nu, T, T_dot, Mb, cb, Ab, Bb, N_const, N_lat, rho_rates_nu)


def _inverse_entries(prog: Program, Mb: sp.Matrix) -> sp.Matrix:
    """M_b^-1 as program steps, block by block (M_b is block diagonal): entries of
    M_b become parameter constants, then adjugate times one reciprocal determinant."""
    n = Mb.shape[0]
    M = Mb.applyfunc(lambda e: prog.const("Mb", e))
    blocks, seen = [], set()
    for i in range(n):
        if i in seen:
            continue
        stack, comp = [i], set()
        while stack:
            k = stack.pop()
            if k in comp:
                continue
            comp.add(k)
            stack += [j for j in range(n) if M[k, j] != 0 and j not in comp]
        seen |= comp
        blocks.append(sorted(comp))
    inv = sp.zeros(n, n)
    for blk in blocks:
        sub = M.extract(blk, blk)
        if len(blk) == 1:
            inv[blk[0], blk[0]] = prog.let(f"Minv{blk[0]}{blk[0]}", 1 / sub[0, 0])
            continue
        det_inv = prog.let(f"detinv{blk[0]}", 1 / sub.det(method="berkowitz"))
        adj = sub.adjugate()
        for a, i in enumerate(blk):
            for bb, j in enumerate(blk):
                if j < i:
                    inv[i, j] = inv[j, i]  # symmetric
                elif adj[a, bb] != 0:
                    inv[i, j] = prog.let(f"Minv{i}{j}", adj[a, bb] * det_inv)
    return inv


def _mode_inputs(S, traction: str, mode: str) -> dict:
    inputs = {"x": list(S.q) + list(S.v), "u": list(S.torques), "p": list(S.params)}
    if traction == "smooth":
        assert mode == "slip", "the smooth traction law is a variant of the slip mode"
        inputs["eps"] = [sp.Symbol("eps", positive=True)]
    return inputs


def _contact_model(prog: Program, mech: Mechanics, bf: BodyFrame, mode: str, traction: str) -> dict:
    """Steps shared by the explicit and implicit forms of a mode: body-frame
    velocities, contact slip velocities, Coulomb factors, load transfer, and the
    contact forces as Lambda = Lambda0 + P lambda (lambda: forces of sticking rows)."""
    S = mech.S
    stuck = MODES[mode]
    sliding = tuple(w for w in WHEELS if w not in stuck)
    phi = S.phi
    cphi, sphi = prog.let("cphi", sp.cos(phi)), prog.let("sphi", sp.sin(phi))
    xd, yd = S.v[0], S.v[1]
    v_lon = prog.let("v_lon", cphi * xd + sphi * yd)
    v_lat = prog.let("v_lat", -sphi * xd + cphi * yd)
    nu_val = {bf.nu[0]: v_lon, bf.nu[1]: v_lat}
    nu = sp.Matrix([v_lon, v_lat] + list(S.v[2:]))

    # Contact slip velocities w = A_b nu (contact-point velocity, body frame).
    w = [prog.let(f"w{k}", (bf.Ab[k, :] * nu)[0]) for k in range(3)]
    w_lon = {"right": w[0], "left": w[1]}
    w_lat = w[2]

    # Coulomb factors k_i = mu_i / |w_i| of the sliding contacts.  In a mixed mode the
    # rolling wheel holds the shared lateral slip at zero, so the sliding wheel slides
    # longitudinally only: its slip is w_lon alone (a 2-D law would add a lateral term
    # ~ mu N w_lat/|w| that the constraint force must cancel, losing ~1/|w| in accuracy).
    kfac, speed, mu_dir_lon, mu_dir_lat = {}, {}, {}, {}
    lateral_slides = not stuck
    for wheel in sliding:
        sfx, mu_i = WHEEL_SUFFIX[wheel], S.wheel("mu", wheel)
        sq = w_lon[wheel] ** 2 + (w_lat ** 2 if lateral_slides else 0)
        speed[wheel] = prog.let(f"s_{sfx}", SafeSqrt(sq) if traction == "coulomb"
                                else sp.sqrt(sq + prog.inputs["eps"][0] ** 2))
        if lateral_slides or traction != "coulomb":
            kfac[wheel] = prog.let(f"k_{sfx}", mu_i / speed[wheel])
            mu_dir_lon[wheel] = prog.let(f"mu_dir_lon_{sfx}", kfac[wheel] * w_lon[wheel])
            mu_dir_lat[wheel] = (prog.let(f"mu_dir_lat_{sfx}", kfac[wheel] * w_lat) if lateral_slides
                                 else sp.Integer(0))
        else:
            # 1-D Coulomb: mu sign(w_lon), whose derivative is exactly zero away from 0
            # (w/|w| would differentiate to 1/|w| - w^2/|w|^3, zero only up to rounding).
            mu_dir_lon[wheel] = prog.let(f"mu_dir_lon_{sfx}", mu_i * Sign(w_lon[wheel]))
            mu_dir_lat[wheel] = sp.Integer(0)
    coulomb_lat = w_lat if lateral_slides else sp.Integer(0)

    rows = sorted({ROW_LON[wh] for wh in stuck} | ({ROW_LAT} if stuck else set()))
    N0 = {wh: prog.const(f"N0_{WHEEL_SUFFIX[wh]}", bf.N_const[wh]) for wh in WHEELS}
    Nl = {wh: prog.const(f"Nl_{WHEEL_SUFFIX[wh]}", bf.N_lat[wh]) for wh in WHEELS}

    # Total lateral force: constraint part + Coulomb parts, which depend on it
    # through the load transfer N_i = N0_i + Nl_i * F_La (eq. 26, derived):
    # F_La = (lambda_lat - sum_i k_i w_lat N0_i) / (1 + sum_i k_i w_lat Nl_i).
    lat_den = 1 + sum((mu_dir_lat[wh] * Nl[wh] for wh in sliding), sp.Integer(0))
    lat_den_inv = prog.let("lat_den_inv", 1 / lat_den) if lat_den != 1 else sp.Integer(1)
    F_lat0 = -sum((mu_dir_lat[wh] * N0[wh] for wh in sliding), sp.Integer(0)) * lat_den_inv
    F_lat0 = prog.let("F_lat0", F_lat0) if F_lat0 != 0 else sp.Integer(0)
    Lam0, P = [None, None, F_lat0], sp.zeros(3, len(rows))
    col = {k: i for i, k in enumerate(rows)}
    if ROW_LAT in col:
        P[ROW_LAT, col[ROW_LAT]] = lat_den_inv
    for wh in WHEELS:
        k = ROW_LON[wh]
        if wh in stuck:
            Lam0[k] = sp.Integer(0)
            P[k, col[k]] = 1
        else:
            N_at0 = prog.let(f"N_{WHEEL_SUFFIX[wh]}0", N0[wh] + Nl[wh] * F_lat0)
            Lam0[k] = prog.let(f"F_lo{WHEEL_SUFFIX[wh]}0", -mu_dir_lon[wh] * N_at0)
            if ROW_LAT in col:
                P[k, col[ROW_LAT]] = prog.let(f"P{k}", -mu_dir_lon[wh] * Nl[wh] * lat_den_inv)
    return dict(stuck=stuck, sliding=sliding, cphi=cphi, sphi=sphi, nu_val=nu_val, w=w, w_lon=w_lon,
                w_lat=w_lat, coulomb_lat=coulomb_lat, kfac=kfac, mu_dir_lon=mu_dir_lon,
                mu_dir_lat=mu_dir_lat, speed=speed, rows=rows, N0=N0, Nl=Nl,
                Lam0=sp.Matrix(Lam0), P=P)


def mode_program(mech: Mechanics, bf: BodyFrame, mode: str, traction: str = "coulomb") -> Program:
    """Explicit dynamics xdot = f(x, u, p) of one mode, with its forces as outputs.

    traction: "coulomb" (the paper's law, eq. 25) or "smooth" (regularized
    Coulomb w/sqrt(|w|^2 + eps^2), a separate named model for optimal control).
    """
    S = mech.S
    name = mode if traction == "coulomb" else f"{mode}_{traction}"
    prog = Program(name, MODE_DOC[mode] + ("" if traction == "coulomb" else
                                           " -- smooth traction w/sqrt(|w|^2+eps^2)"),
                   _mode_inputs(S, traction, mode))
    cm = _contact_model(prog, mech, bf, mode, traction)
    stuck, sliding, rows = cm["stuck"], cm["sliding"], cm["rows"]
    cphi, sphi, nu_val = cm["cphi"], cm["sphi"], cm["nu_val"]
    w, w_lon, speed = cm["w"], cm["w_lon"], cm["speed"]
    coulomb_lat, mu_dir_lat = cm["coulomb_lat"], cm["mu_dir_lat"]
    N0, Nl, Lam0, P = cm["N0"], cm["Nl"], cm["Lam0"], cm["P"]
    phi = S.phi

    # Body-frame dynamics M_b nu_dot = B T - c_b + A_b^T Lambda.
    Minv = _inverse_entries(prog, bf.Mb)
    nu_sym = list(bf.nu)
    cb = [prog.let(f"cb{k}", prog.collect_consts("cb", e, nu_sym).xreplace(nu_val)) if e != 0 else 0
          for k, e in enumerate(bf.cb)]
    Q0 = bf.Bb * sp.Matrix(S.torques) - sp.Matrix(cb) + bf.Ab.T * Lam0
    Q0 = sp.Matrix([prog.let(f"Q0_{k}", e) if not e.is_Atom else e for k, e in enumerate(Q0)])
    if rows:
        # Sticking rows: A_S nu_dot = 0 (A_b is constant in the body frame), i.e.
        # (A_S M_b^-1 A_b^T P) lambda = -A_S M_b^-1 Q0: an at most 3x3 Schur complement.
        QP = bf.Ab.T * P
        AS = bf.Ab.extract(rows, list(range(5)))
        E = (AS * Minv * QP).applyfunc(lambda e: prog.let("E", e) if not sp.sympify(e).is_Atom else e)
        e0 = (AS * Minv * Q0).applyfunc(lambda e: prog.let("e0", e) if not sp.sympify(e).is_Atom else e)
        lam_sol = solve_small(prog, "lam", E, -e0)
        prog.output("constraint_force", list(lam_sol), [CONTACT_ROWS[k] for k in rows],
                    "constraint forces (multipliers) of the sticking rows [N]: "
                    + ", ".join(CONTACT_ROWS[k] for k in rows))
        Lam = Lam0 + P * lam_sol
        Q = Q0 + QP * lam_sol
        Q = sp.Matrix([prog.let(f"Q{k}", e) if not sp.sympify(e).is_Atom else e for k, e in enumerate(Q)])
    else:
        Lam, Q = Lam0, Q0
    nu_dot = [prog.let(f"nudot{k}", e) for k, e in enumerate(Minv * Q)]

    # Back to the world frame: v_dot = T nu_dot + T_dot nu.
    # T_dot nu = phidot (dT/dphi T^T) v, and dT/dphi T^T is the constant rotation generator.
    generator = (sp.diff(bf.T, phi) * bf.T.T).applyfunc(sp.trigsimp)
    assert all(not e.has(phi) for e in generator)
    v_dot = bf.T * sp.Matrix(nu_dot) + S.v[2] * generator * sp.Matrix(S.v)
    v_dot = v_dot.xreplace({sp.cos(phi): cphi, sp.sin(phi): sphi})
    rates = [prog.let(k, bf.rho_rates_nu[k].xreplace(nu_val)) for k in ("rho_r", "rho_l", "zeta")]
    xdot = list(S.v) + rates + list(v_dot)
    prog.output("xdot", xdot, labels=[f"d({n})/dt" for n in
                                      ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta",
                                       "xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")],
                doc="state derivative")

    # --- Forces, loads and switching quantities --------------------------------
    Lam = Lam.applyfunc(lambda e: prog.let("Lambda", e) if not e.is_Atom else e)
    F_lat = Lam[ROW_LAT]
    Nval = {wh: prog.let(f"N_{WHEEL_SUFFIX[wh]}", N0[wh] + Nl[wh] * F_lat) for wh in WHEELS}
    F_lo = {wh: Lam[ROW_LON[wh]] for wh in WHEELS}
    # Lateral force of each wheel.  A sliding wheel carries its Coulomb part; a
    # sticking wheel carries the rest.  With both wheels sticking the rigid model
    # fixes only the sum: it is shared in proportion to the lateral friction
    # capacity left after the longitudinal force, a_i = sqrt((mu_i N_i)^2 - F_Lo_i^2),
    # a split that keeps both wheels inside their friction cones whenever any split can.
    limit = {wh: prog.let(f"limit_{WHEEL_SUFFIX[wh]}", S.wheel("mu", wh) * Nval[wh]) for wh in WHEELS}
    F_la = {}
    for wh in sliding:
        F_la[wh] = prog.let(f"F_la_{WHEEL_SUFFIX[wh]}", -mu_dir_lat[wh] * Nval[wh])
    if len(stuck) == 1:
        F_la[stuck[0]] = prog.let(f"F_la_{WHEEL_SUFFIX[stuck[0]]}", F_lat - F_la[sliding[0]])
    elif len(stuck) == 2:
        cap = {wh: prog.let(f"cap_{WHEEL_SUFFIX[wh]}",
                            sp.sqrt(sp.Max(limit[wh] ** 2 - F_lo[wh] ** 2, 0))) for wh in WHEELS}
        cap_sum = prog.let("cap_sum", cap["right"] + cap["left"])
        # (both capacities used up: cap_sum = 0, the split is then half and half)
        none_left = IsZero(cap_sum)
        share_r = prog.let("share_r", (cap["right"] + none_left / 2) / (cap_sum + none_left))
        F_la["right"] = prog.let("F_la_r", F_lat * share_r)
        F_la["left"] = prog.let("F_la_l", F_lat - F_la["right"])
    demand = {wh: prog.let(f"demand_{WHEEL_SUFFIX[wh]}", sp.sqrt(F_lo[wh] ** 2 + F_la[wh] ** 2)) for wh in WHEELS}
    demand_veh = prog.let("demand_vehicle", sp.sqrt((F_lo["right"] + F_lo["left"]) ** 2 + F_lat ** 2))
    limit_veh = prog.let("limit_vehicle", limit["right"] + limit["left"])

    slip_vel = [-w[0], -w[1], w[2]]  # delta_r_dot, delta_l_dot, zeta_dot (eqs. 19-21)
    prog.output("slip_velocity", slip_vel, ["delta_r_dot", "delta_l_dot", "zeta_dot"],
                "slip velocities (eqs. 19-21): delta_dot = r theta_dot - rho_dot, zeta_dot lateral")
    prog.output("normal_load", [Nval["right"], Nval["left"]], ["N_r", "N_l"],
                "normal loads from vertical force and roll-moment balance")
    prog.output("traction", [F_lo["right"], F_la["right"], F_lo["left"], F_la["left"]],
                ["F_LoR", "F_LaR", "F_LoL", "F_LaL"], "ground forces on the wheels, body frame")
    prog.output("contact_force", list(Lam), ["F_LoR", "F_LoL", "F_La"],
                "(F_LoR, F_LoL, F_LaR + F_LaL): the forces that enter the dynamics")
    prog.output("friction", [demand["right"], limit["right"], demand["left"], limit["left"], demand_veh, limit_veh],
                ["demand_r", "limit_r", "demand_l", "limit_l", "demand_vehicle", "limit_vehicle"],
                "friction demand |F| against its limit mu N, per wheel and whole vehicle")

    guards, glabels = [], []
    if len(stuck) == 2:
        # No-slip is consistent iff some split of F_La keeps both wheels in their cones:
        # |F_LoR| <= mu_r N_r, |F_LoL| <= mu_l N_l, |F_La| <= a_r + a_l.
        guards += [limit["right"] - sp.Abs(F_lo["right"]), limit["left"] - sp.Abs(F_lo["left"]),
                   cap_sum - sp.Abs(F_lat), limit_veh - demand_veh]
        glabels += ["margin_lon_r", "margin_lon_l", "margin_lateral", "margin_vehicle"]
    elif len(stuck) == 1:
        wh = stuck[0]
        guards += [limit[wh] - demand[wh]]
        glabels += [f"margin_{WHEEL_SUFFIX[wh]}"]
    for wh in sliding:
        guards.append(speed[wh] if traction == "coulomb" else sp.sqrt(w_lon[wh] ** 2 + coulomb_lat ** 2))
        glabels.append(f"speed_{WHEEL_SUFFIX[wh]}")
    guards += [Nval["right"], Nval["left"]]
    glabels += ["N_r", "N_l"]
    prog.output("guard", guards, glabels,
                "switching functions, positive while the mode is valid: friction margins [N], "
                "slip speeds [m/s] (compared with the stick threshold by the runtime), normal loads [N]")

    # Power: torques T_i thetadot_i; friction Lambda . w (<= 0 when sliding).
    p_torque = S.torques[0] * S.v[3] + S.torques[1] * S.v[4]
    p_friction = Lam[0] * w[0] + Lam[1] * w[1] + Lam[2] * w[2]
    prog.output("power", [p_torque, p_friction], ["P_torque", "P_friction"],
                "power of the motor torques and of the ground forces [W]")
    return prog


def energy_program(mech: Mechanics) -> Program:
    S = mech.S
    prog = Program("energy", "kinetic energy of the whole robot",
                   {"x": list(S.q) + list(S.v), "p": list(S.params)})
    prog.output("kinetic_energy", [mech.T], ["T"], "kinetic energy [J]")
    return prog


def kinematics_program(mech: Mechanics, bf: BodyFrame) -> Program:
    """Configuration-dependent matrices the runtime needs at switches:
    the mass matrix over v and the contact Jacobian w = A(q) v."""
    S = mech.S
    prog = Program("kinematics", "mass matrix M(q) and contact Jacobian A(q) over v",
                   {"x": list(S.q) + list(S.v), "p": list(S.params)})
    A = (bf.Ab * bf.T.T).applyfunc(simplify_trig)
    prog.output("mass_matrix", mech.M8[:5, :5], [f"M[{i},{j}]" for i in range(5) for j in range(5)],
                "M(q) over v, 5x5")
    prog.output("contact_jacobian", A, [f"A[{i},{j}]" for i in range(3) for j in range(5)],
                "contact slip velocities w = A(q) v, 3x5; rows: " + ", ".join(CONTACT_ROWS))
    return prog


def implicit_program(mech: Mechanics, bf: BodyFrame, mode: str, traction: str = "coulomb") -> Program:
    """Implicit (DAE) form of a mode: residual(xdot, x, u, z, p) = 0.

    Rows: the 8 kinematic rows qdot - (v, rho/zeta rates); the 5 Euler-Lagrange
    rows M(q) vdot + C(q, v) - B T - F(q, Lambda) in the world frame (built from
    the derived M, C and virtual-power F, not from the body-frame solve); and, for
    every sticking row, its acceleration constraint A_S(q) vdot + Adot_S v = 0.
    z are the constraint forces of the sticking rows (algebraic variables)."""
    S = mech.S
    name = (mode if traction == "coulomb" else f"{mode}_{traction}") + "_implicit"
    inputs = _mode_inputs(S, traction, mode)
    xdot = [sp.Symbol(f"xdot_{k}", real=True) for k in range(13)]
    rows = sorted({ROW_LON[wh] for wh in MODES[mode]} | ({ROW_LAT} if MODES[mode] else set()))
    z = [sp.Symbol(f"z_{k}", real=True) for k in rows]
    ordered = {"xdot": xdot, "x": inputs["x"], "u": inputs["u"]}
    if z:
        ordered["z"] = z
    ordered["p"] = inputs["p"]
    if "eps" in inputs:
        ordered["eps"] = inputs["eps"]
    prog = Program(name, "implicit residual of mode " + mode, ordered)
    cm = _contact_model(prog, mech, bf, mode, traction)
    Lam = cm["Lam0"] + cm["P"] * sp.Matrix(z) if z else cm["Lam0"]
    Lam = Lam.applyfunc(lambda e: prog.let("Lambda", e) if not sp.sympify(e).is_Atom else e)
    forces = {S.F_lo["right"]: Lam[ROW_LON["right"]], S.F_lo["left"]: Lam[ROW_LON["left"]],
              S.F_la["right"]: Lam[ROW_LAT], S.F_la["left"]: 0}
    accel = sp.Matrix(xdot[8:13])
    qdd_sub = dict(zip(S.qdd[:5], xdot[8:13]))
    dyn = (mech.EL_lhs[:5, :].xreplace(qdd_sub) - mech.Q8[:5, :].xreplace(forces))
    kin = [xdot[k] - S.v[k] for k in range(5)]
    kin += [xdot[5 + k] - mech.rho_rates[key] for k, key in enumerate(("rho_r", "rho_l", "zeta"))]
    contact = sp.Matrix([mech.contact_velocity["right"][0], mech.contact_velocity["left"][0],
                         mech.contact_velocity["right"][1]])
    A = contact.jacobian(S.v)
    Adot_v = contact.jacobian(S.q) * sp.Matrix(S.qd)
    cons = [sp.expand((A[k, :] * accel)[0] + Adot_v[k]) for k in rows]
    residual = kin + list(dyn) + cons
    labels = [f"kinematics {n}" for n in ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta")]
    labels += [f"Euler-Lagrange {n}" for n in ("x_c", "y_c", "phi", "theta_r", "theta_l")]
    labels += [f"constraint {CONTACT_ROWS[k]}" for k in rows]
    prog.output("residual", residual, labels, "implicit residual, zero on solutions")
    return prog


def velocity_reset_program(mech: Mechanics, bf: BodyFrame) -> Program:
    """Impulsive velocity reset at a mode switch, in the mass metric.

    Contact rows k with select[k] = 1 get the slip velocity s_k = slip_target[k] by a
    contact impulse A_k^T lambda_k; the other rows get no impulse.  s = (delta_r_dot,
    delta_l_dot, zeta_dot) as in eqs. 19-21, i.e. s = (-w_0, -w_1, w_2) in terms of
    the contact-point velocities w = A_b nu.  With all targets
    zero this is the mass-metric projection onto the rolling constraints, which never
    increases the kinetic energy.  In the body frame M_b and A_b are constant:
        nu+ = nu + M_b^-1 A_b^T lambda,  (D G D + I - D) lambda = D (w_target - A_b nu),
    with w_target = (-s_0, -s_1, s_2),
    G = A_b M_b^-1 A_b^T, D = diag(select).  (The paper does not say how velocities
    are made consistent on entering the no-slip model.)"""
    S = mech.S
    sel = [sp.Symbol(f"select_{k}", real=True) for k in range(3)]
    st = [sp.Symbol(f"slip_target_{k}", real=True) for k in range(3)]
    wt = [-st[0], -st[1], st[2]]
    prog = Program("velocity_reset", "mass-metric velocity reset of selected contact rows",
                   {"x": list(S.q) + list(S.v), "select": sel, "slip_target": st, "p": list(S.params)})
    cphi, sphi = prog.let("cphi", sp.cos(S.phi)), prog.let("sphi", sp.sin(S.phi))
    v = S.v
    nu = [prog.let("v_lon", cphi * v[0] + sphi * v[1]), prog.let("v_lat", -sphi * v[0] + cphi * v[1]),
          v[2], v[3], v[4]]
    Minv = _inverse_entries(prog, bf.Mb)
    Ab = bf.Ab.applyfunc(lambda e: prog.const("Ab", e))
    W = (Minv * Ab.T).applyfunc(lambda e: prog.let("W", e) if not sp.sympify(e).is_Atom else e)
    G = (Ab * W).applyfunc(lambda e: prog.let("G", e) if not sp.sympify(e).is_Atom else e)
    w = [prog.let(f"w{k}", (Ab[k, :] * sp.Matrix(nu))[0]) for k in range(3)]
    D = sp.diag(*sel)
    K = D * G * D + sp.eye(3) - D
    K = K.applyfunc(lambda e: prog.let("K", e) if not sp.sympify(e).is_Atom else e)
    rhs = sp.Matrix([prog.let(f"r{k}", sel[k] * (wt[k] - w[k])) for k in range(3)])
    lam = solve_small(prog, "lam", K, rhs)
    dnu = W * lam
    nu_new = [prog.let(f"nu_new{k}", nu[k] + dnu[k]) for k in range(5)]
    v_new = [cphi * nu_new[0] - sphi * nu_new[1], sphi * nu_new[0] + cphi * nu_new[1], *nu_new[2:]]
    prog.output("x_new", list(S.q) + v_new,
                [f"{n}+" for n in ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta",
                                   "xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")],
                "state after the reset (configuration unchanged)")
    prog.output("impulse", list(lam), list(CONTACT_ROWS), "contact impulses of the selected rows [N s]")
    return prog
