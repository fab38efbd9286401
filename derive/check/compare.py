"""Compare the paper's printed equations with the first-principles derivation.

Every entry is compared symbolically (difference simplified to zero or not).
Disagreements are reported with the paper's term, the derived term, the
physical argument that settles them, and their numeric size at the paper's
parameters.  The derivation is the reference; nothing is tuned to agree.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import sympy as sp

from ..mechanics import BodyFrame, Mechanics, simplify_trig
from ..program import plain
from .paper import Paper, differences_from_printed


@dataclass
class Entry:
    id: str
    equation: str
    what: str
    paper: str
    derived: str
    agrees: bool
    difference: str = ""
    argument: str = ""
    effect: str = ""


@dataclass
class Finding:
    """A check of the paper's data or text that is not an expression comparison."""

    id: str
    topic: str
    consistent: bool
    detail: str


@dataclass
class CheckResult:
    model: str
    entries: list[Entry] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    reference_state: dict = field(default_factory=dict)
    parameters: str = "the paper's parameters"  # what the numbers are taken at (report text)

    @property
    def discrepancies(self) -> list[str]:
        return [e.id for e in self.entries if not e.agrees] + [f.id for f in self.findings if not f.consistent]

    def as_json(self) -> str:
        data = {"model": self.model, "reference_state": self.reference_state,
                "entries": [asdict(e) for e in self.entries], "findings": [asdict(f) for f in self.findings],
                "discrepancies": self.discrepancies}
        return json.dumps(data, indent=1, sort_keys=False) + "\n"


def _is_zero(expr) -> bool:
    expr = sp.expand(plain(expr))
    if expr == 0:
        return True
    expr = sp.trigsimp(expr)
    if expr == 0:
        return True
    return sp.simplify(sp.together(expr)) == 0


def _fmt(expr, names) -> str:
    if isinstance(expr, str):
        return expr
    return sp.latex(expr, symbol_names=names)


# Physical arguments for the disagreements this derivation finds.  The numeric
# effect is computed; the argument is the reasoning that settles the entry.
ARGUMENTS = {
    "eq12": ("Moments must follow from the Lagrangian: dL/dphi = K phidot (xdot cos + ydot sin) cancels the "
             "same term from d/dt(dL/dphidot), so (12) has no velocity term.  With it, force-free motion "
             "would not conserve kinetic energy: the term does work K phidot^2 v_lon."),
    "eq18.C[3]": ("Same slip as (12): C_3 must be zero.  A velocity term in the equations of motion that is "
                  "not of the form (Mdot - 1/2 dM/dq qdot) qdot breaks energy conservation."),
    "eq18.F[3]": ("The lateral traction acts at the axle, a distance d behind C, so its yaw moment about C is "
                  "-d (F_LaR + F_LaL), as in the paper's own (12); the sign in the F vector contradicts (12)."),
    "eq25.LaR": ("Friction must dissipate: the ground force on a sliding contact opposes the contact's slip "
                 "velocity.  The lateral slip velocity is zeta_dot (along +e_y), so F_La = -mu N zeta_dot/|w|.  "
                 "The longitudinal slip delta_dot = r theta_dot - rho_dot is minus the contact velocity, so "
                 "F_Lo = +mu N delta_dot/|w| is right, and the lateral sign is wrong."),
    "eq25.LaL": "As for the right wheel: lateral friction must oppose the lateral slip velocity zeta_dot.",
    "eq26.diff": ("Roll-moment balance about the mass centre: b (N_l - N_r) + h (F_LaR + F_LaL) = 0.  A "
                  "centripetal force to the left (F_La > 0, left turn) must load the outer, right wheel; the "
                  "printed sign loads the inner wheel."),
    "eq27": ("Dimensions: the second term mu zetadot h/(2b) (1/|w_r| - 1/|w_l|) is dimensionless while the left "
             "side is a force; substituting (26) into (25) leaves F_La on both sides and it must be solved "
             "for.  With the derived signs F_La = -zetadot m g/2 (k_r + k_l) / (1 + zetadot h/(2b) (k_r - k_l)), "
             "k = mu/|w|."),
    "eq28": "Follows (26): with the derived load transfer N_r = (m g + (h/b) F_La)/2.",
    "eq29": "Follows (26): with the derived load transfer N_l = (m g - (h/b) F_La)/2.",
    "ns.C[3]": "Same slip as (12) and (18): the no-slip C_3 must be zero.",
    "ns.unknowns": ("The multipliers of the rolling constraints (31), (32), (33) are the longitudinal forces "
                    "F_LoR, F_LoL and the total lateral force F_LaR + F_LaL (the columns of M are -A^T); "
                    "the printed labels F_LaR, F_LaL for the first two are slips."),
    "limit.vehicle": ("Coulomb friction bounds each contact force by mu N_i.  The printed whole-vehicle test "
                      "bounds only the resultant: it is necessary, not sufficient.  Opposite longitudinal "
                      "forces (a turn on the spot) cancel in the sum while each wheel can exceed its limit."),
}


