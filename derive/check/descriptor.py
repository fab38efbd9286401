"""The paper's descriptor form M(q) qdd + C(q, qd) = B T + F over all 8
coordinates, as functions of the runtime state x: once as derived, once exactly
as printed (for measuring what the printed slips do)."""

from __future__ import annotations

import sympy as sp

from ..mechanics import Mechanics
from ..program import Program, SafeSqrt
from .compare import descriptor_matrices, noslip_descriptor
from .paper import Paper


def _rates(mech: Mechanics) -> dict:
    S = mech.S
    return {S.qd[5]: mech.rho_rates["rho_r"], S.qd[6]: mech.rho_rates["rho_l"], S.qd[7]: mech.rho_rates["zeta"]}


def _with_traction(prog: Program, slip_prog: Program) -> dict:
    """Bind the slip-mode traction outputs as steps; return {force symbol: value}."""
    steps = slip_prog.pruned(["traction"])
    prog.steps += steps.steps
    return steps.outputs["traction"]


def derived_descriptor_program(mech: Mechanics, slip_prog: Program, mode: str) -> Program:
    S = mech.S
    prog = Program(f"{mode}_descriptor", f"derived {mode} descriptor matrices (paper's layout)",
                   {"x": S.x, "p": list(S.params)})
    rates = _rates(mech)
    if mode == "slip":
        M, C = descriptor_matrices(mech)
        B, F = mech.B8, mech.F8
        tr = _with_traction(prog, slip_prog)
        F = F.xreplace({S.F_lo["r"]: tr[0], S.F_la["r"]: tr[1], S.F_lo["l"]: tr[2],
                        S.F_la["l"]: tr[3]})
    else:
        M, C, B = noslip_descriptor(mech)
        F = sp.zeros(8, 1)
    _outputs(prog, M.xreplace(rates), C.xreplace(rates), B, F.xreplace(rates))
    return prog


def paper_descriptor_program(mech: Mechanics, paper: Paper, mode: str) -> Program:
    """The paper's printed M, C, B, F with its printed traction (25), (27)-(29).
    The slip-speed roots use the same zero-safe norm as the derived model."""
    S = mech.S
    pe, L = paper.eq, paper.lumped
    prog = Program(f"paper_{mode}_descriptor", f"the paper's printed {mode} matrices, verbatim",
                   {"x": S.x, "p": list(S.params)})
    rates = _rates(mech)
    if mode == "slip":
        M, C, B, F = pe["18.M"], pe["18.C"], pe["18.B"], pe["18.F"]
        dr, dl, zd = paper.delta_d["r"], paper.delta_d["l"], paper.delta_d["zeta"]
        slips = {dr: pe["19"], dl: pe["20"], zd: pe["21"]}
        safe = {sp.sqrt(dr ** 2 + zd ** 2): SafeSqrt(dr ** 2 + zd ** 2),
                sp.sqrt(dl ** 2 + zd ** 2): SafeSqrt(dl ** 2 + zd ** 2)}
        lat = prog.let("F_La", pe["27"].xreplace(L).subs(safe).xreplace(slips).xreplace(rates))
        lat_sym = S.F_la["r"] + S.F_la["l"]
        F_LoR = pe["28"].xreplace(L).subs(safe).subs(lat_sym, lat).xreplace(slips).xreplace(rates)
        F_LoL = pe["29"].xreplace(L).subs(safe).subs(lat_sym, lat).xreplace(slips).xreplace(rates)
        F = F.xreplace({S.F_la["l"]: 0}).xreplace({S.F_la["r"]: lat, S.F_lo["r"]: prog.let("F_LoR", F_LoR),
                                                       S.F_lo["l"]: prog.let("F_LoL", F_LoL)})
    else:
        M, C, B, F = pe["ns.M"], pe["ns.C"], pe["ns.B"], pe["ns.F"]
    _outputs(prog, M.xreplace(L).xreplace(rates), C.xreplace(L).xreplace(rates), B, F.xreplace(rates))
    return prog


def _outputs(prog: Program, M, C, B, F):
    prog.output("M", sp.Matrix(M), [f"M[{i},{j}]" for i in range(8) for j in range(8)], "8x8")
    prog.output("C", sp.Matrix(C), [f"C[{i}]" for i in range(8)], "velocity terms")
    prog.output("B", sp.Matrix(B), [f"B[{i},{j}]" for i in range(8) for j in range(2)], "8x2")
    prog.output("F", sp.Matrix(F), [f"F[{i}]" for i in range(8)], "generalized contact forces")
