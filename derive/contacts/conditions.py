"""Conditions on the parameters under which every mode's dynamics are well defined.

The normal loads of a sliding mode solve N = W (b0 + R' Lambda) with Lambda_free = D N
(mechanics/loads.py, contacts/dynamics.py): the load transfer feeds the friction that
causes it.  With |D| bounded by the friction coefficients (|direction| <= 1), the loads
are unique for every sliding direction if the coupling K = W R' D has infinity norm
below 1 (a contraction):

    max_i  sum_j  mu_j  sum_k |W_ik| sum_{rows r of contact j} |R'_kr|  <  1.

For the paper's robot this is (mu_r + mu_l) h / (2 b) < 1, i.e. mu h / b < 1: beyond
it the robot tips before it slides (the load of one wheel would reach zero first).
"""

from __future__ import annotations

import sympy as sp

from wmrgen.base.friction import laws

from ..mechanics import Mechanics
from ..program import Program


def parameter_check_program(mech: Mechanics) -> Program:
    S, bf, loads = mech.S, mech.bf, mech.loads
    spec = S.spec
    prog = Program("parameter_check", "conditions on the parameters (each > 0 when they hold)",
                   {"p": list(S.params)})
    R = bf.R_lam
    if not bf.G_nu.is_zero_matrix:
        # R' = R + G M^-1 A^T (constant): the loads' dependence on the accelerations
        R = R + bf.G_nu * bf.Mb.inv() * bf.Ab.T
    W = loads.W
    rows_of: dict[str, list[int]] = {}
    for k, r in enumerate(bf.rows):
        if r.kind == "lon":
            rows_of.setdefault(r.owner, []).append(k)
        elif r.kind == "lat":
            for w in spec.wheels:
                if w.axle == r.owner:
                    rows_of.setdefault(w.name, []).append(k)
        else:
            rows_of.setdefault(r.owner, []).append(k)
    mu = {w.name: S.expr(w.friction.kinetic) for w in spec.wheels}  # sliding contacts: the kinetic coefficient
    mu.update({c.name: S.expr(c.rolling_resistance) for c in spec.loaded_castors})
    sums = []
    for i in range(W.shape[0]):
        total = sp.Integer(0)
        for j in loads.contacts:
            coupling = sum(sp.Abs(W[i, kk]) * sum(sp.Abs(R[kk, r]) for r in rows_of[j]) for kk in range(W.shape[1]))
            total += mu[j] * coupling
        # (simplified only when small: the paper's is mu h / b; a payload's is long, and sympy's
        # simplify of a sum of |.| terms takes minutes for no gain -- it is evaluated numerically)
        sums.append(sp.simplify(total) if sp.count_ops(total) < 200 else total)
    bound = sums[0] if len(sums) == 1 else sp.Max(*sums)
    prog.output("margin", [1 - bound], ["load_transfer"],
                "1 - (the largest load transfer of a sliding mode per unit load): > 0, the normal loads of every "
                "sliding mode are unique (otherwise the robot can tip before it slides)")
    order = [w for w in spec.wheels if w.friction.mu_k is not None]
    if order:  # (only with mu_s and mu_k in the file: the paper's models keep their outputs)
        prog.output("friction_order", [S.expr(w.friction.mu) - S.expr(w.friction.mu_k) for w in order],
                    [f"mu_k_below_mu_s_{w.name}" for w in order],
                    "mu_s - mu_k per wheel: >= 0, the kinetic friction coefficient is at most the static one")
    for law in laws().values():  # each law's conditions on its own fields (friction/<law>.py), each > 0
        wheels = [w for w in spec.wheels if w.friction.law == law.name]
        if not (wheels and law.conditions):
            continue
        values, labels = [], []
        for w in wheels:
            for c in law.conditions:
                values.append(c.margin(S.expr(w.friction.shape(c.key))))
                labels.append(f"{c.label}_{w.name}")
        prog.output(law.condition_output, values, labels,
                    f"per {law.name}-law wheel: " + ", ".join(c.text for c in law.conditions)
                    + " (each margin > 0 when it holds)")
    inductive = spec.inductive_motors
    if inductive:  # a winding with its current as a state: L di/dt = ..., so L > 0
        prog.output("winding_inductance", [S.expr(m.inductance) for m in inductive],
                    [f"inductance_positive_{m.name}" for m in inductive],
                    "the winding inductance L of every motor whose current is a state (> 0 when it holds)")
    return prog