def _reference_state(S, bf: BodyFrame):
    """A turning, slipping state used to put numbers on the disagreements."""
    phi, v_lon, v_lat, om, thr, thl = 0.3, 1.0, 0.05, -0.8, 12.0, 11.0
    import math
    xd = math.cos(phi) * v_lon - math.sin(phi) * v_lat
    yd = math.sin(phi) * v_lon + math.cos(phi) * v_lat
    state = {"phi": phi, "v_lon": v_lon, "v_lat": v_lat, "phidot": om, "thetadot_r": thr, "thetadot_l": thl}
    values = {S.q[2]: phi, S.qd[0]: xd, S.qd[1]: yd, S.qd[2]: om, S.qd[3]: thr, S.qd[4]: thl}
    return state, values


def run_check(mech: Mechanics, bf: BodyFrame, paper: Paper, slip_program, defaults: dict) -> CheckResult:
    S = mech.S
    names = S.latex_names()
    names.update({paper.m: "m", paper.I: "I", paper.K: "K", paper.xp_d: r"\dot{x}_p", paper.yp_d: r"\dot{y}_p",
                  paper.delta_d["r"]: r"\dot\delta_r", paper.delta_d["l"]: r"\dot\delta_l",
                  paper.delta_d["zeta"]: r"\dot\zeta"})
    result = CheckResult(S.spec.name)
    pe = paper.eq
    L = paper.lumped
    q, qd, qdd = S.q, S.qd, S.qdd
    rates = mech.rho_rates
    rate_sub = {qd[5]: rates["rho_r"], qd[6]: rates["rho_l"], qd[7]: rates["zeta"]}
    par = {s: defaults[s.name] for s in S.params}
    lumped_num = {k: float(v.xreplace(par)) for k, v in L.items()}

    # Numeric context: reference state and the derived slip-mode forces there.
    state, ref = _reference_state(S, bf)
    ref_full = {**ref, **par, S.q[0]: 0.0, S.q[1]: 0.0, S.q[3]: 0.0, S.q[4]: 0.0}
    prog_sub = slip_program.substitution()
    def prog_value(expr):
        return float(plain(expr.xreplace(prog_sub)).xreplace(ref_full).xreplace({S.torques[0]: 0, S.torques[1]: 0}))
    traction = [prog_value(e) for e in slip_program.outputs["traction"]]
    slipv = [prog_value(e) for e in slip_program.outputs["slip_velocity"]]
    loads = [prog_value(e) for e in slip_program.outputs["normal_load"]]
    forces = {S.F_lo["r"]: traction[0], S.F_la["r"]: traction[1],
              S.F_lo["l"]: traction[2], S.F_la["l"]: traction[3],
              S.N["r"]: loads[0], S.N["l"]: loads[1],
              paper.delta_d["r"]: slipv[0], paper.delta_d["l"]: slipv[1], paper.delta_d["zeta"]: slipv[2]}
    ref_all = {**ref_full, **forces, **lumped_num}
    changed = differences_from_printed(defaults, lumped_num[next(k for k in lumped_num if k.name == "I")])
    if changed:
        result.parameters = f"the parameters of model `{S.spec.name}` (not the paper's: {', '.join(changed)})"
    result.reference_state = {
        "description": f"right turn with slip at {result.parameters} (derived slip-mode forces)",
        **state, "deltadot_r": slipv[0], "deltadot_l": slipv[1], "zetadot": slipv[2],
        "F_LoR": traction[0], "F_LaR": traction[1], "F_LoL": traction[2], "F_LaL": traction[3],
        "N_r": loads[0], "N_l": loads[1]}

    def num(expr) -> float:
        expr = sp.sympify(expr).xreplace(rate_sub).xreplace(L)
        return float(sp.sympify(expr.xreplace(ref_all)).xreplace({s: 0.0 for s in qdd}))

    def compare(id_, eqn, what, paper_expr, derived_expr, effect=None):
        paper_l = sp.sympify(paper_expr).xreplace(L)
        diff = paper_l - sp.sympify(derived_expr)
        agrees = _is_zero(diff)
        entry = Entry(id_, eqn, what, _fmt(paper_expr, names), _fmt(derived_expr, names), agrees)
        if not agrees:
            d_text = _fmt(simplify_trig(diff), names)
            entry.difference = d_text if len(d_text) < 400 else "(long; see the numeric effect)"
            entry.argument = ARGUMENTS.get(id_, "NO ARGUMENT RECORDED")
            if effect is not None:
                entry.effect = effect()
            else:
                entry.effect = (f"at the reference state: paper {num(paper_expr):.6g}, "
                                f"derived {num(derived_expr):.6g}, difference {num(diff):.6g}")
        result.entries.append(entry)
        return entry

    # (1), (19), (20): longitudinal slip velocities; (2)-(4), (21): constraint definitions.
    compare("eq1.r", "(1)", "longitudinal slip of the right wheel", pe["1r"].xreplace(rate_sub), mech.slip["delta_r"])
    compare("eq1.l", "(1)", "longitudinal slip of the left wheel", pe["1l"].xreplace(rate_sub), mech.slip["delta_l"])
    compare("eq2", "(2)", "rho_r rate: longitudinal speed of the right wheel centre", pe["2"], rates["rho_r"])
    compare("eq3", "(3)", "rho_l rate: longitudinal speed of the left wheel centre", pe["3"], rates["rho_l"])
    compare("eq4", "(4)", "zeta rate: lateral speed of the axle", pe["4"], rates["zeta"])

    # (5)-(9): kinetic energy and Lagrangian.
    plat_sub = {paper.xp_d: pe["6.xp"], paper.yp_d: pe["6.yp"]}
    compare("eq5", "(5)", "Lagrangian body by body (with x_p, y_p of (6) and rho, zeta of (2)-(4))",
            pe["5"].xreplace(plat_sub).xreplace(rate_sub), mech.T)
    compare("eq6", "(6)", "squared speed of the platform mass centre", pe["6"], mech.platform_velocity_sq)
    compare("eq7", "(7)", "Lagrangian after (6)", pe["7"].xreplace(rate_sub), mech.T)
    compare("eq8", "(8)", "wheel translational terms after (2)-(4)", pe["8.lhs"].xreplace(rate_sub), pe["8.rhs"])
    compare("eq9.long", "(9)", "Lagrangian, expanded form", pe["9.long"], mech.T)
    compare("eq9", "(9)", "Lagrangian with the lumped m, I, K", pe["9"], mech.T)

    # (10)-(14): Euler-Lagrange equations as lhs - rhs.
    residual = (mech.EL_lhs - mech.Q8).applyfunc(sp.expand)
    for k, tag in enumerate(["10", "11", "12", "13", "14"]):
        coordinate = ["x_c", "y_c", "phi", "theta_r", "theta_l"][k]
        ent = compare(f"eq{tag}", f"({tag})", f"equation of motion for {coordinate}",
                      pe[tag], residual[k],
                      effect=(lambda: _effect_eq12(num, paper, mech, ref_all)) if tag == "12" else None)
        del ent

    # (15)-(17): second-order slip kinematics.
    for tag, key in (("15", "rho_r"), ("16", "rho_l"), ("17", "zeta")):
        rate = rates[key]
        dd = sp.Matrix([rate]).jacobian(q) * sp.Matrix(qd) + sp.Matrix([rate]).jacobian(qd) * sp.Matrix(qdd)
        compare(f"eq{tag}", f"({tag})", f"second derivative of {key}", pe[tag], simplify_trig(dd[0]))

    # (18): descriptor matrices of the slip model.
    M_desc, C_desc = descriptor_matrices(mech)
    for i in range(8):
        for j in range(8):
            compare(f"eq18.M[{i+1},{j+1}]", "(18)", f"slip-model M, row {i+1}, column {j+1}",
                    pe["18.M"][i, j], M_desc[i, j])
    for i in range(8):
        compare(f"eq18.C[{i+1}]", "(18)", f"slip-model C, row {i+1}", pe["18.C"][i], C_desc[i],
                effect=(lambda: _effect_C3(num, paper, mech, ref_all)) if i == 2 else None)
    for i in range(8):
        for j in range(2):
            compare(f"eq18.B[{i+1},{j+1}]", "(18)", f"slip-model B, row {i+1}, column {j+1}",
                    pe["18.B"][i, j], mech.B8[i, j])
    for i in range(8):
        compare(f"eq18.F[{i+1}]", "(18)", f"slip-model F (generalized contact forces), row {i+1}",
                pe["18.F"][i], mech.F8[i],
                effect=(lambda: _effect_F3(num, paper, mech, ref_all)) if i == 2 else None)

    compare("eq19", "(19)", "right longitudinal slip velocity", pe["19"].xreplace(rate_sub), mech.slip["delta_r"])
    compare("eq20", "(20)", "left longitudinal slip velocity", pe["20"].xreplace(rate_sub), mech.slip["delta_l"])
    compare("eq21", "(21)", "lateral slip velocity", pe["21"], mech.slip["zeta"])

    # (25)-(29): traction and normal loads, in terms of the slip velocities.
    dr, dl, zd = paper.delta_d["r"], paper.delta_d["l"], paper.delta_d["zeta"]
    mu = S.p("mu")
    s_r, s_l = sp.sqrt(dr ** 2 + zd ** 2), sp.sqrt(dl ** 2 + zd ** 2)
    N_r, N_l = S.N["r"], S.N["l"]
    # Derived Coulomb law: F = -mu N w/|w| with contact velocity w = (-delta_dot, zeta_dot).
    coul = {"LoR": mu * N_r * dr / s_r, "LaR": -mu * N_r * zd / s_r,
            "LoL": mu * N_l * dl / s_l, "LaL": -mu * N_l * zd / s_l}
    for key in ("LoR", "LaR", "LoL", "LaL"):
        compare(f"eq25.{key}", "(25)", f"Coulomb traction F_{key}", pe[f"25.{key}"], coul[key],
                effect=(lambda key=key: _effect_25(key, num, paper, S, ref_all)) if key.startswith("La") else None)
    lat = S.F_la["r"] + S.F_la["l"]
    compare("eq26.sum", "(26)", "vertical force balance N_l + N_r = m g",
            pe["26.sum"], (N_l + N_r - mech.total_mass * S.p("g")))
    compare("eq26.diff", "(26)", "roll-moment balance (load transfer N_l - N_r)",
            pe["26.diff"], (N_l - N_r) - (mech.normal_loads["l"] - mech.normal_loads["r"]),
            effect=lambda: _effect_26(num, mech, S, ref_all, lat))
    k_r, k_l = mu / s_r, mu / s_l
    m_g = mech.total_mass * S.p("g")
    b, h = S.p("b"), S.p("h")
    lat_derived = -zd * m_g / 2 * (k_r + k_l) / (1 + zd * h / (2 * b) * (k_r - k_l))
    compare("eq27", "(27)", "total lateral traction F_LaR + F_LaL (closed form)", pe["27"], lat_derived)
    compare("eq28", "(28)", "right longitudinal traction with the load transfer",
            pe["28"], mu * dr / s_r * mech.normal_loads["r"])
    compare("eq29", "(29)", "left longitudinal traction with the load transfer",
            pe["29"], mu * dl / s_l * mech.normal_loads["l"])

    # (31)-(33): rolling constraints = contact velocities are zero.
    compare("eq31", "(31)", "rolling constraint, right wheel", pe["31"], mech.contact_velocity["r"][0])
    compare("eq32", "(32)", "rolling constraint, left wheel", pe["32"], mech.contact_velocity["l"][0])
    compare("eq33", "(33)", "no lateral slip", pe["33"], mech.contact_velocity["r"][1])

    # No-slip system matrices (KKT form with multipliers as the last unknowns).
    Mns, Cns, Bns = noslip_descriptor(mech)
    for i in range(8):
        for j in range(8):
            compare(f"ns.M[{i+1},{j+1}]", "no-slip M", f"no-slip M, row {i+1}, column {j+1}",
                    pe["ns.M"][i, j], Mns[i, j])
    for i in range(8):
        compare(f"ns.C[{i+1}]", "no-slip C", f"no-slip C, row {i+1}", pe["ns.C"][i], Cns[i],
                effect=(lambda: _effect_C3(num, paper, mech, ref_all)) if i == 2 else None)
    for i in range(8):
        for j in range(2):
            compare(f"ns.B[{i+1},{j+1}]", "no-slip B", f"no-slip B, row {i+1}, column {j+1}",
                    pe["ns.B"][i, j], Bns[i, j])
    for i in range(8):
        compare(f"ns.F[{i+1}]", "no-slip F", f"no-slip F, row {i+1}", pe["ns.F"][i], 0)
    derived_unknowns = ["x_c", "y_c", "phi", "theta_r", "theta_l", "F_LoR", "F_LoL", "F_LaR + F_LaL"]
    same = pe["ns.unknowns"] == derived_unknowns
    result.entries.append(Entry(
        "ns.unknowns", "no-slip q", "unknowns of the no-slip system",
        ", ".join(pe["ns.unknowns"]), ", ".join(derived_unknowns), same,
        "" if same else "labels 6 and 7", "" if same else ARGUMENTS["ns.unknowns"],
        "" if same else "labels only: the matrices agree once the multipliers are read as F_LoR, F_LoL"))

    # Friction limit test.
    result.entries.append(_friction_test_entry(pe, S, defaults, lumped_num))
    result.findings += data_findings(S, defaults, lumped_num, mech)
    return result


