"""A contact mode's dynamics from the structured kernel: the mode is data, the solve numeric.

The generated ``kernel`` function (derive/contacts/kernels.py) gives the pieces every mode
shares that depend on the state, ``kernel_constants`` those that depend on the parameters
only; a mode is its held rows and its sliding contacts (the manifest's "structured" table,
written by the derivation too).
The mode's linear system in (nu_dot, beta, lambda) is

    [ M_b   -A_b^T D W     -A_b^T P ] [nu_dot]   [ f  ]
    [ -G    I - R D W      -R P     ] [ beta ] = [ b0 ]
    [ A_H   0              0        ] [lambda]   [ 0  ]

(Euler-Lagrange in the body frame, the load balance, the held rows), with D the sliding
contacts' friction directions placed in their rows and P the held rows' selection;
N = W beta, Lambda = P lambda + D W beta, xdot = xdot0 + X nu_dot.  It is solved here
with nu_dot eliminated first (once for every mode, in the kernel) and the rest by elimination
over the SX entries
(eliminate), so automatic differentiation through it gives the Jacobians of every mode
from the one kernel (Model.linearize).  The
generated closed forms (``<mode>_rhs``) stay as the test oracle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca

from .base.errors import GeneratedMismatch, InputError

if TYPE_CHECKING:  # pragma: no cover
    from .model import Model


@dataclass(frozen=True)
class ModeRows:
    """A mode as data (the manifest's "structured" table, written by derive/contacts/kernels.py)."""

    held: tuple[int, ...]  # the held rows
    # (contact index, lon row, lateral row or -1, wheel index): a sliding wheel
    wheels: tuple[tuple[int, int, int, int], ...]
    # (contact index, x row, y row, castor index): every loaded castor (always free)
    castors: tuple[tuple[int, int, int, int], ...]


@dataclass(frozen=True)
class StructuredTable:
    rows: tuple[str, ...]
    contacts: tuple[str, ...]
    force_states: tuple[int, ...]  # the states whose rate depends on the row forces (rows of X_A)
    modes: dict[str, ModeRows]


def structured_table(model: Model) -> StructuredTable:
    where = model.folder / "manifest.json"
    try:
        t = model.manifest["structured"]
        castors = tuple((int(c["contact"]), int(c["x_row"]), int(c["y_row"]), int(c["castor"])) for c in t["castors"])
        modes = {m["name"]: ModeRows(tuple(int(r) for r in m["held"]),
                                     tuple((int(s["contact"]), int(s["lon_row"]), int(s["lat_row"]), int(s["wheel"]))
                                           for s in m["sliding"]), castors) for m in t["modes"]}
        return StructuredTable(tuple(t["rows"]), tuple(t["contacts"]), tuple(int(i) for i in t["force_states"]), modes)
    except (KeyError, TypeError, ValueError) as e:
        raise GeneratedMismatch(f"{where} has no valid structured mode table ({type(e).__name__}: {e}); "
                                f"run `wmrgen derive`") from None


def friction_directions(k: dict, mr: ModeRows, n_rows: int, n_contacts: int):
    """D (rows x contacts): a sliding contact's force Lambda = -N dir in its rows."""
    D = ca.SX.zeros(n_rows, n_contacts)
    for j, lon, lat, i in mr.wheels:
        if lat >= 0:
            D[lon, j] = -k["dir2"][2 * i]
            D[lat, j] = -k["dir2"][2 * i + 1]
        else:
            D[lon, j] = -k["dir1"][i]
    for j, xr, yr, i in mr.castors:
        D[xr, j] = -k["dir_castor"][2 * i]
        D[yr, j] = -k["dir_castor"][2 * i + 1]
    return D


def eliminate(A: ca.SX, b: ca.SX) -> ca.SX:
    """A z = b by Gaussian elimination over the entries, structural zeros skipped and no
    pivoting: the same elimination as the closed forms' (derive/program.py solve_small), sound
    for the Schur systems met here (their leading minors are those of the load balance and of
    A_H M^-1 A_H^T, positive definite).  The C solve (wmrgen/csrc/) pivots."""
    n = A.shape[0]
    A, b = ca.SX(A), ca.SX(b)
    for k in range(n):
        inv = 1 / A[k, k]
        for i in range(k + 1, n):
            if A[i, k].is_zero():
                continue
            factor = A[i, k] * inv
            for j in range(k + 1, n):
                if not A[k, j].is_zero():
                    A[i, j] = A[i, j] - factor * A[k, j]
            if not b[k].is_zero():
                b[i] = b[i] - factor * b[k]
        A[k, k] = inv
    z = ca.SX.zeros(n, 1)
    for k in reversed(range(n)):
        acc = b[k]
        for j in range(k + 1, n):
            if not A[k, j].is_zero():
                acc = acc - A[k, j] * z[j]
        z[k] = acc * A[k, k]
    return z


def solve_mode(k: dict, mr: ModeRows, table: StructuredTable) -> dict:
    """The loads, the row forces, the held rows' forces and xdot of a mode.

    The kernel has eliminated nu_dot = M_b^-1 (f + A_b^T Lambda) once for every mode;
    with Lambda = D W beta + P lambda what remains is the system in (beta, lambda) of size
    n_eq + |held|:

        [ I - R_eff D W           -R_eff P     ] [ beta ]   [ b_free    ]
        [ delassus_H D W          delassus_HH  ] [lambda] = [ -a_free_H ]

    (the balance beta - R_eff Lambda = b_free and the held rows' zero acceleration), then
    xdot = xdot_free, with X_A Lambda added to the force states' rates."""
    n_rows, n_contacts = len(table.rows), len(table.contacts)
    D = friction_directions(k, mr, n_rows, n_contacts)
    R_eff, K, W = k["R_eff"], k["delassus"], k["W"]
    n_eq, nh = W.shape[1], len(mr.held)
    DW = D @ W
    A = ca.SX.eye(n_eq) - R_eff @ DW
    rhs = k["b_free"]
    if nh:
        H = list(mr.held)
        A = ca.vertcat(ca.horzcat(A, -R_eff[:, H]), ca.horzcat(K[H, :] @ DW, K[H, H]))
        rhs = ca.vertcat(rhs, -k["a_free"][H])
    z = eliminate(A, rhs)
    beta, lam = z[:n_eq], z[n_eq:]
    Lam = DW @ beta
    if nh:
        P = ca.SX.zeros(n_rows, nh)
        for col, r in enumerate(mr.held):
            P[r, col] = 1
        Lam = Lam + P @ lam
    xdot = ca.SX(k["xdot_free"])
    xdot[list(table.force_states)] = xdot[list(table.force_states)] + k["X_A"] @ Lam
    return {"xdot": xdot, "normal_load": W @ beta, "contact_force": Lam, "constraint_force": lam}


def mode_function(model: Model, mode: str) -> ca.Function:
    """(x, u, p) -> (xdot, normal_load, contact_force, constraint_force) of a mode, from the
    kernel and a numeric solve (constraint_force empty where no row is held)."""
    table = structured_table(model)
    if mode not in table.modes:
        raise InputError(f"unknown mode {mode!r} of model {model.name}; modes: {', '.join(table.modes)}")
    kern = model.function("kernel")
    x, u, p = (ca.SX.sym(kern.name_in(i), kern.size1_in(i)) for i in range(3))
    k = {**kern.call({"x": x, "u": u, "p": p}), **model.function("kernel_constants").call({"p": p})}
    sol = solve_mode(k, table.modes[mode], table)
    xdot = sol["xdot"]
    return ca.Function(f"{mode}_structured", [x, u, p],
                       [xdot, sol["normal_load"], sol["contact_force"], sol["constraint_force"]], ["x", "u", "p"],
                       ["xdot", "normal_load", "contact_force", "constraint_force"], {"cse": True})


def kernel_sizes(model: Model) -> dict:
    """The sizes wm_mode_solve (wmrgen/csrc/wm_structured.h) takes, from the signatures of the
    kernel and its constants (the force states themselves: structured_table)."""
    size = {f.name_out(i): (f.size1_out(i), f.size2_out(i))
            for f in (model.function("kernel"), model.function("kernel_constants")) for i in range(f.n_out())}
    return {"n_eq": size["W"][1], "n_rows": size["delassus"][0], "n_contacts": size["W"][0],
            "nx": size["xdot_free"][0], "n_force": size["X_A"][0]}


def mode_table(model: Model) -> list[tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]]:
    """Per mode (manifest order): its held rows, its sliding wheels and its castors as the flat
    integer arrays of wm_mode_rows."""
    return [(mr.held, tuple(v for s in mr.wheels for v in s), tuple(v for c in mr.castors for v in c))
            for mr in structured_table(model).modes.values()]
