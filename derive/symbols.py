"""The symbols of the model: coordinates, velocities, inputs, forces, parameters.

Names follow the paper: q = (x_c, y_c, phi, theta_r, theta_l, rho_r, rho_l, zeta).
The runtime state is x = (q, v) with v = (xdot_c, ydot_c, phidot, thetadot_r,
thetadot_l): the rates of rho_r, rho_l and zeta are not independent (eqs. 2-4),
so they are computed, not stored, and can never drift from their definitions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from wmrgen.model_file import WHEEL_SUFFIX, WHEELS, ModelSpec

COORDINATES = ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta")
INDEPENDENT = COORDINATES[:5]  # the Lagrangian depends on these only
VELOCITY_LABELS = ("xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")
STATE_LABELS = COORDINATES + VELOCITY_LABELS
INPUT_LABELS = ("T_r", "T_l")

# LaTeX names for printing.
LATEX = {
    "x_c": r"x_c", "y_c": r"y_c", "phi": r"\varphi", "theta_r": r"\theta_r", "theta_l": r"\theta_l",
    "rho_r": r"\rho_r", "rho_l": r"\rho_l", "zeta": r"\zeta",
    "m_p": "m_p", "I_p": "I_p", "Delta": r"\Delta", "m_w": "m_w", "I_w": "I_w", "I_m": "I_m",
    "r": "r", "mu": r"\mu", "b": "b", "d": "d", "h": "h", "g": "g",
    "T_r": "T_R", "T_l": "T_L",
}

POSITIVE = {"m_p", "I_p", "m_w", "I_w", "I_m", "r", "b", "g"}
NONNEGATIVE = {"mu", "h"}


def _param_symbol(name: str) -> sp.Symbol:
    base = name.rsplit("_", 1)[0] if name.endswith(("_r", "_l")) else name
    if base in POSITIVE:
        return sp.Symbol(name, positive=True)
    if base in NONNEGATIVE:
        return sp.Symbol(name, nonnegative=True)
    return sp.Symbol(name, real=True)


def latex_name(name: str) -> str:
    if name in LATEX:
        return LATEX[name]
    for suffix, side in (("_r", "R"), ("_l", "L")):
        if name.endswith(suffix) and name[: -len(suffix)] in LATEX:
            base = LATEX[name[: -len(suffix)]]
            if "_" in base:
                main, sub = base.split("_", 1)
                return f"{main}_{{{sub},{side}}}"
            return f"{base}_{{{side}}}"
    return name


@dataclass
class Symbols:
    """Every symbol the derivation uses, for one model structure."""

    spec: ModelSpec
    q: list[sp.Symbol] = field(default_factory=list)
    qd: list[sp.Symbol] = field(default_factory=list)
    qdd: list[sp.Symbol] = field(default_factory=list)
    params: list[sp.Symbol] = field(default_factory=list)
    torques: list[sp.Symbol] = field(default_factory=list)

    def __post_init__(self):
        self.q = [sp.Symbol(n, real=True) for n in COORDINATES]
        self.qd = [sp.Symbol(f"{n}_d", real=True) for n in COORDINATES]
        self.qdd = [sp.Symbol(f"{n}_dd", real=True) for n in COORDINATES]
        self.params = [_param_symbol(n) for n in self.spec.symbols]
        self.torques = [sp.Symbol("T_r", real=True), sp.Symbol("T_l", real=True)]
        self.by_name = {s.name: s for s in self.params}
        # Contact force components in the body frame: longitudinal, lateral, normal.
        self.F_lo = {w: sp.Symbol(f"F_Lo{WHEEL_SUFFIX[w].upper()}", real=True) for w in WHEELS}
        self.F_la = {w: sp.Symbol(f"F_La{WHEEL_SUFFIX[w].upper()}", real=True) for w in WHEELS}
        self.N = {w: sp.Symbol(f"N_{WHEEL_SUFFIX[w]}", real=True) for w in WHEELS}

    def p(self, name: str) -> sp.Symbol:
        return self.by_name[name]

    def wheel(self, base: str, wheel: str) -> sp.Symbol:
        """Wheel property ``base`` of ``wheel``: a shared or a per-wheel symbol."""
        return self.by_name[self.spec.wheel_symbol(base, wheel)]

    @property
    def phi(self) -> sp.Symbol:
        return self.q[2]

    @property
    def v(self) -> list[sp.Symbol]:
        """Independent generalized velocities (xdot_c, ydot_c, phidot, thetadot_r, thetadot_l)."""
        return self.qd[:5]

    def equal_wheel_substitution(self) -> dict[sp.Symbol, sp.Symbol]:
        """Map per-wheel symbols onto shared ones (for the reduction check)."""
        sub = {}
        for base in self.spec.per_wheel:
            shared = _param_symbol(base)
            for w in WHEELS:
                sub[self.wheel(base, w)] = shared
        return sub

    def latex_names(self) -> dict[sp.Symbol, str]:
        names = {}
        for s in self.q:
            names[s] = latex_name(s.name)
        for s, c in zip(self.qd, self.q):
            names[s] = r"\dot{" + latex_name(c.name) + "}"
        for s, c in zip(self.qdd, self.q):
            names[s] = r"\ddot{" + latex_name(c.name) + "}"
        for s in self.params + self.torques:
            names[s] = latex_name(s.name)
        for w in WHEELS:
            side = WHEEL_SUFFIX[w].upper()
            names[self.F_lo[w]] = rf"F_{{Lo{side}}}"
            names[self.F_la[w]] = rf"F_{{La{side}}}"
            names[self.N[w]] = rf"N_{{{WHEEL_SUFFIX[w]}}}"
        return names