def descriptor_matrices(mech: Mechanics):
    """The derived slip-model descriptor form over all 8 coordinates (paper's layout):
    rows 1-5 Euler-Lagrange, rows 6-8 the derivative of rate_k(q, qd) - qd_{5+k} = 0."""
    S = mech.S
    M = sp.zeros(8, 8)
    C = sp.zeros(8, 1)
    M[:5, :] = mech.M8[:5, :]
    C[:5, 0] = mech.C8[:5, 0]
    for k, key in enumerate(("rho_r", "rho_l", "zeta")):
        g = mech.rho_rates[key] - S.qd[5 + k]
        M[5 + k, :] = sp.Matrix([g]).jacobian(S.qd)
        C[5 + k] = simplify_trig((sp.Matrix([g]).jacobian(S.q) * sp.Matrix(S.qd))[0])
    return M, C


def noslip_descriptor(mech: Mechanics):
    """Derived no-slip KKT system in the paper's layout: unknowns (qdd_1..5, lambda),
    M = [[M5, -A^T], [A, 0]], C = [C5; Adot qd], B = [B5; 0], F = 0."""
    S = mech.S
    w = sp.Matrix([mech.contact_velocity["r"][0], mech.contact_velocity["l"][0],
                   mech.contact_velocity["r"][1]])
    A = w.jacobian(S.v)
    Adot_v = (w.jacobian(S.q) * sp.Matrix(S.qd)).applyfunc(simplify_trig)
    M = sp.zeros(8, 8)
    M[:5, :5] = mech.M8[:5, :5]
    M[:5, 5:] = -A.T
    M[5:, :5] = A
    C = sp.Matrix(list(mech.C8[:5]) + list(Adot_v))
    B = sp.Matrix.vstack(mech.B8[:5, :], sp.zeros(3, 2))
    return M, C, B


