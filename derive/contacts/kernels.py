"""The structured kernel of a model: the small pieces every contact mode shares.

A mode's closed form (contacts/dynamics.py) solves, symbolically, one linear system in
the body-frame accelerations nu_dot, the held rows' constraint forces lambda and the
load-balance unknowns beta (N = W beta):

    M_b nu_dot - A_b^T (P lambda + D W beta)      = f          (Euler-Lagrange, body frame)
    -G nu_dot  + (I - R D W) beta - R P lambda    = b0         (vertical, roll, pitch balance)
    A_H nu_dot                                    = 0          (held rows: A_b is constant)

with D the sliding contacts' friction directions (Coulomb: F = -mu N w/|w|, eq. 25), and
nu_dot eliminated with M_b^-1 first (as the closed forms do).
Every piece of it is the same in every mode except which rows are held (P, A_H) and
which friction direction a sliding wheel takes (in two dimensions, or longitudinally
only when its axle's lateral row is held).  This program emits exactly those pieces,
once per model -- its size grows with the number of wheels, not with the 2^wheels
modes -- and a mode becomes data (its held rows and sliding wheels, from the hybrid
spec): a fixed numeric solve assembles and solves the system above per mode.

Outputs (inputs x, u, p):
    f (n), b0 (n_eq), w (rows): the forces, the balance right-hand side, the row velocities
    dir2 (2 per wheel), dir1 (1 per wheel), dir_castor (2 per loaded castor, only with
        loaded castors): mu times the friction direction of a sliding wheel in 2-D / 1-D
        and of a castor (F = -N dir)
    xdot0 (nx), X (nx x n): xdot = xdot0 + X nu_dot (the kinematic rows, v_dot = T nu_dot +
        phidot T' v, the motor currents)
    Minv (n x n, the inverse of M_b), Ab (rows x n), R (n_eq x rows), G (n_eq x n),
        W (contacts x n_eq): constant in the state (functions of p only)
"""

from __future__ import annotations

import sympy as sp

from ..mechanics import Mechanics
from ..program import Program
from .dynamics import balance_rhs, body_forces, contact_model, inverse_entries, mode_inputs, wheel_law
from .modes import Mode

KERNEL_OUTPUTS = ("f", "b0", "w", "dir2", "dir1", "dir_castor", "xdot0", "X", "Minv", "Ab", "R", "G", "W")


