"""Closed-loop nonlinear MPC with do-mpc on the generated no-slip model; the hybrid simulator is the plant.

Why do-mpc (and not rockit): do-mpc takes a CasADi model as it is (a discrete-time SX
model: our RK4 step of the generated right-hand side), has time-varying parameters
(the reference and the online friction estimate enter through ``set_tvp_fun`` without
rebuilding the NLP), soft nonlinear constraints (``set_nl_cons(..., soft_constraint=True)``:
the cones stay feasible when the measured state already violates them) and warm starts
IPOPT with the previous primal and dual solution on every ``make_step``.  rockit would
serve for the transcription too, but its strength is the problem specification
(free end time, stage/point constraints, several transcriptions); a fixed-horizon
tracking MPC with changing parameters is do-mpc's home ground.

The controllers (``make_controller``):

* **slip-aware**: the no-slip model with the per-wheel squared friction cones
  (``OcpModel.cone_sq_expr``; the lateral split as an extra input, the last wheel's
  share eliminated because do-mpc has no equality path constraints) evaluated with the
  friction coefficient mu_hat of an online estimator (a time-varying parameter);
* **slip-unaware**: the same no-slip model and cost, no friction limits.

Both predict with the states the pose needs (``reduced_indices``: x, y, phi, the three
platform velocities and the two wheel rates), one RK4 step per 50 ms interval, and
warm start IPOPT from the previous solution shifted by one interval (do-mpc's own warm
start is the unshifted previous solution).  The slip-aware cones have a friction reserve
(radius (1 - reserve) mu_hat N) and shrink by ``backoff`` more while the plant slides:
planning on the cone itself leaves the plant on the knife edge, and a sliding wheel grips
again only if the torques leave it friction to spare.  The IPOPT settings that make a
step fast (``make_controller``): the adaptive barrier update, tol 1e-5, a small initial
barrier and bound push for the warm start; ``benchmarks/bench_ocp.py`` compares them with
IPOPT's defaults.

The plant (``run_closed_loop``): ``wmrgen.Simulator.run`` one control interval at a time,
with x0 = the previous end state, constant torques, and the friction coefficient of the
patch under the robot's reference point at the start of the interval (the simulator
takes a time-varying parameter only segment by segment; the robot moves at most a few
cm per interval).  The contact mode at an interval boundary is *not* carried over: every
interval starts with the simulator's own mode selection from the state (as at any switch:
the mode holding the most contacts whose stick is consistent -- a wheel that slides
faster than the seed speed keeps sliding, a rolling wheel whose constraint forces leave
the cone, e.g. because the torques or mu just changed, starts to slide).
``ClosedLoop.boundary_mode_changes`` counts the boundaries where that selection differs
from the mode the previous interval ended in (it may: torques jump at boundaries).

The controllers get the state measured exactly (full state feedback), mapped onto the
no-slip model's manifold with the generated mass-metric projection ``velocity_reset``
(the rolling state closest in kinetic energy) when the plant slides.

The friction estimate (``FrictionEstimator``) uses only the measured states and the
applied torques.  While the wheels roll, mu is not observable (the no-slip dynamics do
not depend on it): rolling proves only mu >= |F| / N of the forces used, and after
``hold`` seconds without a slip the estimate recovers towards its prior
(multiplicatively, time constant ``recovery``).  At a slip onset the friction the state
needed exceeded mu N: mu_hat <= the friction used at the start of the interval.  While a
wheel slides, mu is observable: it is fitted by a 1-D least squares of the interval's end
velocities predicted with the sliding mode the slip velocities indicate (a log grid of mu
refined by golden sections; mu values for which the predicted slip reverses within the
interval are excluded, as the Coulomb prediction is not valid there and fits anything;
a fit is taken only if it explains the velocity change to 1 %; the range of mu stays
below the model's parameter condition, where the slip-mode load transfer is singular).
It is deliberately minimal and lives here rather than in ``wmrgen.estimation`` (whose
``SlipEKF`` estimates from encoders and an IMU and is being reworked by its owner).
"""

from __future__ import annotations

import math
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
from .transcription import POSE, reduced_indices, rk4


def _do_mpc():
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features (ONNX, opcua, torch)
            import do_mpc
    except ImportError:  # pragma: no cover - depends on the installation
        raise InputError("wmrgen.ocp.mpc needs do-mpc (pip install do-mpc==5.1.2)") from None
    return do_mpc


