"""The explicit dynamics xdot = f(x, u, p) of every contact mode, and its implicit form.

In body-frame velocities the dynamics read  M_b nu_dot = f + A_b^T Lambda  with
f = B_b u - c_b(nu) + g_b(phi) (mechanics.body_frame).  The row forces Lambda are:

* for a held row (a rolling contact), its constraint force, an unknown lambda;
* for a free row, the Coulomb force of the sliding wheels (or a castor's rolling
  resistance), which is -(direction) times a normal load;

and the normal loads are N = W beta, beta the right-hand side of the load balance,
beta = b0 + R Lambda + G nu_dot (mechanics.loads), which is linear in the unknowns too.
So Lambda = P lambda + D W beta (D: the sliding directions), and with
nu_dot = M_b^-1 (f + A_b^T Lambda) everything is one small linear system in (beta,
lambda): its size is the number of balance equations (2 or 3) plus the number of held
rows, solved by elimination over the symbolic entries with structural zeros skipped
(program.solve_small), beta first.  For the paper's robot the beta block is trivial
(the vertical balance does not couple) and what remains is the at most 3 x 3 Schur
complement of the held rows -- no 5 x 5 (or larger) symbolic inverse is ever formed.

The implicit form (residual = 0) is built from the derived world-frame M, C, B, F
directly, not from this solve: the tests check that the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from wmrgen.base.friction import Contact, Sliding

from ..friction import law_force
from ..mechanics import Mechanics
from ..program import IsZero, Program, solve_small
from .modes import Mode


def mode_inputs(mech: Mechanics, traction: str) -> dict:
    S = mech.S
    inputs = {"x": S.x, "u": list(S.inputs), "p": list(S.params)}
    if traction == "smooth":
        inputs["eps"] = [sp.Symbol("eps", positive=True)]
    return inputs


def inverse_entries(prog: Program, Mb: sp.Matrix) -> sp.Matrix:
    """M_b^-1 as program steps, block by block (M_b is block diagonal): entries of M_b
    become parameter constants, then adjugate times one reciprocal determinant."""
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


def wheel_law(prog: Program, mech: Mechanics, name: str, w_lon, w_lat, traction: str,
              tag: str | None = None) -> Sliding:
    """The friction law of one sliding wheel (the model file's law, wmrgen/base/friction/;
    traction "smooth" swaps it for the regularized Coulomb law with the input eps), from its
    contact velocity: w_lat None when the wheel's axle holds its lateral row (the wheel
    slides longitudinally only)."""
    S = mech.S
    wheel = next(wh for wh in S.spec.wheels if wh.name == name)
    fr = wheel.friction
    mu = S.expr(fr.kinetic)  # a sliding contact feels the kinetic coefficient (mu_k; = mu with one mu)
    tag = name if tag is None else tag
    if traction == "smooth":  # the optimal-control variant: regularized Coulomb, eps an input
        return law_force(prog, "smooth", Contact(tag, mu, w_lon, w_lat, {"eps": prog.inputs["eps"][0]}))
    shape = {key: S.expr(q) for key, q in fr.fields}
    return law_force(prog, fr.law, Contact(tag, mu, w_lon, w_lat, shape, S.expr(wheel.radius) * S.theta(name)[1]))


def castor_laws(prog: Program, mech: Mechanics, w: list, row_index: dict) -> dict[str, Sliding]:
    """The rolling resistance of every loaded castor: the regularized law (model file:
    resistance_speed its eps), so that a castor at rest has no direction."""
    S = mech.S
    return {c.name: law_force(prog, "smooth", Contact(c.name, S.expr(c.rolling_resistance), w[row_index[f"x_{c.name}"]],
                                                      w[row_index[f"y_{c.name}"]], {"eps": S.expr(c.resistance_speed)}))
            for c in S.spec.loaded_castors}


def _let(prog: Program, name: str):
    return lambda e: prog.let(name, e) if not sp.sympify(e).is_Atom else sp.sympify(e)


@dataclass
class ContactModel:
    """The steps both forms of a mode share."""

    mode: Mode
    cphi: sp.Expr
    sphi: sp.Expr
    nu_val: dict  # body-frame velocity symbol -> its value in the state
    w: list  # row velocities (contact velocities), in the order of mech.bf.rows
    held: list[int]  # rows held (rolling)
    sliding: dict[str, Sliding]  # wheel -> its Coulomb law
    castors: dict[str, Sliding]  # castor -> its rolling resistance
    D: sp.Matrix  # rows x contacts: Lambda_free = D N
    P: sp.Matrix  # rows x held: Lambda_held = P lambda
    W: sp.Matrix  # contacts x balance: N = W beta


def contact_model(prog: Program, mech: Mechanics, mode: Mode, traction: str) -> ContactModel:
    S, bf = mech.S, mech.bf
    spec = S.spec
    phi = S.phi
    cphi, sphi = prog.let("cphi", sp.cos(phi)), prog.let("sphi", sp.sin(phi))
    xd, yd = S.v[0], S.v[1]
    v_lon = prog.let("v_lon", cphi * xd + sphi * yd)
    v_lat = prog.let("v_lat", -sphi * xd + cphi * yd)
    nu_val = {bf.nu[0]: v_lon, bf.nu[1]: v_lat}
    nu = sp.Matrix([v_lon, v_lat] + list(S.v[2:]))
    w = [prog.let(f"w{k}", (bf.Ab[k, :] * nu)[0]) for k in range(len(bf.rows))]
    row_index = {r.name: k for k, r in enumerate(bf.rows)}
    axle_of = {wh.name: wh.axle for wh in spec.wheels}

    sliding = {}
    for name in mode.sliding:
        lat = w[row_index[f"lat_{axle_of[name]}"]] if mode.slides_laterally(axle_of[name]) else None
        sliding[name] = wheel_law(prog, mech, name, w[row_index[f"lon_{name}"]], lat, traction)
    castors = castor_laws(prog, mech, w, row_index)
    held = sorted([row_index[f"lon_{n}"] for n in mode.rolling] + [row_index[f"lat_{a}"] for a in mode.held_axles])
    contacts = mech.loads.contacts
    D = sp.zeros(len(bf.rows), len(contacts))
    for name, sl in sliding.items():
        j = contacts.index(name)
        D[row_index[f"lon_{name}"], j] = -sl.dir_lon
        if sl.dir_lat != 0:
            D[row_index[f"lat_{axle_of[name]}"], j] = -sl.dir_lat
    for name, sl in castors.items():
        j = contacts.index(name)
        D[row_index[f"x_{name}"], j] = -sl.dir_lon
        D[row_index[f"y_{name}"], j] = -sl.dir_lat
    P = sp.zeros(len(bf.rows), len(held))
    for col, k in enumerate(held):
        P[k, col] = 1
    W = mech.loads.W.applyfunc(lambda e: prog.const("W", e))
    return ContactModel(mode, cphi, sphi, nu_val, w, held, sliding, castors, D, P, W)


def body_forces(prog: Program, mech: Mechanics, cm: ContactModel) -> sp.Matrix:
    """f = B_b u - c_b(nu) + g_b(phi): the body-frame generalized forces without the ground's."""
    S, bf = mech.S, mech.bf
    nu_sym = list(bf.nu)
    cb = [prog.let(f"cb{k}", prog.collect_consts("cb", e, nu_sym).xreplace(cm.nu_val)) if e != 0 else 0
          for k, e in enumerate(bf.cb)]
    trig = {sp.cos(S.phi): cm.cphi, sp.sin(S.phi): cm.sphi}
    gb = [sp.expand(sp.expand_trig(e)).xreplace(trig) for e in bf.gb]
    # the wheel torques: the inputs, or a motor's torque in its voltage and the wheel speed
    torques = sp.Matrix([S.drive_torque[t] for t in S.torques])
    f = bf.Bb * torques - sp.Matrix(cb) + sp.Matrix(gb) if S.torques else -sp.Matrix(cb) + sp.Matrix(gb)
    return f.applyfunc(_let(prog, "f"))


