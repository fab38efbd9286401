"""Coulomb friction (the paper's eq. 25, with the sign that opposes the slip) and its
regularized variant, for one sliding contact.

A sliding wheel feels F = -mu N w/|w| with w its contact-point velocity (body frame):
in two dimensions (the axle's lateral slip is free) or, when another wheel on its
axle rolls and holds the lateral slip at zero, along its longitudinal direction only,
F_Lo = -mu N sign(w_lon).  At zero slip the direction is 0/0: the law is not valid
there (the hybrid simulation switches to a rolling mode first); the zero-safe norm
(SafeSqrt) and sign(0) = 0 only make sure no NaN is ever produced.

The regularized law w/sqrt(|w|^2 + eps^2) (eps a parameter) is smooth everywhere: a
separate, named model for optimal control, never a silent epsilon.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..program import Program, SafeSqrt, Sign


@dataclass
class Sliding:
    speed: sp.Expr  # the slip speed |w| (the guard a switch to rolling watches)
    dir_lon: sp.Expr  # F_Lo = -N dir_lon
    dir_lat: sp.Expr  # F_La = -N dir_lat


def sliding_contact(prog: Program, tag: str, mu: sp.Expr, w_lon: sp.Expr, w_lat: sp.Expr | None,
                    traction: str = "coulomb", eps: sp.Expr | None = None) -> Sliding:
    """The Coulomb law of one sliding contact as program steps.  w_lat None: the contact
    slides longitudinally only.  traction: "coulomb" or "smooth" (eps: the given
    regularization speed, else prog.inputs["eps"])."""
    sq = w_lon ** 2 + (w_lat ** 2 if w_lat is not None else 0)
    if traction == "coulomb":
        speed = norm = prog.let(f"s_{tag}", SafeSqrt(sq))
    else:
        e = eps if eps is not None else prog.inputs["eps"][0]
        norm = prog.let(f"s_{tag}", sp.sqrt(sq + e ** 2))
        speed = sp.sqrt(sq)
    if w_lat is not None or traction != "coulomb":
        k = prog.let(f"k_{tag}", mu / norm)
        dir_lon = prog.let(f"mu_dir_lon_{tag}", k * w_lon)
        dir_lat = prog.let(f"mu_dir_lat_{tag}", k * w_lat) if w_lat is not None else sp.Integer(0)
    else:
        # 1-D Coulomb: mu sign(w_lon), whose derivative is exactly zero away from 0
        # (w/|w| would differentiate to 1/|w| - w^2/|w|^3, zero only up to rounding).
        dir_lon = prog.let(f"mu_dir_lon_{tag}", mu * Sign(w_lon))
        dir_lat = sp.Integer(0)
    return Sliding(speed, dir_lon, dir_lat)