# --------------------------------------------------------------------------------------
# Scenario: a reference path and friction patches
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Reference:
    """A straight line, a circular arc (left for angle > 0), a straight line, from the
    origin heading along x, traversed with a trapezoidal speed profile (rest to rest).
    ``__call__(t)`` -> (x, y, phi) of the reference point at time t [m, m, rad]."""
    straight1: float = 1.0
    radius: float = 0.8
    angle: float = math.pi / 2
    straight2: float = 1.2
    speed: float = 0.6
    accel: float = 0.5

    @property
    def length(self) -> float:
        return self.straight1 + self.radius * abs(self.angle) + self.straight2

    @property
    def duration(self) -> float:
        v, a, L = self.speed, self.accel, self.length
        return L / v + v / a if L > v * v / a else 2 * math.sqrt(L / a)

    def distance(self, t: float) -> float:
        v, a, L, T = self.speed, self.accel, self.length, self.duration
        t = min(max(t, 0.0), T)
        vp = min(v, math.sqrt(a * L))
        t1 = vp / a
        if t < t1:
            return 0.5 * a * t * t
        if t < T - t1:
            return 0.5 * a * t1 * t1 + vp * (t - t1)
        return L - 0.5 * a * (T - t) ** 2

    def pose(self, s: float) -> tuple[float, float, float]:
        """The pose at arc length s along the path."""
        s = min(max(s, 0.0), self.length)
        R, th = self.radius, self.angle
        sign = 1.0 if th >= 0 else -1.0
        if s <= self.straight1:
            return s, 0.0, 0.0
        arc = R * abs(th)
        if s <= self.straight1 + arc:
            a = (s - self.straight1) / R
            return self.straight1 + R * math.sin(a), sign * R * (1 - math.cos(a)), sign * a
        x1, y1 = self.straight1 + R * math.sin(abs(th)), sign * R * (1 - math.cos(abs(th)))
        d = s - self.straight1 - arc
        return x1 + d * math.cos(th), y1 + d * math.sin(th), th

    def __call__(self, t: float) -> tuple[float, float, float]:
        return self.pose(self.distance(t))


@dataclass(frozen=True)
class Patch:
    """A rectangle [x0, x1] x [y0, y1] of the floor with friction coefficient mu."""
    x0: float
    x1: float
    y0: float
    y1: float
    mu: float

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Floor:
    """The friction coefficient under the robot's reference point: `mu` except on the patches."""
    mu: float
    patches: tuple[Patch, ...] = ()

    def __call__(self, x: float, y: float) -> float:
        for patch in self.patches:
            if patch.contains(x, y):
                return patch.mu
        return self.mu


# --------------------------------------------------------------------------------------
# Friction estimation from measured states
# --------------------------------------------------------------------------------------
def friction_symbols(m: Model) -> list[str]:
    """The parameter names of the wheels' friction coefficients that act while sliding (the
    manifest's roles): a wheel's one coefficient mu, or its kinetic one mu_k."""
    names = [n for n in m.friction_parameters() if m.friction_kind(n) in ("mu", "mu_k")]
    if not names:
        raise InputError(f"model {m.name!r} has no friction coefficient parameter")
    return names


def mu_limit(m: Model, p) -> float:
    """The largest friction coefficient the model's generated parameter condition admits
    (``parameter_check``: mu h / b < 1 for the paper's load transfer), by bisection; inf if the
    model has no such condition."""
    if "parameter_check" not in m.manifest["functions"]:
        return math.inf
    f = m.function("parameter_check")

    def ok(mu):
        return float(np.array(f(with_mu(m, p, mu))).min()) > 0

    lo, hi = 1e-6, 1.0
    while ok(hi):
        lo, hi = hi, 2 * hi
        if hi > 1e6:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def with_mu(m: Model, p, mu):
    """p (numeric) with every wheel's friction coefficient replaced by `mu` (number or SX)."""
    idx = [m.parameter_names.index(n) for n in friction_symbols(m)]
    if isinstance(mu, (ca.SX, ca.MX)):
        out = ca.SX(ca.DM(np.asarray(p, float))) if isinstance(mu, ca.SX) else ca.MX(ca.DM(np.asarray(p, float)))
        for i in idx:
            out[i] = mu
        return out
    q = np.array(p, float)
    q[idx] = mu
    return q


