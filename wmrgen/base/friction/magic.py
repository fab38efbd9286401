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
(1 < C < 2 and E < 1 -- E = 1 would cap phi and miss the peak -- are the law's conditions below,
checked at the file's numbers and by the generated magic_shape at run time.)

Low speed: below about v_low the reference speed is about v_low, so the law is a linear
damper F_lon ~ -(mu N B C / v_low) w_lon (laterally B_lat): at rest it is well defined and
smooth -- no stick phase, a single-mode model like the regularized Coulomb law.

At zero slip g is 0/0 analytically but even and smooth: for lam^2 below LAM2_SERIES the
Taylor form g = C - (C (1 + E) / 3 + C^3 / 6) lam^2 (+ O(lam^4)) is used, else the exact
form with lam = sqrt(max(lam^2, LAM2_SERIES)); neither branch can divide by zero (both
branches of an if_else are evaluated in CasADi and in C).
"""

from __future__ import annotations

from typing import Any

from ..fields import FieldSpec
from . import Condition, Contact, FrictionLaw, LawOps, Sliding

# below this lam^2 the Taylor form of g is used; its first neglected term is O(lam^4) = 1e-16
LAM2_SERIES = 1e-8


def g_series(lam2: Any, C: Any, E: Any) -> Any:
    """g(lam) = sin(C atan(phi(lam))) / lam to second order: phi = lam - E lam^3 / 3,
    C atan(phi) = C lam - C (1 + E) lam^3 / 3, sin(y) = y - y^3 / 6."""
    return C - (C * (1 + E) / 3 + C ** 3 / 6) * lam2


def magic_force(ops: LawOps, c: Contact) -> Sliding:
    B, B_lat, C, E, v_low = (c.shape[k] for k in ("B", "B_lat", "C", "E", "v_low"))
    tag, w_lon, w_lat = c.tag, c.w_lon, c.w_lat
    V_x = w_lon + c.rolling_speed  # the wheel centre's forward speed
    inv_ref = ops.let(f"inv_vref_{tag}", 1 / ops.sqrt(V_x ** 2 + v_low ** 2))  # 1 / V_ref
    s_x = ops.let(f"sx_{tag}", -B * w_lon * inv_ref)  # B kappa
    s_y = ops.let(f"sy_{tag}", -B_lat * w_lat * inv_ref) if w_lat is not None else ops.zero()  # B_lat tan(alpha)
    lam2 = ops.let(f"lam2_{tag}", s_x ** 2 + s_y ** 2)
    series = ops.number(LAM2_SERIES)
    lam = ops.let(f"lam_{tag}", ops.sqrt(ops.max(lam2, series)))  # >= 1e-4: the exact branch never divides by 0
    phi = lam - E * (lam - ops.atan(lam))
    g = ops.let(f"g_{tag}", ops.below(lam2, series, g_series(lam2, C, E), ops.sin(C * ops.atan(phi)) / lam))
    k = ops.let(f"k_{tag}", c.mu * g)
    # F_i = mu N g s_i = -N dir_i
    dir_lon = ops.let(f"mu_dir_lon_{tag}", -k * s_x)
    dir_lat = ops.let(f"mu_dir_lat_{tag}", -k * s_y) if w_lat is not None else ops.zero()
    speed = ops.sqrt(w_lon ** 2 + (w_lat ** 2 if w_lat is not None else 0))  # reported only: never a guard
    return Sliding(speed, dir_lon, dir_lat)


def _shape(key: str, rule: str, meaning: str) -> FieldSpec:
    return FieldSpec(key, "quantity", "m/s" if key == "v_low" else "1", rule, meaning=meaning)


# |F| = mu N sin(C atan(phi(lam))), phi = lam - E (lam - atan lam): for E < 1 phi rises from 0
# to infinity, so C atan(phi) runs over [0, C pi/2); it reaches pi/2 (the peak mu N) only if
# C > 1 and stays below pi (no reversal of the force: F . w <= 0) only if C < 2.  (E = 1 caps
# phi at pi/2 and the peak is missed unless C >= 1.565; E > 1 turns phi back.)
LAW = FrictionLaw(
    "magic", "a Pacejka-style magic-formula tyre: combined slip s = (B kappa, B_lat tan alpha), lam = |s|, "
             "|F| = mu N sin(C atan(lam - E (lam - atan lam))) along s (peak mu N); the practical slips "
             "kappa = -w_lon / V_ref, tan alpha = -w_lat / V_ref with the reference speed V_ref = sqrt(V_x^2 + "
             "v_low^2) (V_x the wheel centre's forward speed; below about v_low the law is a linear damper, so "
             "the robot at rest is well defined): no stick phase, a single-mode model",
    magic_force,
    fields=(_shape("B", "positive", "stiffness factor of the magic-formula law (longitudinal)"),
            _shape("B_lat", "positive", "lateral stiffness factor of the magic-formula law"),
            _shape("C", "positive", "shape factor of the magic-formula law (1 < C < 2)"),
            _shape("E", "finite", "curvature factor of the magic-formula law (E < 1)"),
            _shape("v_low", "positive", "low-speed reference speed of the magic-formula law")),
    defaults={"B_lat": "B"},
    single_mode=True,
    conditions=(Condition("C_above_1", "C", 1.0, None, "no peak"),
                Condition("C_below_2", "C", None, 2.0, "the force reverses at large slip"),
                Condition("E_below_1", "E", None, 1.0, "the force misses its peak or reverses at large slip"),
                Condition("B_positive", "B", 0.0, None, "no slip stiffness"),
                Condition("B_lat_positive", "B_lat", 0.0, None, "no lateral slip stiffness"),
                Condition("v_low_positive", "v_low", 0.0, None, "the reference speed can vanish at rest")),
    regularized_coulomb=False,
    mode_doc="every wheel slips with the magic-formula tyre law mu N sin(C atan(lam - E (lam - atan lam))) (a "
             "single-mode model)",
)