def torque_power(mech: Mechanics) -> sp.Expr:
    """The power of the wheel torques, sum T_i thetadot_i (a motor's: its torque at the wheel)."""
    S = mech.S
    p_torque = sum((S.torque[wh.name] * S.theta(wh.name)[1] for wh in S.spec.wheels), sp.Integer(0))
    return p_torque.xreplace(S.drive_torque)


def balance_rhs(mech: Mechanics, cm: ContactModel) -> sp.Matrix:
    """b0(nu, phi) of the load balance b = b0 + R_lam Lambda + G_nu nu_dot (mechanics/body_frame.py)."""
    trig = {sp.cos(mech.S.phi): cm.cphi, sp.sin(mech.S.phi): cm.sphi}
    return mech.bf.b0.xreplace(cm.nu_val).applyfunc(lambda e: sp.expand(sp.expand_trig(e)).xreplace(trig))


def _body_terms(prog: Program, mech: Mechanics, cm: ContactModel, Minv: sp.Matrix):
    """f = B_b u - c_b + g_b, and the balance pieces b0 + G M^-1 f and R + G M^-1 A^T."""
    S, bf = mech.S, mech.bf
    f = body_forces(prog, mech, cm)
    b0 = balance_rhs(mech, cm)
    R = bf.R_lam.applyfunc(lambda e: prog.const("R", e))
    if not bf.G_nu.is_zero_matrix:
        G = bf.G_nu.applyfunc(lambda e: prog.const("G", e))
        GM = (G * Minv).applyfunc(_let(prog, "GM"))
        b0 = b0 + GM * f
        R = R + (GM * bf.Ab.T).applyfunc(lambda e: prog.const("R", e) if not e.free_symbols - set(S.params) else e)
    b0 = b0.applyfunc(_let(prog, "b0"))
    return f, b0, R