class FrictionEstimator:
    """mu_hat from measured states and applied torques (module docstring).

    prior: the estimate with no evidence [-]; hold: how long [s] after the last slip the
    estimate is kept before it may recover; recovery: the time constant [s] of the
    (multiplicative) recovery towards the prior while rolling; v_detect: slip speed [m/s]
    taken as sliding; bounds: the range of mu_hat."""

    def __init__(self, model: Model, prior: float, hold: float = 1.0, recovery: float = 2.0,
                 v_detect: float = 1e-4, bounds=(0.01, 2.0), substeps: int = 10):
        if model.all_roll is None:
            raise InputError(f"model {model.name!r} has no mode in which every wheel rolls; the estimator needs one")
        self.model = model
        self.prior = scalar(prior, "prior", minimum=0, exclusive=True)
        self.hold = scalar(hold, "hold", minimum=0)
        self.recovery = scalar(recovery, "recovery", minimum=0, exclusive=True)
        self.v_detect = scalar(v_detect, "v_detect", minimum=0, exclusive=True)
        self.bounds = (scalar(bounds[0], "bounds[0]", minimum=0, exclusive=True), scalar(bounds[1], "bounds[1]"))
        self.mu_hat = self.prior
        self.substeps = int(substeps)
        self.p = model.parameters()
        cap = mu_limit(model, self.p)
        if self.bounds[1] >= cap:
            # above it the slip-mode load transfer (eq. 26) is singular: predictions are meaningless
            self.bounds = (self.bounds[0], 0.98 * cap)
        self._grid = np.geomspace(self.bounds[0], self.bounds[1], 61)
        self.fit_tol = 0.01  # a fit is accepted if it explains the velocity change to 1 %
        self.last_fit: tuple[float, float, float] | None = None  # (mu, its misfit, the velocity change)
        self.since_slip = math.inf
        self._slip = model.function("slip_velocities")
        self._fit: dict = {}
        nx, nu = len(model.state_labels), len(model.input_labels)
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        rolling = f"{model.all_roll}_outputs"
        o = model.function(rolling).call({"x": x, "u": u, "p": ca.DM(self.p)})
        fl = model.labels(rolling, "friction")
        nl = model.labels(rolling, "normal_load")
        # friction used per wheel (generated demand over load; smooth enough to evaluate, not to differentiate)
        used = [o["friction"][fl.index(f"demand_{w}")] / o["normal_load"][nl.index(f"N_{w}")]
                for w in model.manifest["wheels"]]
        self._used = ca.Function("used", [x, u], [ca.vertcat(*used)])
        self.history: list[tuple[str, float]] = []

    def sliding_mode(self, x) -> str | None:
        """The mode the slip velocities of x indicate (None: rolling)."""
        s = np.array(self._slip(x, self.p)).ravel()
        wheels = list(self.model.manifest["wheels"])
        lat = abs(s[len(wheels):]).max(initial=0.0) > self.v_detect
        sliding = {w for k, w in enumerate(wheels) if abs(s[k]) > self.v_detect}
        if not sliding and not lat:
            return None
        for name, spec in self.model.manifest["modes"].items():
            if set(spec["sliding"]) == (set(wheels) if lat else sliding) and bool(spec["lateral_slides"]) == lat:
                return name
        return next(n for n, spec in self.model.manifest["modes"].items() if not spec["rolling"])

    def _fitter(self, mode: str, dt: float):
        """(x, u, mu) -> the end velocities of `substeps` RK4 steps of `mode`, and the smallest
        product of any slip velocity with its initial value along the steps (< 0: the predicted
        slip reverses, where the Coulomb prediction is not valid and must not be fitted)."""
        key = (mode, dt)
        if key not in self._fit:
            m = self.model
            nx, nu = len(m.state_labels), len(m.input_labels)
            x, u, mu = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("mu")
            p = with_mu(m, self.p, mu)
            f = m.function(f"{mode}_rhs")
            s0 = self._slip(x, p)
            worst, xe = ca.inf, x
            for _ in range(self.substeps):
                xe = rk4(lambda xx, uu: f(xx, uu, p), xe, u, dt / self.substeps)
                worst = ca.fmin(worst, ca.mmin(self._slip(xe, p) * s0 + 1e-12 * (s0 == 0)))
            rows = [k for k, lab in enumerate(m.state_labels) if "dot" in lab]  # velocities carry the forces
            one = ca.Function("fit", [x, u, mu], [xe[rows], worst])
            self._fit[key] = {"one": one, "map": one.map(len(self._grid))}, rows
        return self._fit[key]

    def update(self, x_prev, u, x_next, dt: float) -> float:
        """One control interval: returns the new mu_hat."""
        x_prev, x_next = np.asarray(x_prev, float), np.asarray(x_next, float)
        was, now = self.sliding_mode(x_prev), self.sliding_mode(x_next)
        lo, hi = self.bounds
        if now is None:
            # rolling proves mu >= the friction used; after `hold`, recover towards the prior
            used = float(np.array(self._used(x_next, u)).max())
            self.since_slip += dt
            mu = self.mu_hat
            if self.since_slip > self.hold:
                mu = min(self.prior, mu * math.exp(dt / self.recovery))
            self.mu_hat = min(max(mu, used, lo), hi)
            event = "rolling"
        elif was is None:
            # onset: rolling needed more than mu N somewhere in the interval
            used = float(np.array(self._used(x_prev, u)).max())
            self.mu_hat = min(max(min(self.mu_hat, used), lo), hi)
            self.since_slip = 0.0
            event = "onset"
        elif was != now:
            # the sliding mode changed inside the interval: no single mode to fit; hold
            self.since_slip = 0.0
            event = "mode change"
        else:
            # mu is observable while sliding: 1-D least squares of the interval's end velocities
            # predicted with the sliding mode, minimised over a log grid of mu and refined by
            # golden sections (the residual is not smooth in mu when a slip reverses in the interval)
            fit, rows = self._fitter(now, dt)
            grid = self._grid
            pred, valid = (np.array(v) for v in fit["map"](x_prev, u, grid.reshape(1, -1)))
            cost = ((pred - x_next[rows][:, None]) ** 2).sum(axis=0)
            cost[valid.ravel() <= 0] = np.inf
            change = float(np.sum((x_next[rows] - x_prev[rows]) ** 2))
            self.since_slip = 0.0
            if not np.isfinite(cost).any():
                event = f"no fit ({now})"
            else:
                k = int(np.argmin(cost))
                a_, b_ = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]

                def c(mu):
                    out, ok = fit["one"](x_prev, u, mu)
                    if float(ok) <= 0:
                        return math.inf
                    r = np.array(out).ravel() - x_next[rows]
                    return float(r @ r)

                g = (math.sqrt(5) - 1) / 2
                c1, c2 = b_ - g * (b_ - a_), a_ + g * (b_ - a_)
                f1, f2 = c(c1), c(c2)
                for _ in range(25):
                    if f1 < f2:
                        b_, c2, f2 = c2, c1, f1
                        c1 = b_ - g * (b_ - a_)
                        f1 = c(c1)
                    else:
                        a_, c1, f1 = c1, c2, f2
                        c2 = a_ + g * (b_ - a_)
                        f2 = c(c2)
                best = 0.5 * (a_ + b_)
                self.last_fit = (best, c(best), change)
                if c(best) <= self.fit_tol ** 2 * max(change, 1e-12):
                    self.mu_hat = min(max(best, lo), hi)
                    event = f"fit ({now})"
                else:
                    event = f"no fit ({now})"  # the sliding mode does not explain the interval: hold
        self.history.append((event, self.mu_hat))
        return self.mu_hat


