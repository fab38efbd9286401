"""The velocity reset at a mode switch, the kinematics the runtime needs, the energy."""

from __future__ import annotations

import sympy as sp

from ..mechanics import Mechanics, simplify_trig
from ..program import Program, solve_small
from .dynamics import inverse_entries
from .modes import wheel_rows


def energy_program(mech: Mechanics) -> Program:
    S = mech.S
    prog = Program("energy", "kinetic energy of the whole robot", {"x": S.x, "p": list(S.params)})
    prog.output("kinetic_energy", [mech.T], ["T"], "kinetic energy [J]")
    return prog


def potential_energy_program(mech: Mechanics) -> Program:
    """V(q): gravity's potential energy (constant on level ground, where the robot stays at
    one height); kinetic + potential energy changes by the work of the torques and the
    ground forces only."""
    S = mech.S
    prog = Program("potential_energy", "potential energy of gravity", {"x": S.x, "p": list(S.params)})
    prog.output("potential_energy", [mech.V], ["V"], "potential energy [J] (its changes matter, not its zero)")
    return prog


def _wheel_row_count(mech: Mechanics) -> int:
    return len(wheel_rows(mech.S.spec))


def kinematics_program(mech: Mechanics) -> Program:
    """Configuration-dependent matrices the runtime needs at switches: the mass matrix
    over v and the contact Jacobian w = A(q) v of the wheel rows."""
    S, bf = mech.S, mech.bf
    nv, nr = S.n_v, _wheel_row_count(mech)
    prog = Program("kinematics", "mass matrix M(q) and contact Jacobian A(q) over v",
                   {"x": S.x, "p": list(S.params)})
    A = (bf.Ab[:nr, :] * bf.T.T).applyfunc(simplify_trig)
    prog.output("mass_matrix", mech.M8[:nv, :nv], [f"M[{i},{j}]" for i in range(nv) for j in range(nv)],
                f"M(q) over v, {nv}x{nv}")
    names = wheel_rows(S.spec)
    prog.output("contact_jacobian", A, [f"A[{i},{j}]" for i in range(nr) for j in range(nv)],
                f"contact slip velocities w = A(q) v, {nr}x{nv}; rows: " + ", ".join(names))
    return prog


def velocity_reset_program(mech: Mechanics) -> Program:
    """Impulsive velocity reset at a mode switch, in the mass metric.

    Wheel rows k with select[k] = 1 get the slip velocity s_k = slip_target[k] by a
    contact impulse A_k^T lambda_k; the other rows get no impulse.  The slips are those of
    eqs. 19-21: s = -w for a longitudinal row, s = w for a lateral row, w = A_b nu the
    contact-point velocities.  With all targets zero this is the mass-metric projection
    onto the rolling constraints, which never increases the kinetic energy.  In the body
    frame M_b and A_b are constant:
        nu+ = nu + M_b^-1 A_b^T lambda,  (D G D + I - D) lambda = D (w_target - A_b nu),
    G = A_b M_b^-1 A_b^T, D = diag(select).  (The paper does not say how velocities are
    made consistent on entering the no-slip model.)"""
    S, bf = mech.S, mech.bf
    nr = _wheel_row_count(mech)
    kinds = [r.kind for r in bf.rows[:nr]]
    sel = [sp.Symbol(f"select_{k}", real=True) for k in range(nr)]
    st = [sp.Symbol(f"slip_target_{k}", real=True) for k in range(nr)]
    wt = [-st[k] if kinds[k] == "lon" else st[k] for k in range(nr)]
    prog = Program("velocity_reset", "mass-metric velocity reset of selected contact rows",
                   {"x": S.x, "select": sel, "slip_target": st, "p": list(S.params)})
    cphi, sphi = prog.let("cphi", sp.cos(S.phi)), prog.let("sphi", sp.sin(S.phi))
    v = S.v
    nu = [prog.let("v_lon", cphi * v[0] + sphi * v[1]), prog.let("v_lat", -sphi * v[0] + cphi * v[1]), *v[2:]]
    Minv = inverse_entries(prog, bf.Mb)
    Ab = bf.Ab[:nr, :].applyfunc(lambda e: prog.const("Ab", e))
    W = (Minv * Ab.T).applyfunc(lambda e: prog.let("W", e) if not sp.sympify(e).is_Atom else e)
    G = (Ab * W).applyfunc(lambda e: prog.let("G", e) if not sp.sympify(e).is_Atom else e)
    w = [prog.let(f"w{k}", (Ab[k, :] * sp.Matrix(nu))[0]) for k in range(nr)]
    Dm = sp.diag(*sel)
    K = Dm * G * Dm + sp.eye(nr) - Dm
    K = K.applyfunc(lambda e: prog.let("K", e) if not sp.sympify(e).is_Atom else e)
    rhs = sp.Matrix([prog.let(f"r{k}", sel[k] * (wt[k] - w[k])) for k in range(nr)])
    lam = solve_small(prog, "lam", K, rhs)
    dnu = W * lam
    nu_proj = [prog.let(f"nu_proj{k}", nu[k] + dnu[k]) for k in range(len(nu))]
    # A non-zero target (a seed slip) can add kinetic energy (1/2 t^T G^-1 t beyond the
    # projection): scale the velocities by sqrt(T_before / T_after) <= 1 then, so that no
    # reset adds energy (held rows stay at zero slip, a seed keeps its direction).  Only a
    # robot with less kinetic energy than the seed needs (T_before < T_after / 2: at rest,
    # up to rounding) is not scaled -- the seed would vanish with it -- and gains at most
    # the seed's energy, 1/2 t^T G^-1 t (~1e-9 J for the adaptive thresholds).
    Mb = bf.Mb.applyfunc(lambda e: prog.const("Mb", e))
    nu_m = sp.Matrix(nu)
    nu_p = sp.Matrix(nu_proj)
    t_before = prog.let("T_before", (nu_m.T * Mb * nu_m)[0])
    t_after = prog.let("T_after", (nu_p.T * Mb * nu_p)[0])
    grows = sp.And(t_after > t_before, 2 * t_before >= t_after)
    # (the denominator is T_after itself where the scaling applies, > T_before > 0; an
    # arithmetic blend like T_after + 1 - grows would round T_after ~ 1e-20 J away)
    t_den = prog.let("T_den", sp.Piecewise((t_after, grows), (1, True)))
    kappa = prog.let("kappa", sp.Piecewise((sp.sqrt(t_before / t_den), grows), (1, True)))
    nu_new = [prog.let(f"nu_new{k}", kappa * nu_proj[k]) for k in range(len(nu))]
    v_new = [cphi * nu_new[0] - sphi * nu_new[1], sphi * nu_new[0] + cphi * nu_new[1], *nu_new[2:]]
    # (the configuration and an inductor's current are continuous through the reset)
    prog.output("x_new", list(S.q) + v_new + list(S.currents), [f"{n}+" for n in S.spec.state_labels],
                "state after the reset (configuration unchanged)")
    prog.output("impulse", list(lam), wheel_rows(S.spec), "contact impulses of the selected rows [N s]")
    return prog