def _effect_eq12(num, paper, mech, ref):
    S = mech.S
    c, s = sp.cos(S.phi), sp.sin(S.phi)
    term = paper.K * S.qd[2] * (S.qd[0] * c + S.qd[1] * s)
    t = num(term)
    power = num(term * S.qd[2])
    return (f"spurious yaw torque K phidot v_lon = {t:.4g} N m at the reference state "
            f"(K = {num(paper.K):.4g} kg m); in force-free motion it changes the kinetic energy at "
            f"{-power:.4g} W where the derived model conserves it")


def _effect_C3(num, paper, mech, ref):
    return _effect_eq12(num, paper, mech, ref)


def _effect_F3(num, paper, mech, ref):
    S = mech.S
    lat = S.F_la["r"] + S.F_la["l"]
    return (f"yaw moment of the lateral traction: paper +d F_La = {num(S.p('d') * lat):.4g} N m, derived "
            f"-d F_La = {num(-S.p('d') * lat):.4g} N m (F_La = {num(lat):.4g} N at the reference state)")


def _effect_25(key, num, paper, S, ref):
    wheel = "right" if key.endswith("R") else "left"
    zd = paper.delta_d["zeta"]
    paper_force = num(paper.eq[f"25.{key}"])
    return (f"lateral friction power F_La zeta_dot: paper {paper_force * num(zd):+.4g} W (energy injected), derived "
            f"{-paper_force * num(zd):+.4g} W (dissipated), {wheel} wheel at the reference state")


