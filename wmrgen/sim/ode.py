"""The right-hand side the Python routes integrate, as CasADi expressions.

y = (x, W_torque, W_ground): the mode's generated ``<mode>_rhs_power`` with the torque
law in t (and x, for a feedback law), plus the drift correction gamma (P(x) - x) of the
rows the mode holds (P: the generated ``velocity_reset`` onto those rows at zero slip).
The correction is zero on the constraint manifold, so exact solutions are unchanged;
it makes integration errors in the held slip velocities decay at the rate gamma.  (The
C core applies the same decay as its exact flow after each step.)
"""

from __future__ import annotations

import casadi as ca

from ..model import Model
from ..torques import TorqueLaw
from .spec import Mode


def rhs_expressions(model: Model, mode: Mode, law: TorqueLaw, gamma: float, t: ca.SX, x: ca.SX,
                    p: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(xdot with the drift correction, power) at (t, x, p) as SX."""
    u = law.expression(t, x)
    xdot, power = model.function(f"{mode.name}_rhs_power")(x, u, p)
    if mode.held and gamma > 0:
        nr = model.function("velocity_reset").size1_in(1)
        select = ca.DM([1.0 if k in mode.held else 0.0 for k in range(nr)])
        x_proj = model.function("velocity_reset")(x, select, ca.DM.zeros(nr), p)[0]
        xdot = xdot + gamma * (x_proj - x)
    return xdot, power


def rhs_function(model: Model, mode: Mode, law: TorqueLaw, gamma: float) -> ca.Function:
    """f(t, y, p) -> ydot for y = (x, the two work integrals)."""
    nx, npar = len(model.state_labels), len(model.parameter_names)
    t, y, p = ca.SX.sym("t"), ca.SX.sym("y", nx + 2), ca.SX.sym("p", npar)
    xdot, power = rhs_expressions(model, mode, law, gamma, t, y[:nx], p)
    return ca.Function(f"rhs_{mode.name}", [t, y, p], [ca.vertcat(xdot, power)], ["t", "y", "p"], ["ydot"])