# --------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------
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


def make_controller(model: str | Model = "paper", *, aware: bool, reference: Reference | None = None,
                    dt: float = 0.05, horizon: int = 20, torque_max: float = 5.0, mu_hat: float = 0.5,
                    reserve: float = 0.15, weights: dict | None = None, ipopt: dict | None = None,
                    nlpsol: dict | None = None, shift: bool = True, order: int = 4,
                    backoff: float = 0.4) -> Controller:
    """A do-mpc MPC tracking `reference` (module docstring).  weights: position [1/m^2],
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
    w = {"position": 40.0, "heading": 4.0, "rate": 0.02, "torque": 0.002, "terminal": 5.0, "cone": 1e3}
    if weights:
        unknown = set(weights) - set(w)
        if unknown:
            raise InputError(f"weights: unknown keys {sorted(unknown)}; keys: {', '.join(w)}")
        w.update({k: scalar(v, f"weights[{k}]", minimum=0) for k, v in weights.items()})
    om = export_model(m, mode=m.all_roll)
    rates = [f"thetadot_{wh}" for wh in m.manifest["wheels"]]
    keep = reduced_indices(om, keep=(*POSE, *rates))
    ns, nu, nl = len(keep), len(om.u_labels), om.lat.numel()
    lab = [om.x_labels[k] for k in keep]

    dm = do_mpc.model.Model("discrete", "SX")
    s = dm.set_variable("_x", "s", shape=(ns, 1))
    T = dm.set_variable("_u", "T", shape=(nu, 1))
    n_free = nl - om.lat_balance_expr.numel() if aware else 0
    L = dm.set_variable("_u", "lat", shape=(n_free, 1)) if n_free else None
    ref = dm.set_variable("_tvp", "ref", shape=(3, 1))
    mu = dm.set_variable("_tvp", "mu", shape=(1, 1))
    p_nom = m.parameters()
    p_sym = with_mu(m, p_nom, mu)
    full = ca.SX(ca.DM.zeros(len(om.x_labels)))
    for i, k in enumerate(keep):
        full[k] = s[i]
    f = ca.Function("f", [om.x, om.u, om.p], [om.f_expl_expr])
    sx, ux = ca.SX.sym("sx", ns), ca.SX.sym("ux", nu)
    full_s = ca.SX(ca.DM.zeros(len(om.x_labels)))
    for i, k in enumerate(keep):
        full_s[k] = sx[i]
    fr = ca.Function("fr", [sx, ux], [f(full_s, ux, p_nom)[keep]])  # no-slip dynamics do not depend on mu
    if order not in (1, 2, 4):
        raise InputError(f"order must be 1, 2 or 4, got {order!r}")
    dm.set_rhs("s", rk4(fr, s, T, dt) if order == 4 else _rk_low(fr, s, T, dt, order))
    ix, iy, ip = (lab.index(k) for k in POSE)
    dphi = s[ip] - ref[2]
    err = w["position"] * ((s[ix] - ref[0]) ** 2 + (s[iy] - ref[1]) ** 2) + w["heading"] * 2 * (1 - ca.cos(dphi))
    dm.set_expression("tracking", err)
    dm.setup()

    mpc = do_mpc.controller.MPC(dm)
    mpc.settings.n_horizon = horizon
    mpc.settings.t_step = dt
    mpc.settings.store_full_solution = False
    mpc.settings.store_lagr_multiplier = False
    mpc.settings.store_solver_stats = ["success", "t_wall_total", "iter_count"]
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "record_time": True, "expand": True,
            "ipopt.max_iter": 60, "ipopt.tol": 1e-5, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 3,
            "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3, "ipopt.mu_strategy": "adaptive",
            "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6}
    opts.update({f"ipopt.{k}": v for k, v in (ipopt or {}).items()})
    opts.update(nlpsol or {})
    mpc.settings.nlpsol_opts = opts
    lterm = dm.aux["tracking"] + w["torque"] * ca.sumsqr(T)
    mpc.set_objective(mterm=w["terminal"] * dm.aux["tracking"], lterm=lterm)
    mpc.set_rterm(T=w["rate"])
    mpc.bounds["lower", "_u", "T"] = -torque_max
    mpc.bounds["upper", "_u", "T"] = torque_max
    if aware:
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
        mpc.set_nl_cons("cones", used, ub=(1.0 - reserve) ** 2, soft_constraint=True,
                        penalty_term_cons=w["cone"])
        if n_free:
            mpc.scaling["_u", "lat"] = static
    backoff = scalar(backoff, "backoff", minimum=0, maximum=0.99)
    ctrl = Controller(mpc, aware, om, keep, dt, horizon, reference, float(mu_hat), n_free, backoff=backoff,
                      mu_used=float(mu_hat))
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
    mpc.setup()
    mpc.x0 = np.zeros(ns)
    mpc.set_initial_guess()
    if shift:
        # warm start shifted by one interval: stage k starts from the previous solution's k + 1
        ox = mpc.opt_x_num
        blocks = [[ox.f["_x", k, 0, -1] for k in range(horizon + 1)], [ox.f["_u", k, 0] for k in range(horizon)]]
        if mpc.n_eps:
            blocks.append([ox.f["_eps", k, 0] for k in range(horizon)])
        src = np.arange(ox.shape[0])
        for blk in blocks:
            for k in range(len(blk) - 1):
                src[blk[k]] = blk[k + 1]
        ctrl._shift = src
    return ctrl


def _rk_low(f, x, u, h, order):
    k1 = f(x, u)
    if order == 1:
        return x + h * k1
    return x + h / 2 * (k1 + f(x + h * k1, u))


# --------------------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------------------
@dataclass
class ClosedLoop:
    """One closed-loop run: per control interval k (start times t[k]), torques U[k], the mu
    under the robot mu_plant[k], the estimate mu_hat[k] and the mu of the controller's cones
    mu_cone[k] (mu_hat less the backoff while sliding; nan for the slip-unaware controller),
    the end state X[k + 1]; the plant's fine trajectory (t_fine, x_fine, mode_fine)."""
    name: str
    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    mu_plant: np.ndarray
    mu_hat: np.ndarray
    mu_cone: np.ndarray
    ref: np.ndarray
    t_fine: np.ndarray
    x_fine: np.ndarray
    mode_fine: np.ndarray
    time_slipping: float
    slip_intervals: int
    boundary_mode_changes: int
    solve_times: np.ndarray
    step_times: np.ndarray
    iterations: np.ndarray
    statuses: list

    def tracking_error(self) -> np.ndarray:
        """|C - C_ref| [m] at the interval boundaries."""
        return np.hypot(self.X[:, 0] - self.ref[:, 0], self.X[:, 1] - self.ref[:, 1])

    def summary(self) -> dict:
        e = self.tracking_error()
        return {"rms_error_m": float(np.sqrt(np.mean(e ** 2))), "max_error_m": float(e.max()),
                "final_error_m": float(e[-1]), "time_slipping_s": self.time_slipping,
                "median_solve_ms": float(1e3 * np.median(self.solve_times)),
                "max_solve_ms": float(1e3 * np.max(self.solve_times)),
                "median_step_ms": float(1e3 * np.median(self.step_times)),
                "max_step_ms": float(1e3 * np.max(self.step_times)),
                "median_iterations": float(np.median(self.iterations)),
                "not_converged": sum(1 for s in self.statuses if s not in ("Solve_Succeeded",
                                                                           "Solved_To_Acceptable_Level"))}