def _effect_26(num, mech, S, ref, lat):
    Nr = num(mech.normal_loads["r"])
    Nl = num(mech.normal_loads["l"])
    F = num(lat)
    h_b = num(S.p("h") / S.p("b"))
    return (f"with F_La = {F:.4g} N: derived N_r = {Nr:.4g} N, N_l = {Nl:.4g} N; the paper's sign gives "
            f"N_r = {Nr - h_b * F:.4g} N, N_l = {Nl + h_b * F:.4g} N (load transfer reversed)")


def _friction_test_entry(pe, S, defaults, lumped_num) -> Entry:
    mu, m, g = defaults["mu"], lumped_num[next(k for k in lumped_num if k.name == "m")], defaults["g"]
    # Turn on the spot: opposite longitudinal forces, no lateral force.
    F = 0.6 * mu * m * g  # each wheel carries 1.2 mu N_i with N_i = m g / 2
    return Entry(
        "limit.vehicle", "after (33)", "no-slip friction limit test",
        r"\sqrt{(F_{LoR}+F_{LoL})^2+(F_{LaR}+F_{LaL})^2} \le \mu_s m g",
        r"\sqrt{F_{Lo,i}^2+F_{La,i}^2} \le \mu_i N_i \text{ for each wheel (some split of } F_{La}\text{)}",
        False, "criterion", ARGUMENTS["limit.vehicle"],
        f"spin turn with F_LoR = -F_LoL = {F:.4g} N, F_La = 0: the vehicle test reads 0 <= {mu*m*g:.4g} N "
        f"and passes, while each wheel needs {F:.4g} N against its limit mu N = {mu*m*g/2:.4g} N")