def _solve(prog: Program, mech: Mechanics, cm: ContactModel, Minv: sp.Matrix, f, b0, R):
    """(beta, lambda, Lambda) of one mode."""
    bf = mech.bf
    n_eq, n_s = len(mech.loads.rows), len(cm.held)
    DW = (cm.D * cm.W).applyfunc(_let(prog, "DW"))
    E11 = sp.eye(n_eq) - R * DW
    E12 = -R * cm.P
    AS = bf.Ab.extract(cm.held, list(range(bf.Ab.shape[1])))
    G_s = AS * Minv * bf.Ab.T if n_s else sp.zeros(0, len(bf.rows))
    E21 = G_s * DW if n_s else sp.zeros(0, n_eq)
    E22 = G_s * cm.P if n_s else sp.zeros(0, 0)
    rhs2 = -(AS * Minv * f) if n_s else sp.zeros(0, 1)
    E = sp.Matrix.vstack(sp.Matrix.hstack(E11, E12), sp.Matrix.hstack(E21, E22)) if n_s else E11
    E = E.applyfunc(lambda e: sp.expand(e) if sp.sympify(e).is_Atom else e).applyfunc(_let(prog, "E"))
    rhs = sp.Matrix.vstack(b0, rhs2).applyfunc(_let(prog, "e0"))
    sol = solve_small(prog, "lam", E, rhs)
    beta, lam = sol[:n_eq, :], sol[n_eq:, :]
    Lam = (cm.P * lam + DW * beta) if n_s else DW * beta
    return beta, lam, Lam


def row_labels(mech: Mechanics) -> list[str]:
    """Labels of the row forces: F_Lo<W> per wheel, F_La (one axle) or F_La_<axle>, and
    F_x<c>, F_y<c> per loaded castor."""
    spec = mech.S.spec
    out = []
    for r in mech.bf.rows:
        if r.kind == "lon":
            out.append(f"F_Lo{r.owner.upper()}")
        elif r.kind == "lat":
            out.append("F_La" if len(spec.axles) == 1 else f"F_La_{r.owner}")
        else:
            out.append(f"F_{r.kind[-1]}{r.owner}")
    return out