def run_closed_loop(controller: Controller, floor: Floor, t_end: float, estimator: FrictionEstimator | None = None,
                    simulator=None, name: str = "") -> ClosedLoop:
    """Run the plant (wmrgen.Simulator, one control interval per run) under `controller`
    from rest at the origin for t_end seconds; the estimator (if any) updates mu_hat after
    every interval."""
    import wmrgen  # the public simulator API
    m = controller.om.model
    sim = simulator if simulator is not None else wmrgen.Simulator(m)
    dt = controller.dt
    steps = round(scalar(t_end, "t_end", minimum=0, exclusive=True) / dt)
    nx = len(m.state_labels)
    ix, iy = m.state_labels.index("x_c"), m.state_labels.index("y_c")
    x = np.zeros(nx)
    X, U, mus, muh, muc, refs = [x.copy()], [], [], [], [], [controller.reference(0.0)]
    tf, xf, mf = [np.zeros(1)], [x[None, :]], [np.array([m.all_roll])]
    slipping, slip_int, changes, last_mode = 0.0, 0, 0, None
    for k in range(steps):
        t = k * dt
        if estimator is not None:
            u = controller.step(x, t, estimator.mu_hat, estimator.sliding_mode(x) is not None)
        else:
            u = controller.step(x, t)
        mu_k = floor(x[ix], x[iy])
        res = sim.run(x0=x, torques=wmrgen.Constant(float(u[0]), float(u[1])), t_end=dt, mu=mu_k)
        modes = np.asarray(res.mode).astype(str)
        if last_mode is not None and modes[0] != last_mode:
            changes += 1
        last_mode = modes[-1]
        tim = res.time_in_mode()
        s = sum(v for mode, v in tim.items() if str(mode) != m.all_roll)
        slipping += s
        slip_int += s > 0
        x_next = np.asarray(res.x[-1], float)
        if estimator is not None:
            estimator.update(x, u, x_next, dt)
        tf.append(t + np.asarray(res.t)[1:])
        xf.append(np.asarray(res.x)[1:])
        mf.append(modes[1:])
        x = x_next
        X.append(x.copy())
        U.append(u)
        mus.append(mu_k)
        muh.append(controller.mu_hat if estimator is not None else np.nan)
        muc.append(controller.mu_used if controller.aware else np.nan)
        refs.append(controller.reference((k + 1) * dt))
    return ClosedLoop(name, dt * np.arange(steps + 1), np.array(X), np.array(U), np.array(mus), np.array(muh),
                      np.array(muc), np.array(refs), np.concatenate(tf), np.concatenate(xf), np.concatenate(mf),
                      float(slipping), int(slip_int), changes, np.array(controller.solve_times),
                      np.array(controller.step_times), np.array(controller.iterations), list(controller.statuses))