def data_findings(S, defaults, lumped_num, mech) -> list[Finding]:
    v = defaults
    K = lumped_num[next(k for k in lumped_num if k.name == "K")]
    m = lumped_num[next(k for k in lumped_num if k.name == "m")]
    I = lumped_num[next(k for k in lumped_num if k.name == "I")]
    out = []
    x_G = -K / m  # system mass centre ahead of C
    out.append(Finding(
        "data.C_is_COM", "C as the centre of mass", abs(K) < 1e-9,
        f"The nomenclature calls C the mass centre of the whole system, which requires its first mass moment "
        f"about C to vanish: m_p Delta = 2 m_w d, i.e. K = 2 m_w d - m_p Delta = 0.  The stated data give "
        f"m_p Delta = {v['m_p']*v['Delta']:.4g} kg m and 2 m_w d = {2*v['m_w']*v['d']:.4g} kg m, "
        f"so K = {K:.4g} kg m and "
        f"the mass centre lies {x_G*1000:.3g} mm ahead of C.  For C to be the mass centre Delta would have to be "
        f"{2*v['m_w']*v['d']/v['m_p']:.5g} m (or d = {v['m_p']*v['Delta']/(2*v['m_w']):.4g} m).  "
        f"The derivation treats C as "
        f"a reference point on the axis and keeps K, as eq. (9) does."))
    Ip = v["I_p"]
    out.append(Finding(
        "data.I_p", "I_p implied by I", Ip > 0,
        f"The paper gives I = {I:.4g} kg m^2 but not I_p; eq. (9) then implies I_p = {Ip:.6g} kg m^2 (positive, so the "
        f"data are consistent here).  It is marked as not from the paper in the model file."))
    axle_to_G = v["d"] + x_G
    out.append(Finding(
        "data.castor_load", "all weight on the driven wheels", abs(axle_to_G) < 1e-9,
        f"Eq. (26) sets N_l + N_r = m g, so the castor carries no load.  Pitch balance allows that only with the "
        f"mass centre above the axle, but it is {axle_to_G*1000:.4g} mm ahead of the axle (d plus the offset above).  "
        f"The paper gives no castor position, so wmrgen follows (26) and notes the inconsistency."))
    out.append(Finding(
        "text.eq32_reused", "equation numbering", False,
        "The no-slip F vector is tagged (32), a number already used by the left rolling constraint."))
    out.append(Finding(
        "text.switch_condition", "no-slip to slip condition", False,
        "The no-slip -> slip condition is printed as 'friction >= mu_s m g & fulfilment of (30)', but (30) "
        "(zero slip velocities) holds throughout no-slip; it can only mean the friction test.  wmrgen switches on "
        "the friction test alone."))
    return out