def slip_labels(mech: Mechanics) -> list[str]:
    spec = mech.S.spec
    return [f"delta_{w.name}_dot" for w in spec.wheels] + [f"{spec.lateral_label(a.name)}_dot" for a in spec.axles]


def mode_program(mech: Mechanics, mode: Mode, traction: str = "coulomb") -> Program:
    """Explicit dynamics xdot = f(x, u, p) of one mode, with its forces as outputs.

    traction: "coulomb" (the paper's law, eq. 25) or "smooth" (regularized Coulomb
    w/sqrt(|w|^2 + eps^2), a separate named model for optimal control)."""
    S, bf = mech.S, mech.bf
    spec = S.spec
    name = mode.name if traction == "coulomb" else f"{mode.name}_{traction}"
    prog = Program(name, mode.doc + ("" if traction == "coulomb" else " -- smooth traction w/sqrt(|w|^2+eps^2)"),
                   mode_inputs(mech, traction))
    cm = contact_model(prog, mech, mode, traction)
    Minv = inverse_entries(prog, bf.Mb)
    f, b0, R = _body_terms(prog, mech, cm, Minv)
    beta, lam, Lam = _solve(prog, mech, cm, Minv, f, b0, R)
    row_names = [r.name for r in bf.rows]
    if cm.held:
        prog.output("constraint_force", list(lam), [row_names[k] for k in cm.held],
                    "constraint forces (multipliers) of the held contact rows [N]: "
                    + ", ".join(row_names[k] for k in cm.held))
    Lam = Lam.applyfunc(_let(prog, "Lambda"))
    Q = (f + bf.Ab.T * Lam).applyfunc(_let(prog, "Q"))
    nu_dot = [prog.let(f"nudot{k}", e) for k, e in enumerate(Minv * Q)]

    # Back to the world frame: v_dot = T nu_dot + T_dot nu, and T_dot nu = phidot (dT/dphi T^T) v
    # with dT/dphi T^T the constant rotation generator.
    phi = S.phi
    generator = (sp.diff(bf.T, phi) * bf.T.T).applyfunc(sp.trigsimp)
    assert all(not e.has(phi) for e in generator)
    v_dot = bf.T * sp.Matrix(nu_dot) + S.v[2] * generator * sp.Matrix(S.v)
    v_dot = v_dot.xreplace({sp.cos(phi): cm.cphi, sp.sin(phi): cm.sphi})
    rate_keys = [f"rho_{w.name}" for w in spec.wheels] + [spec.lateral_label(a.name) for a in spec.axles]
    rates = [prog.let(k, bf.rates_nu[k].xreplace(cm.nu_val)) for k in rate_keys]
    # the currents of motors with an inductance: L di/dt = V - R i - k_e n thetadot
    xdot = list(S.v) + rates + list(v_dot) + [S.current_rate[i] for i in S.currents]
    prog.output("xdot", xdot, labels=[f"d({n})/dt" for n in spec.state_labels], doc="state derivative")

    # --- loads, ground forces, friction use, switching functions ---------------------------
    contacts = mech.loads.contacts
    Nvec = (cm.W * beta).applyfunc(_let(prog, "N"))
    N = dict(zip(contacts, Nvec))
    ct = contact_terms(prog, mech, cm, N, Lam)
    row_index = {r: k for k, r in enumerate(row_names)}

    slip_vel = [-cm.w[row_index[f"lon_{wh.name}"]] for wh in spec.wheels] + \
               [cm.w[row_index[f"lat_{a.name}"]] for a in spec.axles]
    prog.output("slip_velocity", slip_vel, slip_labels(mech),
                "slip velocities (eqs. 19-21): delta_dot = r theta_dot - rho_dot, zeta_dot lateral")
    prog.output("normal_load", [N[j] for j in contacts], [f"N_{j}" for j in contacts],
                "normal loads from the balance of vertical force, roll and pitch moments (mechanics/loads.py)")
    prog.output("traction", ct.traction, ct.traction_labels, "ground forces on the wheels (and castors), body frame")
    prog.output("contact_force", list(Lam), row_labels(mech), "the row forces Lambda that enter the dynamics")
    fric, fric_labels = [], []
    for wh in spec.wheels:
        fric += [ct.demand[wh.name], ct.limit[wh.name]]
        fric_labels += [f"demand_{wh.name}", f"limit_{wh.name}"]
    prog.output("friction", fric + [ct.demand_veh, ct.limit_veh], fric_labels + ["demand_vehicle", "limit_vehicle"],
                "friction demand |F| against its limit mu N, per wheel and whole vehicle")
    guard_outputs(prog, ct)
    # Power: torques T_i thetadot_i; ground forces Lambda . w (<= 0 when sliding).
    p_torque = torque_power(mech)
    p_friction = sum((Lam[k] * cm.w[k] for k in range(len(bf.rows))), sp.Integer(0))
    prog.output("power", [p_torque, p_friction], ["P_torque", "P_friction"],
                "power of the motor torques and of the ground forces [W]")
    return prog


