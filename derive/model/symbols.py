"""The SymPy symbols of a model: coordinates, velocities, inputs, forces, parameters.

Names come from the model file.  With the paper's robot (wheels r and l on one axle)
they are the paper's: q = (x_c, y_c, phi, theta_r, theta_l, rho_r, rho_l, zeta).  In
general q = (x_c, y_c, phi, theta_<w>..., rho_<w>..., zeta_<axle>...) and the state
is x = (q, xdot_c, ydot_c, phidot, thetadot_<w>...): the rates of rho and zeta are
not independent (eqs. 2-4), so they are computed, not stored, and can never drift
from their definitions.
"""

from __future__ import annotations

import sympy as sp

from wmrgen.base.expressions import Quantity
from wmrgen.base.spec import ModelSpec

# LaTeX names of the paper's symbols (others print as they are written).
LATEX = {
    "x_c": r"x_c", "y_c": r"y_c", "phi": r"\varphi", "zeta": r"\zeta",
    "m_p": "m_p", "I_p": "I_p", "Delta": r"\Delta", "m_w": "m_w", "I_w": "I_w", "I_m": "I_m",
    "r": "r", "mu": r"\mu", "b": "b", "d": "d", "h": "h", "g": "g",
}
_GREEK = {"theta": r"\theta", "rho": r"\rho", "zeta": r"\zeta", "mu": r"\mu", "phi": r"\varphi"}


def _param_symbol(name: str, rule: str) -> sp.Symbol:
    if rule == "positive":
        return sp.Symbol(name, positive=True)
    if rule == "nonnegative":
        return sp.Symbol(name, nonnegative=True)
    return sp.Symbol(name, real=True)


def latex_name(name: str) -> str:
    if name in LATEX:
        return LATEX[name]
    base, _, sub = name.partition("_")
    if base in _GREEK and sub:
        return f"{_GREEK[base]}_{{{sub}}}"
    if base == "T" and sub:
        return f"T_{{{sub.upper()}}}"
    return name


