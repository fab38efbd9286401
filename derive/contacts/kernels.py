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

Outputs (inputs x, u, p; kernel_programs splits them into kernel and kernel_constants).
nu_dot = M_b^-1 (f + A_b^T Lambda) is eliminated here, once for every mode (M_b and A_b are
constant), so that what is left per mode is a system in the row forces only:
    w (rows): the row velocities w = A_b nu
    dir2 (2 per wheel), dir1 (1 per wheel), dir_castor (2 per loaded castor, only with
        loaded castors): mu times the friction direction of a sliding wheel in 2-D / 1-D
        and of a castor (F = -N dir)
    b_free (n_eq): b0 + G M_b^-1 f, the balance right-hand side at the free acceleration
    a_free (rows): A_b M_b^-1 f, the rows' acceleration without contact forces
    xdot_free (nx): xdot0 + X M_b^-1 f, with xdot = xdot0 + X nu_dot (the kinematic rows,
        v_dot = T nu_dot + phidot T' v, the motor currents)
    delassus (rows x rows): A_b M_b^-1 A_b^T, the rows' acceleration per unit row force
    R_eff (n_eq x rows): R + G M_b^-1 A_b^T, the balance's dependence on the row forces
    X_A (force states x rows): X M_b^-1 A_b^T on the states whose rate depends on the row
        forces (the velocity rates; the structured table lists them as force_states)
    W (contacts x n_eq): normal loads N = W beta
    power_torque (1): the power of the wheel torques (the ground forces': Lambda . w)
delassus, R_eff and W depend on the parameters only: kernel_programs moves every output that
depends on p alone into a program of its own, kernel_constants(p), evaluated once per parameter
set (wm_mode_prepare), so that kernel(x, u, p) computes per state only what depends on the state.
A mode then reads

    beta - R_eff Lambda = b_free,   delassus_H Lambda = -a_free_H,   Lambda = D W beta + P lambda,
    xdot = xdot_free, then xdot[force_states] += X_A Lambda.
"""

from __future__ import annotations

import sympy as sp

from wmrgen.base.errors import CodegenError

from ..mechanics import Mechanics
from ..program import Program
from .dynamics import (
    _let,
    balance_rhs,
    body_forces,
    contact_model,
    inverse_entries,
    mode_inputs,
    torque_power,
    wheel_law,
)
from .modes import Mode

# every output of the kernel, in order (kernel_programs: the parameter-only ones go to kernel_constants)
KERNEL_OUTPUTS = ("w", "dir2", "dir1", "dir_castor", "b_free", "a_free", "xdot_free", "delassus", "R_eff", "X_A", "W",
                  "power_torque")
CONSTANT_OUTPUTS = ("delassus", "R_eff", "W")  # parameter-only in every model (M_b, A_b, R, G constant)
EITHER_OUTPUTS = ("b_free", "a_free")  # parameter-only where no force depends on the state (paper: b_free)
# the fields of the C solve's wm_kernel_constants and wm_kernel_out (wmrgen/csrc/wm_structured.h), in
# the structs' order: the constants' outputs, and the per-state ones it reads (not power_torque, which
# a core reads itself)
C_CONSTANT_FIELDS = CONSTANT_OUTPUTS + EITHER_OUTPUTS
C_KERNEL_FIELDS = tuple(o for o in KERNEL_OUTPUTS if o not in CONSTANT_OUTPUTS and o != "power_torque")


def kernel_programs(mech: Mechanics) -> tuple[Program, Program]:
    """The kernel in two programs: ``kernel`` (x, u, p), the outputs that depend on the
    state or the inputs, and ``kernel_constants`` (p), those that depend on the parameters
    only (delassus, R_eff, W: found by their inputs, not listed here), evaluated once per
    parameter set (wm_mode_prepare) rather than per state."""
    full = kernel_program(mech)
    constant = [o for o in full.outputs if full.inputs_of(o) <= {"p"}]
    # the C solve (wmrgen/csrc/wm_structured.h) takes these from the constants always, b_free and
    # a_free from either program, and the others from the per-state one
    wrong = [o for o in CONSTANT_OUTPUTS if o not in constant]
    wrong += [o for o in constant if o not in (*CONSTANT_OUTPUTS, *EITHER_OUTPUTS)]
    if wrong:
        raise CodegenError(f"model {mech.S.spec.name}: the structured kernel's output(s) {', '.join(wrong)} "
                           f"do not split into parameter-only and per-state as the C solve takes them")
    kernel = full.pruned([o for o in full.outputs if o not in constant])
    constants = full.pruned(constant)
    constants.name = "kernel_constants"
    constants.doc = "the structured kernel's parameter-only matrices (contacts/kernels.py)"
    constants.inputs = {"p": full.inputs["p"]}
    constants.meta = {}
    return kernel, constants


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
    b0 = balance_rhs(mech, cm)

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

    # nu_dot = M_b^-1 (f + A_b^T Lambda), eliminated once for every mode (M_b, A_b constant;
    # M_b block diagonal: its inverse block by block, adjugate over one determinant)
    Ab = bf.Ab
    Minv = inverse_entries(prog, bf.Mb)
    Minv_f = (Minv * f).applyfunc(_let(prog, "Minv_f"))
    Minv_At = (Minv * Ab.T).applyfunc(lambda e: prog.const("Minv_At", e))
    R, G = bf.R_lam, bf.G_nu
    n_eq, n_rows = len(mech.loads.rows), Ab.shape[0]
    R = R if R.shape[1] else sp.zeros(n_eq, n_rows)
    b_free = b0 + G * Minv_f if not G.is_zero_matrix else b0
    R_eff = R + G * Minv_At if not G.is_zero_matrix else R
    xdot_free = sp.Matrix(xdot0) + X * Minv_f

    prog.output("w", cm.w, [r.name for r in bf.rows], "contact row velocities w = A_b nu [m/s]")
    prog.output("dir2", dir2, [f"{k}_{n}" for n in names for k in ("lon", "lat")],
                "mu times the friction direction of each wheel sliding in two dimensions (F = -N dir)")
    prog.output("dir1", dir1, [f"lon_{n}" for n in names],
                "mu times the friction direction of each wheel sliding longitudinally only (F_Lo = -N dir)")
    if dir_castor:  # (no empty outputs: C has no zero-length arrays)
        prog.output("dir_castor", dir_castor, [f"{k}_{c.name}" for c in spec.loaded_castors for k in ("x", "y")],
                    "rolling resistance times the direction of each loaded castor (F = -N dir)")
    prog.output("b_free", b_free.applyfunc(_let(prog, "b_free")), list(mech.loads.rows),
                "load balance right-hand side at the free acceleration, b0 + G M_b^-1 f")
    prog.output("a_free", (Ab * Minv_f).applyfunc(_let(prog, "a_free")), [r.name for r in bf.rows],
                "the rows' acceleration without contact forces, A_b M_b^-1 f [m/s^2]")
    prog.output("xdot_free", xdot_free.applyfunc(_let(prog, "xdot_free")),
                [f"d({s})/dt" for s in spec.state_labels], "xdot without contact forces: xdot = xdot_free + X_A Lambda")
    prog.output("delassus", (Ab * Minv_At).applyfunc(lambda e: prog.const("delassus", e)), None,
                "the rows' acceleration per unit row force, A_b M_b^-1 A_b^T (parameters only)")
    prog.output("R_eff", R_eff.applyfunc(lambda e: prog.const("R_eff", e)), None,
                "the balance's dependence on the row forces, R + G M_b^-1 A_b^T (parameters only)")
    # only the velocity rates feel the row forces: X_A keeps the rows that are not
    # structurally zero, and the table names their states (force_states)
    X_A = X * Minv_At
    force_states = [i for i in range(X_A.shape[0]) if any(e != 0 for e in X_A.row(i))]
    prog.meta["force_states"] = force_states
    prog.output("X_A", X_A.extract(force_states, list(range(n_rows))).applyfunc(_let(prog, "X_A")), None,
                "the rates of the force states per unit row force, X M_b^-1 A_b^T on those rows: "
                "xdot[force_states] += X_A Lambda")
    prog.output("W", mech.loads.W, None, "normal loads N = W beta")
    # (the ground forces' power is Lambda . w: the solve's row forces times the row velocities)
    prog.output("power_torque", [torque_power(mech)], ["P_torque"], "power of the wheel torques [W]")
    return prog


def structured_table(mech: Mechanics, modes: list[Mode], kernel: Program) -> dict:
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
    return {"rows": rows, "contacts": contacts, "castors": castors,
            "force_states": list(kernel.meta["force_states"]), "modes": table}