@dataclass
class Guard:
    label: str
    value: sp.Expr
    role: str  # "stick_margin" (a rolling contact's friction margin), "slip_speed", "load", "report"
    contact: str  # the wheel, axle or load-carrying contact it belongs to
    scale: sp.Expr | None  # the force it is measured against (None: the weight; 1 for speeds)


@dataclass
class ContactTerms:
    """What a mode's loads N and row forces Lambda give at a state: the wheels' ground
    forces, their friction demand and limit, and the switching functions."""

    F_lo: dict  # wheel -> longitudinal ground force
    F_la: dict  # wheel -> lateral ground force
    limit: dict  # wheel -> mu_s N
    demand: dict  # wheel -> |F|
    demand_veh: sp.Expr
    limit_veh: sp.Expr
    traction: list  # F_Lo, F_La per wheel, then F_x, F_y per loaded castor
    traction_labels: list[str]
    guards: list[Guard]
    weight: sp.Expr  # the robot's weight (the scale of a load guard)


def contact_terms(prog: Program, mech: Mechanics, cm: ContactModel, N: dict, Lam: sp.Matrix) -> ContactTerms:
    """The ground forces, friction use and switching functions of mode cm.mode from its
    normal loads N (contact -> load) and row forces Lambda (in the order of mech.bf.rows):
    the one construction behind a mode's closed form (mode_program, N and Lambda solved in
    it) and its crossing_post_program (N and Lambda its inputs)."""
    S, spec, mode = mech.S, mech.S.spec, cm.mode
    row_index = {r.name: k for k, r in enumerate(mech.bf.rows)}
    F_lo, F_la = {}, {}
    # the limit a rolling contact's demand is held against: the static coefficient (mu_s)
    limit = {wh.name: prog.let(f"limit_{wh.name}", S.expr(wh.friction.mu) * N[wh.name]) for wh in spec.wheels}
    caps = {}
    for wh in spec.wheels:
        F_lo[wh.name] = Lam[row_index[f"lon_{wh.name}"]]
    # a sliding wheel's lateral force is its friction law's, not its axle row's (two sliding
    # wheels on one axle share that row)
    for name, sl in cm.sliding.items():
        F_la[name] = prog.let(f"F_la_{name}", -sl.dir_lat * N[name]) if sl.dir_lat != 0 else sp.Integer(0)
    for a in spec.axles:
        rolling = [wh.name for wh in spec.wheels if wh.axle == a.name and wh.name in mode.rolling]
        F_lat = Lam[row_index[f"lat_{a.name}"]]
        if len(rolling) == 1:
            F_la[rolling[0]] = F_lat
        elif len(rolling) >= 2:
            # The rigid model fixes only the axle's total lateral force: it is shared in
            # proportion to the lateral capacity each rolling wheel has left after its
            # longitudinal force, a_i = sqrt((mu_i N_i)^2 - F_Lo_i^2) -- a split that keeps
            # every wheel inside its friction cone whenever any split can.
            cap = {n: prog.let(f"cap_{n}", sp.sqrt(sp.Max(limit[n] ** 2 - F_lo[n] ** 2, 0))) for n in rolling}
            tag = "" if len(spec.axles) == 1 else f"_{a.name}"
            cap_sum = prog.let(f"cap_sum{tag}", sum(cap.values()))
            none_left = IsZero(cap_sum)  # every capacity used up: equal shares
            for n in rolling[:-1]:
                share = prog.let(f"share_{n}", (cap[n] + none_left / len(rolling)) / (cap_sum + none_left))
                F_la[n] = prog.let(f"F_la_{n}", F_lat * share)
            F_la[rolling[-1]] = prog.let(f"F_la_{rolling[-1]}", F_lat - sum(F_la[n] for n in rolling[:-1]))
            caps[a.name] = cap_sum
    demand = {n: prog.let(f"demand_{n}", sp.sqrt(F_lo[n] ** 2 + F_la[n] ** 2)) for n in F_lo}
    demand_veh = prog.let("demand_vehicle", sp.sqrt(sum(F_lo.values()) ** 2 + sum(F_la.values()) ** 2))
    limit_veh = prog.let("limit_vehicle", sum(limit.values()))
    traction, traction_labels = [], []
    for wh in spec.wheels:
        traction += [F_lo[wh.name], F_la[wh.name]]
        traction_labels += [f"F_Lo{wh.name.upper()}", f"F_La{wh.name.upper()}"]
    for c in spec.loaded_castors:
        traction += [Lam[row_index[f"x_{c.name}"]], Lam[row_index[f"y_{c.name}"]]]
        traction_labels += [f"F_x{c.name}", f"F_y{c.name}"]
    guards = guard_values(mech, cm, N, Lam, F_lo, limit, demand, caps, limit_veh, demand_veh)
    weight = prog.const("weight", mech.total_mass * -sp.expand(mech.geometry_gravity_normal()))
    return ContactTerms(F_lo, F_la, limit, demand, demand_veh, limit_veh, traction, traction_labels, guards, weight)