def render_markdown(result: CheckResult) -> str:
    lines = [f"# Paper check: `{result.model}`", "",
             "Generated by `wmrgen derive`; do not edit.  Every printed entry of the paper's equations is compared",
             "symbolically with the first-principles derivation (the difference is simplified to zero or not).",
             "The derivation is the reference: where they differ, the physical argument and the numeric",
             f"effect at {result.parameters} are given.", ""]
    bad = [e for e in result.entries if not e.agrees]
    good = [e for e in result.entries if e.agrees]
    lines += [f"**{len(good)} entries agree, {len(bad)} disagree; "
              f"{sum(not f.consistent for f in result.findings)} data/text findings.**", ""]
    rs = result.reference_state
    lines += ["Reference state for the numbers: " + rs["description"] + ": " +
              ", ".join(f"{k} = {rs[k]:.4g}" for k in rs if k != "description") + " (SI units).", ""]
    lines += ["## Disagreements", ""]
    for e in bad:
        lines += [f"### {e.equation} `{e.id}`: {e.what}", "",
                  f"- paper: ${e.paper}$",
                  f"- derived: ${e.derived}$",
                  *( [f"- paper minus derived: ${e.difference}$"] if e.difference not in ("", "criterion") else []),
                  f"- why the derivation is right: {e.argument}",
                  f"- numeric effect: {e.effect}", ""]
    lines += ["## Data and text", ""]
    for f in result.findings:
        lines += [f"- **{f.topic}** (`{f.id}`, {'consistent' if f.consistent else 'inconsistent'}): {f.detail}"]
    lines += ["", "## Every entry", "",
              "Matrices are shown entry by entry (`=` agrees, `X` disagrees); scalar equations are listed after.", ""]
    groups: dict[str, list[Entry]] = {}
    scalars = []
    for e in result.entries:
        if "[" in e.id:
            groups.setdefault(e.id.split("[")[0], []).append(e)
        else:
            scalars.append(e)
    for name, ents in groups.items():
        idx = [tuple(int(k) for k in e.id.split("[")[1].rstrip("]").split(",")) for e in ents]
        rows = max(i[0] for i in idx)
        cols = max(i[1] if len(i) > 1 else 1 for i in idx)
        grid = [["" for _ in range(cols)] for _ in range(rows)]
        for e, i in zip(ents, idx):
            grid[i[0] - 1][(i[1] if len(i) > 1 else 1) - 1] = "=" if e.agrees else "**X**"
        lines += [f"`{name}` ({ents[0].equation}): {sum(e.agrees for e in ents)} of {len(ents)} entries agree", "",
                  "| row | " + " | ".join(str(j + 1) for j in range(cols)) + " |",
                  "|---|" + "---|" * cols]
        lines += [f"| {i + 1} | " + " | ".join(r) + " |" for i, r in enumerate(grid)]
        lines.append("")
    lines += ["| id | equation | what | agrees |", "|---|---|---|---|"]
    for e in scalars:
        lines.append(f"| `{e.id}` | {e.equation} | {e.what} | {'yes' if e.agrees else '**no**'} |")
    return "\n".join(lines) + "\n"