class Symbols:
    """Every symbol the derivation uses, for one model structure."""

    def __init__(self, spec: ModelSpec):
        self.spec = spec
        self.q = [sp.Symbol(n, real=True) for n in spec.coordinates]
        self.qd = [sp.Symbol(f"{n}_d", real=True) for n in spec.coordinates]
        self.qdd = [sp.Symbol(f"{n}_dd", real=True) for n in spec.coordinates]
        self.coord = dict(zip(spec.coordinates, self.q))
        self.params = [_param_symbol(p.symbol, p.rule) for p in spec.parameters]
        self.by_name = {s.name: s for s in self.params}
        # The mechanics sees the wheel torques T_<w> of the driven wheels; the inputs are those
        # torques or, for a wheel with a motor, its voltage V_<w> (drive_torque: T in the inputs).
        self.torques = [sp.Symbol(f"T_{w.name}", real=True) for w in spec.driven]
        self.inputs = [sp.Symbol(n, real=True) for n in spec.input_labels]
        self.torque = {w.name: sp.Symbol(f"T_{w.name}", real=True) if w.driven else sp.Integer(0)
                       for w in spec.wheels}
        # A shared drive (spec.drives): one input for several wheels -- its torque split
        # equally, or its voltage on every wheel's motor.
        input_of = {wn: (u, len(wheels)) for u, (_, _, wheels) in zip(self.inputs, spec.inputs) for wn in wheels}
        self.drive_torque = {}
        for t, w in zip(self.torques, spec.driven):
            u, shared = input_of[w.name]
            self.drive_torque[t] = self.motor_torque(w.name, u) if spec.motor(w.name) else \
                (u if shared == 1 else u / shared)
        # The currents of motors with an inductance are states: L di/dt = V - R i - k_e n thetadot.
        self.currents = [sp.Symbol(n, real=True) for n in spec.currents]
        self.current_rate = {}
        for i, m in zip(self.currents, spec.inductive_motors):
            V = input_of[m.wheel][0]
            k_e, R, n, L = (self.expr(q) for q in (m.back_emf_constant, m.resistance, m.gear_ratio, m.inductance))
            self.current_rate[i] = (V - R * i - k_e * n * self.theta(m.wheel)[1]) / L
        # Ground forces on the wheels in the body frame (longitudinal, lateral) and the
        # normal loads of every load-carrying contact; castor forces along body x, y.
        self.F_lo = {w.name: sp.Symbol(f"F_Lo{w.name.upper()}", real=True) for w in spec.wheels}
        self.F_la = {w.name: sp.Symbol(f"F_La{w.name.upper()}", real=True) for w in spec.wheels}
        self.F_cx = {c.name: sp.Symbol(f"F_x{c.name}", real=True) for c in spec.loaded_castors}
        self.F_cy = {c.name: sp.Symbol(f"F_y{c.name}", real=True) for c in spec.loaded_castors}
        self.N = {n: sp.Symbol(f"N_{n}", real=True)
                  for n in [w.name for w in spec.wheels] + [c.name for c in spec.loaded_castors]}

    def motor_torque(self, wheel: str, V: sp.Symbol) -> sp.Expr:
        """The torque of a wheel's DC motor through its gearbox, T = eta n k_t i: with an
        inductance the current i is the state i_<motor>; without, it is quasi-static,
        i = (V - k_e n thetadot) / R.  thetadot is the wheel's spin relative to the platform
        (the rotor turns at n thetadot in its stator)."""
        m = self.spec.motor(wheel)
        assert m is not None, f"wheel {wheel!r} has no motor"  # called for the wheels of motors only
        k_t, k_e, R, n, eta = (self.expr(q) for q in (m.torque_constant, m.back_emf_constant, m.resistance,
                                                      m.gear_ratio, m.efficiency))
        if m.inductance is not None:
            return eta * n * k_t * sp.Symbol(self.spec.current_label(m), real=True)
        return eta * n * k_t * (V - k_e * n * self.theta(wheel)[1]) / R

    @property
    def x(self) -> list[sp.Symbol]:
        """The state (q, v, i): coordinates, velocities, motor currents (spec.state_labels)."""
        return list(self.q) + list(self.v) + list(self.currents)

    # ---- lookups --------------------------------------------------------------------
    def p(self, name: str) -> sp.Symbol:
        return self.by_name[name]

    def expr(self, q: Quantity | None, default=0) -> sp.Expr:
        """A model-file quantity as a SymPy expression in the parameters."""
        if q is None:
            return sp.sympify(default)
        return _tree(q.tree, self.by_name)

    @property
    def phi(self) -> sp.Symbol:
        return self.q[2]

    @property
    def n_wheels(self) -> int:
        return len(self.spec.wheels)

    @property
    def v(self) -> list[sp.Symbol]:
        """Independent generalized velocities (xdot_c, ydot_c, phidot, thetadot_<w>...)."""
        return self.qd[:3 + self.n_wheels]

    @property
    def n_v(self) -> int:
        return 3 + self.n_wheels

    def theta(self, wheel: str) -> tuple[sp.Symbol, sp.Symbol]:
        """(theta, theta_dot) of a wheel."""
        k = 3 + [w.name for w in self.spec.wheels].index(wheel)
        return self.q[k], self.qd[k]

    def latex_names(self) -> dict[sp.Symbol, str]:
        names = {}
        for s in self.q:
            names[s] = latex_name(s.name)
        for s, c in zip(self.qd, self.q):
            names[s] = r"\dot{" + latex_name(c.name) + "}"
        for s, c in zip(self.qdd, self.q):
            names[s] = r"\ddot{" + latex_name(c.name) + "}"
        for s in self.params + self.torques + self.inputs:
            names[s] = latex_name(s.name)
        for w in self.spec.wheels:
            side = w.name.upper()
            names[self.F_lo[w.name]] = rf"F_{{Lo{side}}}"
            names[self.F_la[w.name]] = rf"F_{{La{side}}}"
        for n, s in self.N.items():
            names[s] = rf"N_{{{n}}}"
        return names


def _tree(t: tuple, params: dict[str, sp.Symbol]) -> sp.Expr:
    kind = t[0]
    if kind == "num":
        v = t[1]
        return sp.Integer(int(v)) if float(v).is_integer() else sp.Float(v)
    if kind == "par":
        return params[t[1]]
    if kind == "neg":
        return -_tree(t[1], params)
    if kind == "sqrt":
        return sp.sqrt(_tree(t[1], params))
    a, b = _tree(t[1], params), _tree(t[2], params)
    return {"+": a + b, "-": a - b, "*": a * b, "/": a / b, "**": a ** b}[kind]