def guard_outputs(prog: Program, ct: ContactTerms) -> None:
    """The outputs guard and guard_scale (and the guards' roles in prog.meta)."""
    guards = ct.guards
    prog.output("guard", [g.value for g in guards], [g.label for g in guards],
                "switching functions, positive while the mode is valid: friction margins [N], "
                "slip speeds [m/s] (compared with the stick threshold), normal loads [N]")
    prog.output("guard_scale", [g.scale if g.scale is not None else ct.weight for g in guards],
                [g.label for g in guards],
                "the force each guard is measured against [N]: the friction limit of a margin, the robot's weight "
                "for a normal load (a slip speed's scale is a threshold of the hybrid spec; 1 here)")
    prog.meta["guards"] = [{"label": g.label, "role": g.role, "contact": g.contact} for g in guards]


def guard_values(mech: Mechanics, cm: ContactModel, N: dict, Lam: sp.Matrix, F_lo: dict, limit: dict, demand: dict,
                 caps: dict, limit_veh, demand_veh) -> list[Guard]:
    """The switching functions of a mode, in the order: per axle the friction margins of
    its rolling wheels (one rolling wheel: mu N - |F|; several: mu N - |F_Lo| each and the
    axle's lateral capacity left), the whole-vehicle margin (reported only, when every
    wheel rolls: the paper's test), the slip speed of every sliding wheel, every normal
    load.  Each with its role; no role is ever decoded from a label."""
    spec, mode = mech.S.spec, cm.mode
    row_index = {r.name: k for k, r in enumerate(mech.bf.rows)}
    guards: list[Guard] = []
    for a in spec.axles:
        rolling = [wh.name for wh in spec.wheels if wh.axle == a.name and wh.name in mode.rolling]
        if len(rolling) == 1:
            n = rolling[0]
            guards.append(Guard(f"margin_{n}", limit[n] - demand[n], "stick_margin", n, limit[n]))
        elif len(rolling) >= 2:
            for n in rolling:
                guards.append(Guard(f"margin_lon_{n}", limit[n] - sp.Abs(F_lo[n]), "stick_margin", n, limit[n]))
            label = "margin_lateral" if len(spec.axles) == 1 else f"margin_lateral_{a.name}"
            guards.append(Guard(label, caps[a.name] - sp.Abs(Lam[row_index[f"lat_{a.name}"]]), "stick_margin",
                                a.name, sum(limit[n] for n in rolling)))
    if not mode.sliding:
        guards.append(Guard("margin_vehicle", limit_veh - demand_veh, "report", "", limit_veh))
    smooth = spec.single_mode_wheels
    for name in mode.sliding:
        if name in smooth:  # a regularized (or magic-formula) contact never sticks: no switching on its slip speed
            continue
        guards.append(Guard(f"speed_{name}", cm.sliding[name].speed, "slip_speed", name, sp.Integer(1)))
    for j in mech.loads.contacts:
        guards.append(Guard(f"N_{j}", N[j], "load", j, None))
    return guards


