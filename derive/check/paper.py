"""The paper's equations, transcribed exactly as printed -- slips included.

Source: Nandy, Shome, Somani, Tanmay, Chakraborty, Kumar, "Detailed Slip
Dynamics for Nonholonomic Mobile Robotic System".  Every expression is tagged
with its equation number.  Nothing here is corrected: check.py compares these
with the first-principles derivation and reports every difference.

The paper uses the lumped constants of eq. (9):
m = m_p + 2 m_w,  I = I_p + m_p Delta^2 + 2 m_w (b^2 + d^2) + 2 I_m,
K = 2 m_w d - m_p Delta.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..model.symbols import Symbols

# The data of Sec. IV as printed (SI units); the lumped I = 5.716 kg m^2 stands for I_p, and
# mu is that of Cases I and III (0.7) or Case II (0.3).  Only to tell whether a model's
# numbers are the paper's (the report says so); the model's own numbers are in its file.
PRINTED_DATA = {"b": 0.207, "r": 0.096, "d": 0.116, "Delta": 0.020, "m_p": 34.648, "m_w": 1.556,
                "I_m": 0.0354, "I_w": 0.0708, "g": 9.8}
PRINTED_I = 5.716
PRINTED_MU = (0.7, 0.3)


def differences_from_printed(defaults: dict, lumped_I: float) -> list[str]:
    """The model's numbers that are not the paper's printed data, as 'name value (paper value)'."""
    out = [f"{k} {defaults[k]:g} (paper {v:g})" for k, v in PRINTED_DATA.items()
           if k in defaults and abs(defaults[k] - v) > 1e-9 * abs(v)]
    if round(lumped_I, 3) != PRINTED_I:
        out.append(f"I {lumped_I:.4g} (paper {PRINTED_I:g})")
    if "mu" in defaults and not any(abs(defaults["mu"] - m) <= 1e-12 for m in PRINTED_MU):
        out.append(f"mu {defaults['mu']:g} (paper {' or '.join(f'{m:g}' for m in PRINTED_MU)})")
    return out


@dataclass
class Paper:
    S: Symbols
    m: sp.Symbol
    I: sp.Symbol
    K: sp.Symbol
    lumped: dict  # m, I, K -> their eq. (9) definitions
    xp_d: sp.Symbol
    yp_d: sp.Symbol
    delta_d: dict  # slip symbols used in (25)-(29)
    eq: dict = field(default_factory=dict)  # tag -> expression / matrix / relation
    text: dict = field(default_factory=dict)  # tag -> the printed statement (for the report)


def transcribe(S: Symbols) -> Paper:
    x, y, phi, th_r, th_l, rho_r, rho_l, zeta = S.q
    xd, yd, phd, thd_r, thd_l, rhod_r, rhod_l, zetad = S.qd
    xdd, ydd, phdd, thdd_r, thdd_l, rhodd_r, rhodd_l, zetadd = S.qdd
    c, s = sp.cos(phi), sp.sin(phi)
    P = S.p
    m_p, I_p, Delta, m_w, I_w, I_m, r, b, d, h, mu, g = (P("m_p"), P("I_p"), P("Delta"), P("m_w"), P("I_w"),
                                                         P("I_m"), P("r"), P("b"), P("d"), P("h"), P("mu"), P("g"))
    m, I, K = sp.symbols("m I K", real=True)
    lumped = {m: m_p + 2 * m_w, I: I_p + m_p * Delta ** 2 + 2 * m_w * (b ** 2 + d ** 2) + 2 * I_m,
              K: 2 * m_w * d - m_p * Delta}
    xp_d, yp_d = sp.symbols("xdot_p ydot_p", real=True)
    F_LoR, F_LoL = S.F_lo["r"], S.F_lo["l"]
    F_LaR, F_LaL = S.F_la["r"], S.F_la["l"]
    N_r, N_l = S.N["r"], S.N["l"]
    T_r, T_l = S.torques
    dr, dl, zd = sp.symbols("deltadot_r deltadot_l zetadot", real=True)
    root_r, root_l = sp.sqrt(dr ** 2 + zd ** 2), sp.sqrt(dl ** 2 + zd ** 2)
    half = sp.Rational(1, 2)

    p = Paper(S, m, I, K, lumped, xp_d, yp_d, {"r": dr, "l": dl, "zeta": zd})
    e, t = p.eq, p.text

    # (1) longitudinal slip
    e["1r"] = r * thd_r - rhod_r
    e["1l"] = r * thd_l - rhod_l
    t["1r"] = r"\dot\delta_r = r\dot\theta_r - \dot\rho_r"
    t["1l"] = r"\dot\delta_l = r\dot\theta_l - \dot\rho_l"
    # (2)-(4) slip constraints: left-hand sides equal rhodot_r, rhodot_l, zetadot
    e["2"] = xd * c + yd * s + b * phd
    e["3"] = xd * c + yd * s - b * phd
    e["4"] = yd * c - xd * s - phd * d
    # (5) Lagrangian, body by body
    e["5"] = (half * m_p * (xp_d ** 2 + yp_d ** 2) + half * I_p * phd ** 2
              + half * m_w * (rhod_r ** 2 + zetad ** 2) + half * I_w * thd_r ** 2 + half * I_m * phd ** 2
              + half * m_w * (rhod_l ** 2 + zetad ** 2) + half * I_w * thd_l ** 2 + half * I_m * phd ** 2)
    # (6) platform mass-centre velocity, from x_p = x_c + Delta cos(phi), y_p = y_c + Delta sin(phi)
    e["6.xp"] = xd - phd * Delta * s
    e["6.yp"] = yd + phd * Delta * c
    e["6"] = xd ** 2 + yd ** 2 + Delta ** 2 * phd ** 2 - 2 * Delta * phd * (xd * s - yd * c)
    # (7)
    e["7"] = (half * m_p * (xd ** 2 + yd ** 2 + Delta ** 2 * phd ** 2 - 2 * Delta * phd * (xd * s - yd * c))
              + half * (I_p + 2 * I_m) * phd ** 2 + half * m_w * (rhod_r ** 2 + rhod_l ** 2 + 2 * zetad ** 2)
              + half * I_w * (thd_r ** 2 + thd_l ** 2))
    # (8)
    e["8.lhs"] = rhod_r ** 2 + rhod_l ** 2 + 2 * zetad ** 2
    e["8.rhs"] = (2 * xd ** 2 + 2 * yd ** 2 + 2 * b ** 2 * phd ** 2 + 2 * d ** 2 * phd ** 2
                  + 4 * d * phd * (xd * s - yd * c))
    # (9) both printed forms
    e["9.long"] = (half * m_p * (xd ** 2 + yd ** 2 + Delta ** 2 * phd ** 2 - 2 * Delta * phd * (xd * s - yd * c))
                   + m_w * (xd ** 2 + yd ** 2 + b ** 2 * phd ** 2 + d ** 2 * phd ** 2 + 2 * d * phd * (xd * s - yd * c))
                   + half * (I_p + 2 * I_m) * phd ** 2 + half * I_w * (thd_r ** 2 + thd_l ** 2))
    e["9"] = (half * m * (xd ** 2 + yd ** 2) + half * I_w * (thd_r ** 2 + thd_l ** 2) + half * I * phd ** 2
              + K * phd * (xd * s - yd * c))
    # (10)-(14) equations of motion, as lhs - rhs
    e["10"] = (m * xdd + K * (phdd * s + phd ** 2 * c)) - ((F_LoR + F_LoL) * c - (F_LaR + F_LaL) * s)
    e["11"] = (m * ydd - K * (phdd * c - phd ** 2 * s)) - ((F_LoR + F_LoL) * s + (F_LaR + F_LaL) * c)
    e["12"] = ((I * phdd + K * (xdd * s - ydd * c) + K * phd * (xd * c + yd * s))
               - ((F_LoR - F_LoL) * b - (F_LaR + F_LaL) * d))
    e["13"] = I_w * thdd_r - (T_r - r * F_LoR)
    e["14"] = I_w * thdd_l - (T_l - r * F_LoL)
    # (15)-(17) second-order slip kinematics (right-hand sides)
    e["15"] = xdd * c + ydd * s - (xd * s - yd * c) * phd + b * phdd
    e["16"] = xdd * c + ydd * s - (xd * s - yd * c) * phd - b * phdd
    e["17"] = -xdd * s + ydd * c - (xd * c + yd * s) * phd - d * phdd
    # (18) descriptor form M q'' + C = B T + F
    e["18.M"] = sp.Matrix([
        [m, 0, K * s, 0, 0, 0, 0, 0],
        [0, m, -K * c, 0, 0, 0, 0, 0],
        [K * s, -K * c, I, 0, 0, 0, 0, 0],
        [0, 0, 0, I_w, 0, 0, 0, 0],
        [0, 0, 0, 0, I_w, 0, 0, 0],
        [c, s, b, 0, 0, -1, 0, 0],
        [c, s, -b, 0, 0, 0, -1, 0],
        [-s, c, -d, 0, 0, 0, 0, -1],
    ])
    e["18.C"] = sp.Matrix([
        K * phd ** 2 * c, K * phd ** 2 * s, K * phd * (xd * c + yd * s), 0, 0,
        -(xd * s - yd * c) * phd, -(xd * s - yd * c) * phd, -(xd * c + yd * s) * phd,
    ])
    e["18.B"] = sp.Matrix([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1], [0, 0], [0, 0], [0, 0]])
    e["18.F"] = sp.Matrix([
        (F_LoR + F_LoL) * c - (F_LaR + F_LaL) * s,
        (F_LoR + F_LoL) * s + (F_LaR + F_LaL) * c,
        (F_LoR - F_LoL) * b + (F_LaR + F_LaL) * d,
        -F_LoR * r, -F_LoL * r, 0, 0, 0,
    ])
    # (19)-(21) slip velocities
    e["19"] = r * thd_r - rhod_r
    e["20"] = r * thd_l - rhod_l
    e["21"] = yd * c - xd * s - phd * d
    # (25) Coulomb traction
    e["25.LoR"] = mu * N_r * (dr / root_r)
    e["25.LaR"] = mu * N_r * (zd / root_r)
    e["25.LoL"] = mu * N_l * (dl / root_l)
    e["25.LaL"] = mu * N_l * (zd / root_l)
    # (26) normal loads
    e["26.sum"] = (N_l + N_r) - m * g
    e["26.diff"] = (N_l - N_r) - (F_LaL + F_LaR) * h / b
    # (27)-(29)
    e["27"] = (mu * zd * m * g / 2 * (1 / root_r + 1 / root_l)
               - mu * zd * h / (2 * b) * (1 / root_r - 1 / root_l))
    e["28"] = mu / 2 * (dr / root_r) * (m * g - h / b * (F_LaL + F_LaR))
    e["29"] = mu / 2 * (dl / root_l) * (m * g + h / b * (F_LaL + F_LaR))
    # (31)-(33) rolling without slipping, as lhs - rhs
    e["31"] = (xd * c + yd * s + b * phd) - r * thd_r
    e["32"] = (xd * c + yd * s - b * phd) - r * thd_l
    e["33"] = yd * c - xd * s - phd * d
    # Friction limit of the no-slip model (printed without a number, after eq. 33)
    e["limit.demand"] = sp.sqrt((F_LoR + F_LoL) ** 2 + (F_LaR + F_LaL) ** 2)
    e["limit.bound"] = mu * m * g
    # No-slip system matrices (printed after eq. 33; the F vector is tagged "(32)" again)
    e["ns.unknowns"] = ["x_c", "y_c", "phi", "theta_r", "theta_l", "F_LaR", "F_LaL", "F_LaR + F_LaL"]
    e["ns.M"] = sp.Matrix([
        [m, 0, K * s, 0, 0, -c, -c, s],
        [0, m, -K * c, 0, 0, -s, -s, -c],
        [K * s, -K * c, I, 0, 0, -b, b, d],
        [0, 0, 0, I_w, 0, r, 0, 0],
        [0, 0, 0, 0, I_w, 0, r, 0],
        [c, s, b, -r, 0, 0, 0, 0],
        [c, s, -b, 0, -r, 0, 0, 0],
        [-s, c, -d, 0, 0, 0, 0, 0],
    ])
    e["ns.C"] = sp.Matrix([
        K * phd ** 2 * c, K * phd ** 2 * s, K * phd * (xd * c + yd * s), 0, 0,
        -(xd * s - yd * c) * phd, -(xd * s - yd * c) * phd, -(xd * c + yd * s) * phd,
    ])
    e["ns.B"] = e["18.B"]
    e["ns.F"] = sp.zeros(8, 1)
    return p
