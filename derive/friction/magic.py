"""A Pacejka-style magic-formula tyre law for one wheel-ground contact (combined slip in
the normalized, "similarity" form), with a low-speed reference speed.

Inputs (body frame): w_lon, w_lat the contact-point velocity of the wheel (w_lon =
rho_dot - r theta_dot, minus the longitudinal slip velocity; w_lat the axle's lateral row
velocity, None when the contact slides longitudinally only), r theta_dot the wheel's
rolling speed.

* the wheel centre's forward speed V_x = w_lon + r theta_dot, and the reference speed
  V_ref = sqrt(V_x^2 + v_low^2)  (never zero: the low-speed treatment);
* the practical slips kappa = -w_lon / V_ref (longitudinal slip ratio) and
  tan(alpha) = -w_lat / V_ref (slip angle);
* combined slip: s_x = B kappa, s_y = B_lat tan(alpha), lam = sqrt(s_x^2 + s_y^2);
* magnitude  |F| = D sin(C atan(phi(lam))),  phi(lam) = lam - E (lam - atan lam),
  with the peak D = mu N, along s:  F_lon = |F| s_x / lam, F_lat = |F| s_y / lam.

Pure longitudinal slip gives exactly the magic formula F_lon(kappa) = mu N sin(C atan(
B kappa - E (B kappa - atan(B kappa)))); the resultant never exceeds mu N.  Written as
F_i = mu N g(lam) s_i with g(lam) = sin(C atan(phi(lam))) / lam, the power is

    F . w = -mu N g(lam) (B w_lon^2 + B_lat w_lat^2) / V_ref  <=  0,

since for E <= 1 phi(lam) >= 0 and so 0 <= C atan(phi) < C pi/2 < pi when C < 2: g >= 0.
(1 < C < 2 and E < 1 -- E = 1 would cap phi and miss the peak -- are checked: wmrgen/base/conditions.py
MAGIC_CONDITIONS, used by model_checks.py and contacts/conditions.py.)

Low speed: below about v_low the reference speed is about v_low, so the law is a linear
damper F_lon ~ -(mu N B C / v_low) w_lon (laterally B_lat): at rest it is well defined and
smooth -- no stick phase, a single-mode model like the regularized Coulomb law.

At zero slip g is 0/0 analytically but even and smooth: for lam^2 below LAM2_SERIES the
Taylor form g = C - (C (1 + E) / 3 + C^3 / 6) lam^2 (+ O(lam^4)) is used, else the exact
form with lam = sqrt(max(lam^2, LAM2_SERIES)); neither branch can divide by zero (both
branches of an if_else are evaluated in CasADi and in C).
"""

from __future__ import annotations

import sympy as sp

from ..program import Program
from .coulomb import Sliding

# below this lam^2 the Taylor form of g is used; its first neglected term is O(lam^4) = 1e-16
LAM2_SERIES = sp.Float(1e-8)


def g_series(lam2: sp.Expr, C: sp.Expr, E: sp.Expr) -> sp.Expr:
    """g(lam) = sin(C atan(phi(lam))) / lam to second order: phi = lam - E lam^3 / 3,
    C atan(phi) = C lam - C (1 + E) lam^3 / 3, sin(y) = y - y^3 / 6."""
    return C - (C * (1 + E) / 3 + C ** 3 / 6) * lam2


def magic_contact(prog: Program, tag: str, mu: sp.Expr, shape: dict[str, sp.Expr], rolling_speed: sp.Expr,
                  w_lon: sp.Expr, w_lat: sp.Expr | None) -> Sliding:
    """The magic-formula law of one contact as program steps; shape: B, B_lat, C, E, v_low;
    rolling_speed = r theta_dot.  F_lon = -N dir_lon, F_lat = -N dir_lat (as Sliding)."""
    B, B_lat, C, E, v_low = (shape[k] for k in ("B", "B_lat", "C", "E", "v_low"))
    V_x = w_lon + rolling_speed  # the wheel centre's forward speed
    inv_ref = prog.let(f"inv_vref_{tag}", 1 / sp.sqrt(V_x ** 2 + v_low ** 2))  # 1 / V_ref
    s_x = prog.let(f"sx_{tag}", -B * w_lon * inv_ref)  # B kappa
    s_y = prog.let(f"sy_{tag}", -B_lat * w_lat * inv_ref) if w_lat is not None else sp.Integer(0)  # B_lat tan(alpha)
    lam2 = prog.let(f"lam2_{tag}", s_x ** 2 + s_y ** 2)
    lam = prog.let(f"lam_{tag}", sp.sqrt(sp.Max(lam2, LAM2_SERIES)))  # >= 1e-4: the exact branch never divides by 0
    phi = lam - E * (lam - sp.atan(lam))
    g = prog.let(f"g_{tag}", sp.Piecewise((g_series(lam2, C, E), lam2 < LAM2_SERIES),
                                          (sp.sin(C * sp.atan(phi)) / lam, True)))
    k = prog.let(f"k_{tag}", mu * g)
    # F_i = mu N g s_i = -N dir_i
    dir_lon = prog.let(f"mu_dir_lon_{tag}", -k * s_x)
    dir_lat = prog.let(f"mu_dir_lat_{tag}", -k * s_y) if w_lat is not None else sp.Integer(0)
    speed = sp.sqrt(w_lon ** 2 + (w_lat ** 2 if w_lat is not None else 0))  # reported only: never a guard
    return Sliding(speed, dir_lon, dir_lat)