POST_OUTPUTS = ("guard", "guard_scale", "traction")


def crossing_post_program(mech: Mechanics, mode: Mode) -> Program:
    """The guards, their scales and the ground forces of one mode as a function of the
    state and of the mode's normal loads and row forces, given as inputs (from any solve
    of the mode: the structured kernel's numeric one) instead of solved here: inputs x, u,
    p, normal_load (per contact, in the order of mech.loads.contacts) and contact_force
    (per row, in the order of mech.bf.rows).  With a mode's own N and Lambda its outputs
    are those of the mode's closed form (mode_program: the same contact_terms)."""
    inputs = mode_inputs(mech, "coulomb")
    contacts, rows = list(mech.loads.contacts), mech.bf.rows
    inputs["normal_load"] = [sp.Symbol(f"_in_N_{j}", real=True) for j in contacts]
    inputs["contact_force"] = [sp.Symbol(f"_in_Lambda_{r.name}", real=True) for r in rows]
    prog = Program(f"{mode.name}_post", f"guards of mode {mode.name} from its normal loads and row forces", inputs)
    cm = contact_model(prog, mech, mode, "coulomb")
    ct = contact_terms(prog, mech, cm, dict(zip(contacts, inputs["normal_load"])), sp.Matrix(inputs["contact_force"]))
    guard_outputs(prog, ct)
    prog.output("traction", ct.traction, ct.traction_labels, "ground forces on the wheels (and castors), body frame")
    return prog