def kernel_program(mech: Mechanics) -> Program:
    S, bf = mech.S, mech.bf
    spec = S.spec
    prog = Program("kernel", "structured kernel: the pieces of every mode's linear system (contacts/kernels.py)",
                   mode_inputs(mech, "coulomb"))
    names = [w.name for w in spec.wheels]
    # every wheel sliding in two dimensions: the row velocities, the 2-D laws, the castors
    every = Mode("kernel", (), tuple(names), (), "")
    cm = contact_model(prog, mech, every, "coulomb")
    row_index = {r.name: k for k, r in enumerate(bf.rows)}
    dir2 = []
    for n in names:
        dir2 += [cm.sliding[n].dir_lon, cm.sliding[n].dir_lat]
    # the same wheels sliding longitudinally only (their axle's lateral row held by another wheel)
    dir1 = [wheel_law(prog, mech, n, cm.w[row_index[f"lon_{n}"]], None, "coulomb", tag=f"{n}_1d").dir_lon
            for n in names]
    dir_castor = []
    for c in spec.loaded_castors:
        dir_castor += [cm.castors[c.name].dir_lon, cm.castors[c.name].dir_lat]
    f = body_forces(prog, mech, cm)
    b0 = balance_rhs(mech, cm).applyfunc(lambda e: prog.let("b0", e) if not sp.sympify(e).is_Atom else e)

    # xdot = xdot0 + X nu_dot: qdot = v; rho and zeta rates in nu; v_dot = T nu_dot + phidot T' v
    # (T' = dT/dphi T^T, the constant rotation generator); the inductive motors' currents.
    phi = S.phi
    trig = {sp.cos(phi): cm.cphi, sp.sin(phi): cm.sphi}
    generator = (sp.diff(bf.T, phi) * bf.T.T).applyfunc(sp.trigsimp)
    rate_keys = [f"rho_{w.name}" for w in spec.wheels] + [spec.lateral_label(a.name) for a in spec.axles]
    rates = [prog.let(k, bf.rates_nu[k].xreplace(cm.nu_val)) for k in rate_keys]
    drift = S.v[2] * generator * sp.Matrix(S.v)
    nq, nv, n = len(S.q), S.n_v, bf.Mb.shape[0]
    xdot0 = list(S.v) + rates + list(drift) + [S.current_rate[i] for i in S.currents]
    X = sp.zeros(len(xdot0), n)
    X[nq:nq + nv, :] = bf.T.xreplace(trig)

    prog.output("f", list(f), [f"f[{k}]" for k in range(n)], "body-frame generalized forces B_b u - c_b + g_b")
    prog.output("b0", list(b0), list(mech.loads.rows), "load balance right-hand side b0 (b = b0 + R Lambda + G nu_dot)")
    prog.output("w", cm.w, [r.name for r in bf.rows], "contact row velocities w = A_b nu [m/s]")
    prog.output("dir2", dir2, [f"{k}_{n}" for n in names for k in ("lon", "lat")],
                "mu times the friction direction of each wheel sliding in two dimensions (F = -N dir)")
    prog.output("dir1", dir1, [f"lon_{n}" for n in names],
                "mu times the friction direction of each wheel sliding longitudinally only (F_Lo = -N dir)")
    if dir_castor:  # (no empty outputs: C has no zero-length arrays)
        prog.output("dir_castor", dir_castor, [f"{k}_{c.name}" for c in spec.loaded_castors for k in ("x", "y")],
                    "rolling resistance times the direction of each loaded castor (F = -N dir)")
    prog.output("xdot0", xdot0, [f"d({s})/dt" for s in spec.state_labels], "xdot = xdot0 + X nu_dot")
    prog.output("X", X, None, "xdot = xdot0 + X nu_dot")
    # M_b is constant and block diagonal: its inverse block by block (adjugate over one determinant)
    prog.output("Minv", inverse_entries(prog, bf.Mb), None, "inverse of the constant body-frame mass matrix")
    prog.output("Ab", bf.Ab, None, "constant contact Jacobian: w = A_b nu")
    R, G = bf.R_lam, bf.G_nu
    prog.output("R", R if R.shape[1] else sp.zeros(len(mech.loads.rows), 0), None,
                "the balance's dependence on the row forces Lambda")
    prog.output("G", G, None, "the balance's dependence on nu_dot (d'Alembert forces, pitch, gyroscopics)")
    prog.output("W", mech.loads.W, None, "normal loads N = W beta")
    return prog


def structured_table(mech: Mechanics, modes: list[Mode]) -> dict:
    """Every mode as data for the numeric solve (wmrgen/structured.py, wmrgen/csrc/): the
    kernel's rows and contacts, and per mode its held rows and, per sliding contact, its
    contact index, its rows and which of the kernel's directions it takes (dir2: in two
    dimensions, dir1: longitudinally only, its axle's lateral row being held)."""
    bf, spec = mech.bf, mech.S.spec
    rows = [r.name for r in bf.rows]
    contacts = list(mech.loads.contacts)
    wheels = [w.name for w in spec.wheels]
    axle_of = {w.name: w.axle for w in spec.wheels}
    castors = [{"contact": contacts.index(c.name), "x_row": rows.index(f"x_{c.name}"),
                "y_row": rows.index(f"y_{c.name}"), "castor": k} for k, c in enumerate(spec.loaded_castors)]
    table = []
    for m in modes:
        held = sorted([rows.index(f"lon_{n}") for n in m.rolling] + [rows.index(f"lat_{a}") for a in m.held_axles])
        sliding = [{"contact": contacts.index(n), "lon_row": rows.index(f"lon_{n}"),
                    "lat_row": rows.index(f"lat_{axle_of[n]}") if m.slides_laterally(axle_of[n]) else -1,
                    "wheel": wheels.index(n)} for n in m.sliding]
        table.append({"name": m.name, "held": held, "sliding": sliding})
    return {"rows": rows, "contacts": contacts, "castors": castors, "modes": table}
