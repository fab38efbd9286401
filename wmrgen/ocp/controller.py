"""The MPC controllers: a do-mpc MPC on the reduced no-slip model, slip-aware or slip-unaware
(``wmrgen.ocp.mpc`` describes both and why do-mpc)."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..model import Model
from ..validate import scalar
from .export import OcpModel, export_model
from .friction_estimate import with_mu
from .scenario import Reference
from .transcription import POSE, reduced_indices, rk4


def _do_mpc():
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features (ONNX, opcua, torch)
            import do_mpc
    except ImportError:  # pragma: no cover - depends on the installation
        raise InputError("wmrgen.ocp.mpc needs do-mpc (pip install do-mpc==5.1.2)") from None
    return do_mpc


@dataclass
class Controller:
    """A do-mpc MPC on the reduced no-slip model."""
    mpc: Any  # do_mpc.controller.MPC (do-mpc has no type information)
    aware: bool
    om: OcpModel
    keep: list[int]
    dt: float
    horizon: int
    reference: Reference
    mu_hat: float
    n_lat: int
    solve_times: list = field(default_factory=list)
    step_times: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    statuses: list = field(default_factory=list)
    t: float = 0.0
    backoff: float = 0.0
    mu_used: float = 0.0
    _shift: np.ndarray | None = field(default=None, repr=False)

    def measured(self, x) -> np.ndarray:
        """The plant state mapped onto the no-slip manifold (mass-metric projection), reduced."""
        m = self.om.model
        held = m.manifest["modes"][m.all_roll]["held_rows"]
        select = [1.0 if k in held else 0.0 for k in range(len(m.manifest["contact_rows"]))]
        xp = np.array(m.function("velocity_reset")(x, select, np.zeros(len(select)), m.parameters())[0]).ravel()
        return xp[self.keep]

    def step(self, x, t: float, mu_hat: float | None = None, sliding: bool = False) -> np.ndarray:
        """Torques for plant state x (full) at time t.  mu_hat: the friction estimate; sliding:
        the plant slides now (the slip-aware cones shrink by ``backoff`` to let the wheels grip)."""
        if mu_hat is not None:
            self.mu_hat = float(mu_hat)
        self.mu_used = self.mu_hat * (1.0 - self.backoff if sliding else 1.0)
        self.t = float(t)
        s = self.measured(x)
        started = time.perf_counter()
        if self._shift is not None and self.mpc.flags["initial_run"]:
            self.mpc.opt_x_num.master = ca.DM(np.array(self.mpc.opt_x_num.master).ravel()[self._shift])
        u = np.array(self.mpc.make_step(s.reshape(-1, 1))).ravel()
        self.step_times.append(time.perf_counter() - started)
        st = self.mpc.solver_stats
        self.solve_times.append(float(st.get("t_wall_total", np.nan)))
        self.iterations.append(int(st.get("iter_count", -1)))
        self.statuses.append(str(st.get("return_status", "")))
        return u[: len(self.om.u_labels)]



WEIGHTS = {"position": 40.0, "heading": 4.0, "rate": 0.02, "torque": 0.002, "terminal": 5.0, "cone": 1e3}


def make_controller(model: str | Model = "paper", *, aware: bool, reference: Reference | None = None,
                    dt: float = 0.05, horizon: int = 20, torque_max: float = 5.0, mu_hat: float = 0.5,
                    reserve: float = 0.15, weights: dict | None = None, ipopt: dict | None = None,
                    nlpsol: dict | None = None, shift: bool = True, order: int = 4,
                    backoff: float = 0.4) -> Controller:
    """A do-mpc MPC tracking `reference` (``wmrgen.ocp.mpc``).  weights: position [1/m^2],
    heading, torque rate [1/(N m)^2], torque [1/(N m)^2], terminal factor, cone softening
    penalty.  reserve: the slip-aware controller's friction reserve, a fraction (its cones have
    radius (1 - reserve) mu_hat N: planning on the cone itself leaves the plant on the knife
    edge, sliding at small slip speeds whenever the prediction is slightly off).  backoff: while
    the plant slides, the cones shrink by this fraction more (a sliding wheel grips again only
    if the torques leave it friction to spare: traction control).  ipopt:
    extra IPOPT options; nlpsol: extra options of casadi.nlpsol (e.g. jit).  shift: warm start
    from the previous solution shifted by one interval (else do-mpc's unshifted one).  order:
    the prediction's Runge-Kutta order per interval, 4 (classical RK4), 2 (Heun) or 1 (Euler)."""
    do_mpc = _do_mpc()
    m = model if isinstance(model, Model) else Model(model)
    dt = scalar(dt, "dt", minimum=0, exclusive=True)
    if not (isinstance(horizon, int) and horizon >= 1):
        raise InputError(f"horizon must be a positive integer, got {horizon!r}")
    torque_max = scalar(torque_max, "torque_max", minimum=0, exclusive=True)
    reserve = scalar(reserve, "reserve", minimum=0, maximum=0.99)
    mu_hat = scalar(mu_hat, "mu_hat", minimum=0, exclusive=True)
    reference = reference or Reference()
    w = dict(WEIGHTS)
    if weights:
        unknown = set(weights) - set(w)
        if unknown:
            raise InputError(f"weights: unknown keys {sorted(unknown)}; keys: {', '.join(w)}")
        w.update({k: scalar(v, f"weights[{k}]", minimum=0) for k, v in weights.items()})
    om = export_model(m, mode=m.all_roll)
    rates = [f"thetadot_{wh}" for wh in m.manifest["wheels"]]
    keep = reduced_indices(om, keep=(*POSE, *rates))
    n_free = om.lat.numel() - om.lat_balance_expr.numel() if aware else 0
    dm, T = _prediction_model(do_mpc, om, keep, n_free, dt, order, w)

    mpc = do_mpc.controller.MPC(dm)
    mpc.settings.n_horizon = horizon
    mpc.settings.t_step = dt
    mpc.settings.store_full_solution = False
    mpc.settings.store_lagr_multiplier = False
    mpc.settings.store_solver_stats = ["success", "t_wall_total", "iter_count"]
    mpc.settings.nlpsol_opts = _solver_options(ipopt, nlpsol)
    lterm = dm.aux["tracking"] + w["torque"] * ca.sumsqr(T)
    mpc.set_objective(mterm=w["terminal"] * dm.aux["tracking"], lterm=lterm)
    mpc.set_rterm(T=w["rate"])
    mpc.bounds["lower", "_u", "T"] = -torque_max
    mpc.bounds["upper", "_u", "T"] = torque_max
    if aware:
        _friction_cones(mpc, dm, om, keep, n_free, reserve, w["cone"])
    backoff = scalar(backoff, "backoff", minimum=0, maximum=0.99)
    ctrl = Controller(mpc, aware, om, keep, dt, horizon, reference, float(mu_hat), n_free, backoff=backoff,
                      mu_used=float(mu_hat))
    _time_varying_parameters(mpc, ctrl)
    mpc.setup()
    mpc.x0 = np.zeros(len(keep))
    mpc.set_initial_guess()
    if shift:
        ctrl._shift = _shifted_warm_start(mpc, horizon)
    return ctrl


def _prediction_model(do_mpc, om: OcpModel, keep: list[int], n_free: int, dt: float, order: int, w: dict):
    """The do-mpc model: the reduced no-slip state s, the torques T (and the free lateral
    shares lat of the slip-aware controller), the reference and mu as time-varying
    parameters; one Runge-Kutta step of `order` per interval; the tracking cost.  Returns
    the model and the torques' symbol."""
    m = om.model
    ns, nu = len(keep), len(om.u_labels)
    lab = [om.x_labels[k] for k in keep]
    dm = do_mpc.model.Model("discrete", "SX")
    s = dm.set_variable("_x", "s", shape=(ns, 1))
    T = dm.set_variable("_u", "T", shape=(nu, 1))
    if n_free:
        dm.set_variable("_u", "lat", shape=(n_free, 1))
    ref = dm.set_variable("_tvp", "ref", shape=(3, 1))
    dm.set_variable("_tvp", "mu", shape=(1, 1))
    f = ca.Function("f", [om.x, om.u, om.p], [om.f_expl_expr])
    sx, ux = ca.SX.sym("sx", ns), ca.SX.sym("ux", nu)
    full_s = ca.SX(ca.DM.zeros(len(om.x_labels)))
    for i, k in enumerate(keep):
        full_s[k] = sx[i]
    fr = ca.Function("fr", [sx, ux], [f(full_s, ux, m.parameters())[keep]])  # no-slip dynamics do not depend on mu
    if order not in (1, 2, 4):
        raise InputError(f"order must be 1, 2 or 4, got {order!r}")
    dm.set_rhs("s", rk4(fr, s, T, dt) if order == 4 else _rk_low(fr, s, T, dt, order))
    ix, iy, ip = (lab.index(k) for k in POSE)
    dphi = s[ip] - ref[2]
    err = w["position"] * ((s[ix] - ref[0]) ** 2 + (s[iy] - ref[1]) ** 2) + w["heading"] * 2 * (1 - ca.cos(dphi))
    dm.set_expression("tracking", err)
    dm.setup()
    return dm, T


def _solver_options(ipopt: dict | None, nlpsol: dict | None) -> dict:
    """casadi.nlpsol's options: the IPOPT settings that make a warm-started step fast (the
    adaptive barrier update, tol 1e-5, a small initial barrier and bound push), then the caller's."""
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "record_time": True, "expand": True,
            "ipopt.max_iter": 60, "ipopt.tol": 1e-5, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 3,
            "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3, "ipopt.mu_strategy": "adaptive",
            "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6}
    opts.update({f"ipopt.{k}": v for k, v in (ipopt or {}).items()})
    opts.update(nlpsol or {})
    return opts


def _friction_cones(mpc, dm, om: OcpModel, keep: list[int], n_free: int, reserve: float, penalty: float) -> None:
    """The slip-aware controller's soft per-wheel cones with mu = the time-varying parameter:
    |F|^2 <= ((1 - reserve) mu N)^2, the last wheel's lateral share eliminated by the balance."""
    m = om.model
    nl = om.lat.numel()
    p_nom = m.parameters()
    # after setup, do-mpc's own symbols stand for the variables
    s, T, mu = dm.x["s"], dm.u["T"], dm.tvp["mu"]
    L = dm.u["lat"] if n_free else None
    p_sym = with_mu(m, p_nom, mu)
    full = ca.SX(ca.DM.zeros(len(om.x_labels)))
    for i, k in enumerate(keep):
        full[k] = s[i]
    if om.lat_balance_expr.numel() > 1:
        raise InputError(f"model {m.name!r}: the MPC's split elimination supports one axle with a free split")
    lat = ca.SX(0, 1)
    if nl:
        # lat_last = F_La - sum(other shares): the balance is linear with unit coefficients
        bal = ca.Function("bal", [om.x, om.u, om.p, om.lat], [om.lat_balance_expr])
        parts = list(ca.vertsplit(L)) if L is not None else []  # (L is None where n_free == 0)
        lat = ca.vertcat(*parts, -bal(full, T, p_sym, ca.vertcat(*parts, ca.SX(0))))
    sq, _, _, _, lim = om.friction_cones()(full, T, p_sym, lat)
    rows = [k for k, r in enumerate(om.cone_rolling) if r]
    static = float(np.min(om.cone_scale(p_nom)))  # mu N at rest with the model's mu
    # |F|^2 / (mu_hat N)^2 <= (1 - reserve)^2: relative to the current limit, so that the
    # softening penalty weighs a violation alike whatever mu_hat is (lim > 0 while N > 0)
    used = 1.0 - sq[rows] / lim[rows] ** 2
    mpc.set_nl_cons("cones", used, ub=(1.0 - reserve) ** 2, soft_constraint=True, penalty_term_cons=penalty)
    if n_free:
        mpc.scaling["_u", "lat"] = static


def _time_varying_parameters(mpc, ctrl: Controller) -> None:
    """The reference over the horizon and the cones' mu (``Controller.mu_used``), read from the
    controller at every step."""
    horizon, dt, reference = ctrl.horizon, ctrl.dt, ctrl.reference
    tvp = mpc.get_tvp_template()
    # flat indices (struct indexing in Python costs ~0.1 ms per entry and step)
    ref_idx = np.array([tvp.f["_tvp", k, "ref"] for k in range(horizon + 1)])
    mu_idx = np.array([tvp.f["_tvp", k, "mu"] for k in range(horizon + 1)]).ravel()
    buf = np.zeros(tvp.shape[0])

    def tvp_fun(t_now):
        buf[ref_idx] = [reference(ctrl.t + k * dt) for k in range(horizon + 1)]
        buf[mu_idx] = ctrl.mu_used
        tvp.master = ca.DM(buf)
        return tvp

    mpc.set_tvp_fun(tvp_fun)


def _shifted_warm_start(mpc, horizon: int) -> np.ndarray:
    """Warm start shifted by one interval: stage k starts from the previous solution's k + 1
    (the source index of every entry of the primal vector)."""
    ox = mpc.opt_x_num
    blocks = [[ox.f["_x", k, 0, -1] for k in range(horizon + 1)], [ox.f["_u", k, 0] for k in range(horizon)]]
    if mpc.n_eps:
        blocks.append([ox.f["_eps", k, 0] for k in range(horizon)])
    src = np.arange(ox.shape[0])
    for blk in blocks:
        for k in range(len(blk) - 1):
            src[blk[k]] = blk[k + 1]
    return src


def _rk_low(f, x, u, h, order):
    k1 = f(x, u)
    if order == 1:
        return x + h * k1
    return x + h / 2 * (k1 + f(x + h * k1, u))