def implicit_program(mech: Mechanics, mode: Mode, traction: str = "coulomb") -> Program:
    """Implicit (DAE) form of a mode: residual(xdot, x, u, z, p) = 0.

    Rows: the kinematic rows qdot - (v, rho/zeta rates); the Euler-Lagrange rows
    M(q) vdot + C(q, v) - B u - F(q, Lambda) - Q_gravity in the world frame (built from
    the derived M, C and virtual-power F, not from the body-frame solve); and, for every
    held row, its acceleration constraint A_S(q) vdot + Adot_S v = 0.  z are the
    constraint forces of the held rows (algebraic variables); the normal loads follow
    from the balance with the accelerations vdot of xdot."""
    S, bf = mech.S, mech.bf
    spec = S.spec
    nq, nv, ni = len(S.q), S.n_v, len(S.currents)
    name = (mode.name if traction == "coulomb" else f"{mode.name}_{traction}") + "_implicit"
    inputs = mode_inputs(mech, traction)
    xdot = [sp.Symbol(f"xdot_{k}", real=True) for k in range(nq + nv + ni)]
    prog0 = Program(name, "", inputs)
    cm0 = contact_model(prog0, mech, mode, traction)  # (only to know the held rows)
    z = [sp.Symbol(f"z_{k}", real=True) for k in range(len(cm0.held))]
    ordered = {"xdot": xdot, "x": inputs["x"], "u": inputs["u"]}
    if z:
        ordered["z"] = z
    ordered["p"] = inputs["p"]
    if "eps" in inputs:
        ordered["eps"] = inputs["eps"]
    prog = Program(name, "implicit residual of mode " + mode.name, ordered)
    cm = contact_model(prog, mech, mode, traction)
    # nu_dot from the world accelerations of xdot: nu_dot = T^T (vdot - T_dot nu)
    phi = S.phi
    trig = {sp.cos(phi): cm.cphi, sp.sin(phi): cm.sphi}
    accel = sp.Matrix(xdot[nq:nq + nv])
    T = bf.T.xreplace(trig)
    generator = (sp.diff(bf.T, phi) * bf.T.T).applyfunc(sp.trigsimp)
    nu_dot = (T.T * (accel - S.v[2] * generator * sp.Matrix(S.v))).applyfunc(_let(prog, "nudot"))
    b0 = bf.b0.xreplace(cm.nu_val).applyfunc(lambda e: sp.expand(sp.expand_trig(e)).xreplace(trig))
    R = bf.R_lam.applyfunc(lambda e: prog.const("R", e))
    if not bf.G_nu.is_zero_matrix:
        b0 = b0 + bf.G_nu.applyfunc(lambda e: prog.const("G", e)) * nu_dot
    DW = (cm.D * cm.W).applyfunc(_let(prog, "DW"))
    n_eq = len(mech.loads.rows)
    E = (sp.eye(n_eq) - R * DW).applyfunc(_let(prog, "E"))
    rhs = (b0 + R * cm.P * sp.Matrix(z)) if z else b0
    beta = solve_small(prog, "beta", E, rhs.applyfunc(_let(prog, "e0")))
    Lam = (cm.P * sp.Matrix(z) + DW * beta) if z else DW * beta
    Lam = Lam.applyfunc(_let(prog, "Lambda"))
    forces = {}
    for k, r in enumerate(bf.rows):
        if r.kind == "lon":
            forces[S.F_lo[r.owner]] = Lam[k]
        elif r.kind == "lat":
            on_axle = [w.name for w in spec.wheels if w.axle == r.owner]
            forces[S.F_la[on_axle[0]]] = Lam[k]
            forces.update({S.F_la[o]: 0 for o in on_axle[1:]})
        elif r.kind == "castor_x":
            forces[S.F_cx[r.owner]] = Lam[k]
        else:
            forces[S.F_cy[r.owner]] = Lam[k]
    qdd_sub = dict(zip(S.qdd[:nv], xdot[nq:nq + nv]))
    D = mech.dyn
    dyn = (D.EL_lhs[:nv, :].xreplace(qdd_sub) - D.Q[:nv, :].xreplace(forces).xreplace(S.drive_torque)
           - D.Q_gravity[:nv, :])
    kin = [xdot[k] - S.v[k] for k in range(nv)]
    rate_keys = [f"rho_{w.name}" for w in spec.wheels] + [spec.lateral_label(a.name) for a in spec.axles]
    kin += [xdot[nv + k] - mech.rho_rates[key] for k, key in enumerate(rate_keys)]
    rows_world = []
    for r in bf.rows:
        owner_v = mech.contact_velocity[r.owner] if r.kind != "lat" else \
            mech.contact_velocity[next(w.name for w in spec.wheels if w.axle == r.owner)]
        rows_world.append(owner_v[1] if r.kind in ("lat", "castor_y") else owner_v[0])
    contact = sp.Matrix(rows_world)
    A = contact.jacobian(S.v)
    Adot_v = contact.jacobian(S.q) * sp.Matrix(S.qd)
    cons = [sp.expand((A[k, :] * accel)[0] + Adot_v[k]) for k in cm.held]
    electric = [xdot[nq + nv + k] - S.current_rate[i] for k, i in enumerate(S.currents)]
    residual = kin + list(dyn) + cons + electric
    labels = [f"kinematics {n}" for n in spec.coordinates]
    labels += [f"Euler-Lagrange {n}" for n in spec.coordinates[:nv]]
    labels += [f"constraint {bf.rows[k].name}" for k in cm.held]
    labels += [f"winding {n}" for n in spec.currents]
    prog.output("residual", residual, labels, "implicit residual, zero on solutions")
    return prog
