"""The model of one contact mode as CasADi symbols and expressions, for optimal control.

``export_model()`` returns an ``OcpModel`` whose fields follow acados' ``AcadosModel``
(``name``, ``x``, ``xdot``, ``u``, ``z``, ``p``, ``f_expl_expr``, ``f_impl_expr``,
``x_labels``, ``u_labels``), so that

    om = export_model("paper", mode="slip", traction="smooth")
    am = AcadosModel()
    for key, value in om.acados_fields().items():
        setattr(am, key, value)

works as it is (``tests/test_ocp_acados.py`` checks the conventions: valid symbols,
column vectors, ``xdot`` shaped like ``x``, ``f_impl_expr`` with nx + nz rows equal to
``xdot - f_expl_expr`` on its first nx rows, constraint expressions in x, u, z, p only).

The friction cones come with the model, in forms an NLP solver can use
(``OcpModel.friction_cones()``):

* ``cone_sq``     = (mu N)^2 - F_Lo^2 - F_La^2           [N^2]  polynomial in the forces;
* ``cone_margin`` = mu N - sqrt(F_Lo^2 + F_La^2 + delta^2) [N]   C-infinity for delta > 0,
  concave in the forces; ``cone_margin >= 0`` implies |F| <= mu N (it is conservative by
  delta^2 / (2 mu N) at the cone: 1.8e-6 N for delta = 0.01 N and mu N = 27.8 N).

per wheel, for every mode and both traction laws.  The generated switching functions
(``margin_lon_*``, ``margin_lateral``, ``margin_vehicle``) are the right *tests* for the
hybrid simulator, but not constraints: they contain |.|, sqrt(max(., 0)) and the norm
of a force that vanishes at rest, so their derivatives are NaN at rest and on the cone
(IPOPT stops with Invalid_Number_Detected).  ``cone_sq >= 0`` alone also admits
mu N < 0: pair it with N >= 0 (the ``normal_load`` output), which ``cone_margin >= 0``
implies.

**The lateral split.**  While both wheels of an axle roll, the rigid model fixes only
the axle's total lateral force F_La (one multiplier for one lateral constraint); how it
divides between the wheels is not determined by the dynamics.  The generated outputs
divide it in proportion to each wheel's remaining capacity (a rule with sqrt(max(.,0))),
which is the right split for a *test* but not differentiable.  Here the per-wheel
lateral forces of such wheels are free variables ``lat`` (algebraic decision variables
of the OCP, one per rolling wheel on an axle with several rolling wheels) with the
equality ``lat_balance`` = sum(lat) - F_La = 0.  Rolling is possible iff some split
keeps every wheel in its cone, which is exactly what the solver then searches for:
the feasible set is the one the generated test describes, and every constraint is
smooth.  (Eliminating one variable, lat_l = F_La - lat_r, is equivalent; the MPC in
``wmrgen.ocp.mpc`` does that because do-mpc has no equality path constraints.)  In
modes where one wheel of the axle rolls its lateral force is the axle's, and a sliding
wheel's force is the Coulomb law's, so those modes have no ``lat``.  A sliding wheel's
row is on its cone by the friction law (cone_sq = 0 up to rounding for Coulomb; inside
it for the smooth law), so it is reported but must not be imposed:
``cone_rolling`` marks the rows to constrain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..base.friction import DEFAULT as DEFAULT_LAW
from ..base.friction import laws
from ..model import TRACTIONS, Model
from ..validate import scalar

# AcadosModel attributes this export fills (acados_template/acados_model.py)
ACADOS_FIELDS = ("name", "x", "xdot", "u", "z", "p", "f_expl_expr", "f_impl_expr", "con_h_expr",
                 "x_labels", "u_labels")


@dataclass
class OcpModel:
    """One mode's dynamics and friction cones as CasADi SX expressions (``export_model`` builds
    it): the states x, inputs u, parameters p (default values ``p_default``), the explicit and
    implicit right-hand sides, the held rows' constraint forces z, the lateral forces lat of the
    cones, and their labels."""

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
    # the derivation's descriptor form M(q) vdot + C - B u - F(q, z) = 0 with the held rows'
    # acceleration constraints (generated <mode>_implicit; z are the same constraint forces)
    dae_residual_expr: ca.SX = field(repr=False, kw_only=True)
    # friction cones (module docstring)
    lat: ca.SX = field(repr=False, kw_only=True)
    lat_labels: list[str] = field(default_factory=list)
    cone_labels: list[str] = field(default_factory=list)
    cone_rolling: tuple[bool, ...] = ()
    cone_sq_expr: ca.SX = field(repr=False, kw_only=True)
    cone_margin_expr: ca.SX = field(repr=False, kw_only=True)
    lat_balance_expr: ca.SX = field(repr=False, kw_only=True)
    lat_balance_labels: list[str] = field(default_factory=list)
    normal_load_expr: ca.SX = field(repr=False, kw_only=True)
    limit_expr: ca.SX = field(repr=False, kw_only=True)
    lateral_total_expr: ca.SX = field(repr=False, kw_only=True)
    cone_delta: float = 0.01

    # --- functions -----------------------------------------------------------------------
    def f_expl(self) -> ca.Function:
        """f(x, u, p) as a CasADi Function (for integrators or Opti)."""
        return ca.Function(f"{self.name}_f", [self.x, self.u, self.p], [self.f_expl_expr], ["x", "u", "p"], ["xdot"])

    def f_impl(self) -> ca.Function:
        """f_impl(xdot, x, u, z, p) (acados' implicit form) as a CasADi Function."""
        return ca.Function(f"{self.name}_f_impl", [self.xdot, self.x, self.u, self.z, self.p], [self.f_impl_expr],
                           ["xdot", "x", "u", "z", "p"], ["f_impl"])

    def outputs(self) -> ca.Function:
        """Forces, loads, friction margins, slip velocities of this mode, as a Function of (x, u, p)."""
        m = self.model
        key = self.mode if self.traction == "coulomb" else "slip_smooth"
        res = m.function(f"{key}_outputs").call(_args(m, self.traction, self.x, self.u, self.p))
        return ca.Function(f"{self.name}_outputs", [self.x, self.u, self.p], list(res.values()),
                           ["x", "u", "p"], list(res.keys()))

    def friction_cones(self) -> ca.Function:
        """(x, u, p, lat) -> cone_sq [N^2], cone_margin [N] (one row per wheel, ``cone_labels``),
        lat_balance [N] (one row per axle with a free split; = 0 when the split is valid),
        normal_load [N], limit = mu N [N].  ``lat`` has ``len(lat_labels)`` entries (none in
        modes without a free split)."""
        return ca.Function(f"{self.name}_friction_cones", [self.x, self.u, self.p, self.lat],
                           [self.cone_sq_expr, self.cone_margin_expr, self.lat_balance_expr,
                            self.normal_load_expr, self.limit_expr],
                           ["x", "u", "p", "lat"], ["cone_sq", "cone_margin", "lat_balance", "normal_load", "limit"])

    def lat_guess(self) -> ca.Function:
        """(x, u, p) -> a split of each axle's lateral force in proportion to the wheels'
        friction limits mu N (a smooth first guess for ``lat``; it satisfies lat_balance)."""
        return ca.Function(f"{self.name}_lat_guess", [self.x, self.u, self.p], [self._lat_guess_expr],
                           ["x", "u", "p"], ["lat"])

    def cone_scale(self, p=None) -> np.ndarray:
        """The friction limits mu N per wheel [N] at rest (x = 0, u = 0): the natural scale of
        the cone forces (divide cone_sq by its square, cone_margin and lat by it)."""
        p = self.p_default if p is None else np.asarray(p, float)
        f = ca.Function("limit", [self.x, self.u, self.p], [self.limit_expr])
        return np.array(f(np.zeros(self.x.numel()), np.zeros(self.u.numel()), p)).ravel()

    # --- acados ----------------------------------------------------------------------------
    def acados_fields(self, cones: bool = True) -> dict:
        """The AcadosModel attributes (``ACADOS_FIELDS``) of this model.  With cones=True and
        rolling wheels, ``con_h_expr`` holds the rolling wheels' ``cone_margin`` rows and the
        ``lat_balance`` rows (bounds: ``con_h_bounds()``), and the free lateral forces are
        appended to u (an acados constraint sees x, u, z, p only)."""
        rows = [k for k, r in enumerate(self.cone_rolling) if r]
        fields = {"name": self.name, "x": self.x, "xdot": self.xdot, "u": self.u, "z": self.z, "p": self.p,
                  "f_expl_expr": self.f_expl_expr, "f_impl_expr": self.f_impl_expr, "con_h_expr": None,
                  "x_labels": list(self.x_labels), "u_labels": list(self.u_labels)}
        if cones and rows:
            fields["u"] = ca.vertcat(self.u, self.lat)
            fields["u_labels"] = list(self.u_labels) + list(self.lat_labels)
            fields["con_h_expr"] = ca.vertcat(self.cone_margin_expr[rows], self.lat_balance_expr)
        return fields

    def con_h_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lh, uh) for ``acados_fields()["con_h_expr"]``: margins >= 0, balances = 0."""
        n_c, n_b = sum(self.cone_rolling), self.lat_balance_expr.numel()
        return np.zeros(n_c + n_b), np.r_[np.full(n_c, np.inf), np.zeros(n_b)]

    # (set in export_model)
    _lat_guess_expr: ca.SX = field(repr=False, kw_only=True)


def _args(m: Model, traction: str, x, u, p) -> dict:
    npar = len(m.parameter_names)
    args = {"x": x, "u": u, "p": p[:npar]}
    if traction == "smooth":
        args["eps"] = p[npar]
    return args


def wheel_axles(m: Model) -> dict[str, str]:
    """wheel -> axle, from the model structure recorded in the manifest (a model whose
    manifest has no structure has one lateral contact row, which every wheel shares)."""
    wheels = list(m.manifest["wheels"])
    spec = m.manifest.get("model", {}).get("structure", {})
    listed: dict[str | None, Any] = {w.get("name"): w.get("axle") for w in spec.get("wheels", [])
                                     if isinstance(w, dict)}
    if all(listed.get(w) for w in wheels):
        return {w: listed[w] for w in wheels}
    lat_rows = [r for r in m.manifest["contact_rows"] if r.startswith("lat_")]
    if len(lat_rows) != 1:
        raise InputError(f"model {m.name!r}: cannot tell which wheel is on which axle (lateral rows {lat_rows})")
    return {w: lat_rows[0][4:] for w in wheels}


def _cones(m: Model, mode: str, key: str, args: dict, delta: float):
    fname = f"{key}_outputs"
    out = m.function(fname).call(args)
    lab = {k: m.labels(fname, k) for k in ("traction", "friction", "normal_load", "contact_force")}
    rows = list(m.manifest["contact_rows"])
    wheels = list(m.manifest["wheels"])
    rolling = set(m.manifest["modes"][mode]["rolling"])
    axle_of = wheel_axles(m)
    axles = list(dict.fromkeys(axle_of[w] for w in wheels))
    split = [a for a in axles if sum(1 for w in wheels if axle_of[w] == a and w in rolling) >= 2]
    lat_wheels = [w for w in wheels if w in rolling and axle_of[w] in split]
    lat = ca.SX.sym("lat", len(lat_wheels))

    def pick(output, label):
        return out[output][lab[output].index(label)]

    sq, margin, loads, limits = [], [], [], []
    for w in wheels:
        f_lo = pick("traction", f"F_Lo{w.upper()}")
        f_la = lat[lat_wheels.index(w)] if w in lat_wheels else pick("traction", f"F_La{w.upper()}")
        limit = pick("friction", f"limit_{w}")
        sq.append(limit ** 2 - f_lo ** 2 - f_la ** 2)
        margin.append(limit - ca.sqrt(f_lo ** 2 + f_la ** 2 + delta ** 2))
        loads.append(pick("normal_load", f"N_{w}"))
        limits.append(limit)
    totals = {a: out["contact_force"][rows.index(f"lat_{a}")] for a in split}
    balance = [sum(lat[lat_wheels.index(w)] for w in lat_wheels if axle_of[w] == a) - totals[a] for a in split]
    guess = []
    for w in lat_wheels:
        mates = [v for v in lat_wheels if axle_of[v] == axle_of[w]]
        guess.append(totals[axle_of[w]] * limits[wheels.index(w)] / sum(limits[wheels.index(v)] for v in mates))
    total_all = ca.vertcat(*totals.values()) if totals else ca.SX(0, 1)
    return dict(lat=lat, lat_labels=[f"F_La{w.upper()}" for w in lat_wheels],
                cone_labels=[f"cone_{w}" for w in wheels], cone_rolling=tuple(w in rolling for w in wheels),
                cone_sq_expr=ca.vertcat(*sq), cone_margin_expr=ca.vertcat(*margin),
                lat_balance_expr=ca.vertcat(*balance) if balance else ca.SX(0, 1),
                lat_balance_labels=[f"lat_balance_{a}" for a in split],
                normal_load_expr=ca.vertcat(*loads), limit_expr=ca.vertcat(*limits),
                lateral_total_expr=total_all,
                _lat_guess_expr=ca.vertcat(*guess) if guess else ca.SX(0, 1))


def export_model(model: str | Model = "paper", mode: str | None = None, traction: str = "coulomb",
                 eps: float = 0.01, cone_delta: float = 0.01, p=None, **param_overrides) -> OcpModel:
    """The dynamics of one mode, and its friction cones, as symbolic CasADi expressions.

    model: a Model or a model's name; mode: one of its modes (default: the one in which every
    wheel rolls, ``Model.all_roll``); p (a parameter vector) and
    param_overrides by name (``mu=0.3``) set ``p_default``, checked as Model.parameters
    checks them; p stays a symbol of the expressions.

    traction="smooth" (slip mode only) replaces the Coulomb direction ``w/|w|`` by
    ``w/sqrt(|w|^2 + eps^2)``, differentiable everywhere; eps [m/s] is then the last
    entry of p (default value ``eps``).  cone_delta [N] is the smoothing force of
    ``cone_margin``.

    z (modes that hold contact rows) are the constraint forces of the held rows
    (``z_labels``), defined by the algebraic rows of f_impl_expr = [xdot - f_expl(x, u, p);
    z - Lambda(x, u, p)] (index 1).  The derivation's own descriptor form, in which z
    enter the Euler-Lagrange rows, is ``dae_residual_expr`` (same z)."""
    m = model if isinstance(model, Model) else Model(model)
    if mode is None:
        if m.all_roll is None:
            raise InputError(f"model {m.name} has no mode in which every wheel rolls: name one of its modes "
                             f"({', '.join(m.modes)})")
        mode = m.all_roll
    if mode not in m.modes:  # (the model's own modes: any wheel list)
        raise InputError(f"unknown mode {mode!r}; modes: {', '.join(m.modes)}")
    if traction not in TRACTIONS:
        raise InputError(f"unknown traction {traction!r}; choose from {', '.join(TRACTIONS)}")
    if traction == "smooth" and mode != "slip":
        raise InputError("the smooth traction law is a variant of the slip mode (mode='slip')")
    if traction == "smooth":  # slip_smooth is regularized Coulomb: refused where that is not the model's law
        wheel_laws = sorted({w["friction"]["law"] if isinstance(w.get("friction"), dict) else DEFAULT_LAW
                       for w in m.manifest["model"].get("structure", {}).get("wheels", [])})
        known = laws()
        other = [n for n in wheel_laws if n not in known or not known[n].regularized_coulomb]
        if other:
            raise InputError(f"model {m.name} has {other[0]} friction, which the regularized Coulomb law of "
                             f"traction='smooth' would replace: export its own law (mode='slip', "
                             f"traction='coulomb')")
    p_values = m.parameters(p, **param_overrides)
    eps = scalar(eps, "eps (smoothing speed, m/s)", minimum=0.0, exclusive=True)
    cone_delta = scalar(cone_delta, "cone_delta (smoothing force, N)", minimum=0.0, exclusive=True)
    key = mode if traction == "coulomb" else "slip_smooth"
    nx, nu = len(m.state_labels), len(m.input_labels)
    x, u, xdot = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xdot", nx)
    p_labels = list(m.parameter_names) + (["eps"] if traction == "smooth" else [])
    p = ca.SX.sym("p", len(p_labels))
    args = _args(m, traction, x, u, p)
    f_expl = m.function(f"{key}_rhs").call(args)["xdot"]
    imp = m.function(f"{key}_implicit")
    has_z = "z" in imp.name_in()
    z = ca.SX.sym("z", imp.size1_in(imp.index_in("z"))) if has_z else ca.SX.sym("z", 0)
    iargs = dict(args, xdot=xdot)
    if has_z:
        iargs["z"] = z
    dae = imp.call(iargs)["residual"]
    z_labels = m.labels(f"{key}_constraint_forces", "constraint_force") if has_z else []
    if has_z:
        lam = m.function(f"{key}_constraint_forces").call(args)["constraint_force"]
        f_impl = ca.vertcat(xdot - f_expl, z - lam)
    else:
        f_impl = xdot - f_expl
    p_default = np.concatenate([p_values, [eps] if traction == "smooth" else []])
    cones = _cones(m, mode, key, args, cone_delta)
    return OcpModel(f"wmrgen_{m.name}_{key}", mode, traction, x, u, p, xdot, z, f_expl, f_impl,
                    list(m.state_labels), list(m.input_labels), p_labels, list(z_labels), p_default, m,
                    dae_residual_expr=dae, cone_delta=cone_delta, **cones)
