"""The model as CasADi symbols and expressions for optimal control.

`export_model()` returns what acados' AcadosModel and CasADi Opti users
expect: symbols x, u, p, xdot (and z for modes with constraint forces),
the explicit right-hand side f_expl_expr, the implicit residual f_impl_expr,
and labels.  Example with acados:

    om = export_model("paper", mode="slip", traction="smooth")
    am = AcadosModel(); am.name = om.name
    am.x, am.u, am.p, am.xdot, am.z = om.x, om.u, om.p, om.xdot, om.z
    am.f_expl_expr, am.f_impl_expr = om.f_expl_expr, om.f_impl_expr
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import InputError
from .model import MODES, TRACTIONS, Model
from .validate import scalar


@dataclass
class OcpModel:
    name: str
    mode: str
    traction: str
    x: ca.SX
    u: ca.SX
    p: ca.SX
    xdot: ca.SX
    z: ca.SX
    f_expl_expr: ca.SX
    f_impl_expr: ca.SX
    x_labels: list[str]
    u_labels: list[str]
    p_labels: list[str]
    z_labels: list[str]
    p_default: np.ndarray
    model: Model = field(repr=False)

    def f_expl(self) -> ca.Function:
        """f(x, u, p) as a CasADi Function (for integrators or Opti)."""
        return ca.Function(f"{self.name}_f", [self.x, self.u, self.p], [self.f_expl_expr], ["x", "u", "p"], ["xdot"])

    def outputs(self) -> ca.Function:
        """Forces, loads, friction margins, slip velocities of this mode, as a Function of (x, u, p)."""
        m = self.model
        mode = "slip" if self.mode == "slip" else self.mode
        f = m.function(f"{mode}_outputs") if self.traction == "coulomb" else m.function("slip_smooth_outputs")
        args = {"x": self.x, "u": self.u, "p": self.p[: len(m.parameter_names)]}
        if self.traction == "smooth":
            args["eps"] = self.p[-1]
        res = f.call(args)
        return ca.Function(f"{self.name}_outputs", [self.x, self.u, self.p], list(res.values()),
                           ["x", "u", "p"], list(res.keys()))


def export_model(model: str | Model = "paper", mode: str = "noslip", traction: str = "coulomb",
                 eps: float = 0.01) -> OcpModel:
    """The dynamics of one mode as symbolic CasADi expressions.

    traction="smooth" (slip mode only) replaces the Coulomb direction w/|w| by
    w/sqrt(|w|^2 + eps^2), differentiable everywhere; eps [m/s] is then the last
    entry of p (default value ``eps``)."""
    m = model if isinstance(model, Model) else Model(model)
    if mode not in MODES:
        raise InputError(f"unknown mode {mode!r}; modes: {', '.join(MODES)}")
    if traction not in TRACTIONS:
        raise InputError(f"unknown traction {traction!r}; choose from {', '.join(TRACTIONS)}")
    if traction == "smooth" and mode != "slip":
        raise InputError("the smooth traction law is a variant of the slip mode (mode='slip')")
    eps = scalar(eps, "eps (smoothing speed, m/s)", minimum=0.0, exclusive=True)
    key = mode if traction == "coulomb" else "slip_smooth"
    nx, nu, npar = len(m.state_labels), len(m.input_labels), len(m.parameter_names)
    x, u, xdot = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xdot", nx)
    p_labels = list(m.parameter_names) + (["eps"] if traction == "smooth" else [])
    p = ca.SX.sym("p", len(p_labels))
    args = {"x": x, "u": u, "p": p[:npar]}
    if traction == "smooth":
        args["eps"] = p[npar]
    f_expl = m.function(f"{key}_rhs").call(args)["xdot"]
    imp = m.function(f"{key}_implicit")
    has_z = "z" in imp.name_in()
    z = ca.SX.sym("z", imp.size1_in(imp.index_in("z"))) if has_z else ca.SX.sym("z", 0)
    iargs = dict(args, xdot=xdot)
    if has_z:
        iargs["z"] = z
    f_impl = imp.call(iargs)["residual"]
    z_labels = m.labels(f"{key}_constraint_forces", "constraint_force") if has_z else []
    p_default = np.concatenate([m.parameters(), [eps] if traction == "smooth" else []])
    return OcpModel(f"wmrgen_{m.name}_{key}", mode, traction, x, u, p, xdot, z, f_expl, f_impl,
                    list(m.state_labels), list(m.input_labels), p_labels, z_labels, p_default, m)
