"""State and friction estimation from wheel encoders and an IMU (extended Kalman filter).

Sensors (``MEASUREMENT_LABELS``): the two wheel-encoder speeds thetadot_r,
thetadot_l [rad/s], the gyro's yaw rate phidot [rad/s], and the accelerometer's
body-frame acceleration of the reference point C, (a_lon, a_lat) [m/s^2]: the
world acceleration (xddot_c, yddot_c) of the mode's right-hand side rotated into
the body frame (planar motion; the IMU sits at C, gravity is vertical).

``SlipEKF`` estimates the 13 states and chosen parameters (by default the
friction coefficient(s) mu) with the generated Jacobians (``Model.linearize``:
df/dx and df/dp).  The contact mode is unknown to the filter: each step it
predicts with every mode, scores the innovation of each (Gaussian
log-likelihood, slip modes penalised by ``slip_penalty``), and updates with the
most likely one; that choice is its slip detection.  Each hypothesis starts from
the estimate mapped into its mode as the hybrid simulator does on a switch
(generated ``velocity_reset``): rolling rows are projected onto zero slip in the
mass metric, and a sliding wheel whose slip speed is below ``v_seed`` gets a slip
of ``v_seed`` along the friction force it would need to roll, so that the
direction of its Coulomb force is defined.

What the data can say about mu depends on the mode.  While both wheels roll, the
motion and the contact forces do not depend on mu (df/dmu = 0 in mode noslip):
mu is not observable, its variance only grows by the random walk, and rolling
proves only mu >= (friction used) / (normal load) -- ``friction_lower_bound``.
While a wheel slides its traction is mu N, and mu is observable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..model import Model
from ..validate import scalar, vector

#: The baseline filter's sensor values, in order: wheel rates and yaw rate [rad/s],
#: longitudinal and lateral acceleration in the body frame [m/s^2].
MEASUREMENT_LABELS = ("thetadot_r", "thetadot_l", "phidot", "a_lon", "a_lat")


def measurement(model: Model, mode: str, x, u, p, jacobians: bool = False):
    """The sensor values y (MEASUREMENT_LABELS: wheel rates and yaw rate [rad/s], body-frame
    accelerations [m/s^2]) of state x under torques u [N m] in a mode of model, with the
    parameter vector p.

    With jacobians=True returns (y, H_x, H_p): dy/dx (5 x 13) and dy/dp (5 x n_p),
    from the generated Jacobians of the mode's right-hand side."""
    x = vector(x, "x", model.state_labels)
    i = {n: model.state_labels.index(n) for n in ("phi", "xdot_c", "ydot_c", *MEASUREMENT_LABELS[:3])}
    acc_rows = [i["xdot_c"], i["ydot_c"]]  # rows of xdot holding (xddot_c, yddot_c)
    xdot = model.rhs(mode, x, u, p)
    c, s = np.cos(x[i["phi"]]), np.sin(x[i["phi"]])
    Rt = np.array([[c, s], [-s, c]])  # world -> body
    y = np.r_[[x[i[n]] for n in MEASUREMENT_LABELS[:3]], Rt @ xdot[acc_rows]]
    if not jacobians:
        return y
    A, _, P = model.linearize(mode, x, u, p)
    Hx = np.zeros((5, len(x)))
    for k, name in enumerate(MEASUREMENT_LABELS[:3]):
        Hx[k, i[name]] = 1.0
    Hx[3:5] = Rt @ A[acc_rows]
    Hx[3:5, i["phi"]] += np.array([[-s, c], [-c, -s]]) @ xdot[acc_rows]  # d(R^T)/dphi (xddot, yddot)
    Hp = np.zeros((5, P.shape[1]))
    Hp[3:5] = Rt @ P[acc_rows]
    return y, Hx, Hp


# --------------------------------------------------------------------------------------
# What rolling and a slip onset prove about the friction: the one rule, used by SlipEKF, its
# compiled step (baseline_fast) and the MPC's estimator (wmrgen.ocp.friction_estimate)
# --------------------------------------------------------------------------------------
#: the kinds of friction coefficient a slip onset bounds: a wheel's one coefficient, or its
#: static one (the kinetic one is at most the static one, so the bound holds for it too)
ONSET_KINDS = ("mu", "mu_s")


def friction_used(model: Model, outputs) -> dict:
    """wheel -> the friction it uses per unit normal load, ``|F| / N``, from the all-rolling
    mode's outputs (``Model.outputs``, numbers, or the generated function called on CasADi
    symbols): the friction demand ``demand_<w>`` over the normal load ``N_<w>``, by label."""
    rolling = f"{model.all_roll}_outputs"
    fl, nl = model.labels(rolling, "friction"), model.labels(rolling, "normal_load")
    f, N = outputs["friction"], outputs["normal_load"]
    return {w: f[fl.index(f"demand_{w}")] / N[nl.index(f"N_{w}")] for w in model.manifest["wheels"]}


def friction_lower_bound(model: Model, x, u, p, per_wheel: bool = False):
    """What rolling proves about the friction: the friction each wheel uses per unit
    normal load, ``|F_i| / N_i``, of model's no-slip forces at (x, u) with the parameter vector
    p (u: torques [N m]).  These forces do not depend on mu, so while every wheel rolls
    ``mu_i >= |F_i| / N_i``, and nothing more is known.  Returns the largest (the bound on a
    shared mu), or with per_wheel=True one per wheel in the manifest's order (right, left for
    the paper's robot: the bounds on mu_r, mu_l)."""
    if model.all_roll is None:
        raise InputError(f"model {model.name!r} has no mode in which every wheel rolls")
    used = tuple(float(v) for v in friction_used(model, model.outputs(model.all_roll, x, u, p)).values())
    return used if per_wheel else max(used)


def onset_bound(model: Model, mode: str, wheels, used, fmax=max):
    """What a slip onset into `mode` proves about a friction coefficient acting on `wheels`: a
    wheel starts to slide because it needs more friction than it has, so the coefficient is at
    most the largest friction ``used`` (wheel -> |F| / N while rolling, ``friction_used``) of
    those of its wheels that slide in the mode; None where none of them slides.  fmax: the
    maximum of two values (casadi.fmax for symbols)."""
    rolling = model.manifest["modes"][mode]["rolling"]
    sliding = [w for w in wheels if w not in rolling]
    if not sliding:
        return None
    top = used[sliding[0]]
    for w in sliding[1:]:
        top = fmax(top, used[w])
    return top


def onset_bounds(model: Model, mode: str, names, used, fmax=max) -> dict:
    """index in `names` -> onset_bound of that parameter, for the friction coefficients among
    `names` a slip onset into `mode` bounds (the manifest's roles: kind ONSET_KINDS, and the
    wheels it acts on)."""
    out = {}
    for j, name in enumerate(names):
        if model.friction_kind(name) in ONSET_KINDS:
            top = onset_bound(model, mode, model.friction_wheels(name), used, fmax)
            if top is not None:
                out[j] = top
    return out


@dataclass
class Sampled:
    """A run on a uniform grid: states by linear interpolation, the mode of the
    interval each time lies in, the torques, and the state derivative of that mode."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    xdot: np.ndarray


def resample(model: Model, res, times, p) -> Sampled:
    """Samples of a hybrid run at the given times (e.g. a sensor's clock)."""
    times = np.asarray(times, dtype=float).ravel()
    if times.size == 0 or times.min() < res.t[0] - 1e-12 or times.max() > res.t[-1] + 1e-12:
        raise InputError(f"resample: times must lie in the run's span [{res.t[0]:g}, {res.t[-1]:g}] s")
    # A switch is stored as two samples at one time; keep the later (post-reset) one.
    keep = np.r_[np.diff(res.t) > 0, True]
    t, X, U, M = res.t[keep], res.x[keep], res.u[keep], res.mode[keep]
    x = np.column_stack([np.interp(times, t, X[:, j]) for j in range(X.shape[1])])
    u = np.column_stack([np.interp(times, t, U[:, j]) for j in range(U.shape[1])])
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    mode = M[idx]
    xdot = np.zeros_like(x)
    for m in np.unique(mode):
        sel = mode == m
        xdot[sel] = np.atleast_2d(model.rhs(str(m), x[sel], u[sel], p))
    return Sampled(times, x, u, mode, xdot)


def sensor_values(model: Model, s: Sampled) -> np.ndarray:
    """Noise-free sensor values (MEASUREMENT_LABELS) of resampled truth, (N, 5)."""
    i = {n: model.state_labels.index(n) for n in ("phi", "xdot_c", "ydot_c", *MEASUREMENT_LABELS[:3])}
    c, si = np.cos(s.x[:, i["phi"]]), np.sin(s.x[:, i["phi"]])
    ax, ay = s.xdot[:, i["xdot_c"]], s.xdot[:, i["ydot_c"]]
    return np.column_stack([*(s.x[:, i[n]] for n in MEASUREMENT_LABELS[:3]), c * ax + si * ay, -si * ax + c * ay])


@dataclass
class StepInfo:
    """What one filter step decided: the mode it updated with (its slip detection), the
    score (log-likelihood, slip modes after the penalty) of every mode it could evaluate,
    and the innovation (measured minus predicted sensor values) of the chosen mode."""

    mode: str
    log_likelihood: dict
    innovation: np.ndarray


def two_wheels(model: Model) -> None:
    """The baseline is written for the paper's layout: the wheels r and l on one axle (slip rows
    delta_r_dot, delta_l_dot, zeta_dot); InputError for another model."""
    if tuple(model.manifest["wheels"]) != ("r", "l"):
        raise InputError(f"the baseline is written for the wheels r and l; model {model.name!r} has "
                         f"{model.manifest['wheels']}")


@dataclass
class SlipEKF:
    """Extended Kalman filter on (x, theta), theta = the estimated parameters.

    model: the generated model; p: the parameter vector (the entries named in
    ``estimate`` are starting guesses); x0, P0x: initial state and its covariance
    (13 x 13, or a vector of variances); P0_param: initial variances of the
    estimated parameters; q_state: process-noise variances per second of the 13
    states (covering model and discretization error); q_param: random-walk
    variances per second of the parameters (how fast mu may change); r: sensor
    noise variances (MEASUREMENT_LABELS); slip_penalty: log-likelihood a slip mode
    must win by before it is chosen over rolling; v_seed [m/s]: seed slip speed of a
    wheel that starts to slide; cap_at_onset: a slip hypothesis entered from rolling
    uses at most the friction the sliding wheel used while rolling (a wheel starts to
    slide because it needs more than mu N, so its mu is at most ``|F|/N`` at that moment;
    without this, a friction estimate far above the truth makes every slip hypothesis
    predict far too much traction and delays the detection); modes: the hypotheses.

    Prediction is explicit Euler over dt with Jacobian I + dt [A, P; 0, 0]."""

    model: Model
    p: np.ndarray
    x0: np.ndarray
    P0x: np.ndarray
    P0_param: np.ndarray | float
    q_state: np.ndarray
    q_param: np.ndarray | float
    r: np.ndarray
    estimate: tuple = ("mu",)
    slip_penalty: float = 3.0
    v_seed: float = 1e-3
    cap_at_onset: bool = True
    modes: tuple | None = None
    x: np.ndarray = field(init=False)
    P: np.ndarray = field(init=False)
    mode: str = field(init=False, default="")  # set to the model's all-rolling mode

    def __post_init__(self):
        m = self.model
        if m.all_roll is None:
            raise InputError(f"model {m.name!r} has no mode in which every wheel rolls; the estimator needs one")
        two_wheels(m)
        self.mode = m.all_roll
        nx = len(m.state_labels)
        self.p = m.check_parameters(self.p).copy()
        self.modes = tuple(self.modes or m.modes)
        for mode in self.modes:
            if mode not in m.modes:
                raise InputError(f"unknown mode {mode!r}; modes: {', '.join(m.modes)}")
        names = []
        for e in self.estimate:
            # a parameter by its name, a kind of friction coefficient (the manifest's roles: "mu" is
            # every wheel's one coefficient, shared or per wheel), or per-wheel <e>_<wheel>
            hits = [m.parameter_names[k] for k in m.parameter_targets(e)]
            if not hits:
                kinds = sorted({str(m.friction_kind(n)) for n in m.friction_parameters()})
                raise InputError(f"cannot estimate {e!r}: give a parameter ({', '.join(m.parameter_names)}) or a "
                                 f"kind of friction coefficient ({', '.join(kinds)})")
            names += hits
        self.param_names = tuple(names)
        self.param_index = [m.parameter_names.index(n) for n in names]
        # the friction coefficients' ceilings: the generated parameter condition (tipping before
        # sliding, eq. 26) at the fixed parameters
        self.friction_top = {n: m.friction_ceiling(n, self.p) for n in names if m.friction_kind(n) is not None}
        nth = len(names)
        self.x = np.r_[vector(self.x0, "x0", m.state_labels), self.p[self.param_index]]
        P0x = np.asarray(self.P0x, dtype=float)
        P0x = np.diag(P0x) if P0x.ndim == 1 else P0x
        self.P = np.zeros((nx + nth, nx + nth))
        self.P[:nx, :nx] = P0x
        self.P[nx:, nx:] = np.diag(np.broadcast_to(np.asarray(self.P0_param, dtype=float), (nth,)))
        self.Qc = np.diag(np.r_[np.broadcast_to(np.asarray(self.q_state, float), (nx,)),
                                np.broadcast_to(np.asarray(self.q_param, float), (nth,))])
        self.R = np.diag(np.broadcast_to(np.asarray(self.r, dtype=float), (len(MEASUREMENT_LABELS),)))
        scalar(self.slip_penalty, "slip_penalty")
        scalar(self.v_seed, "v_seed", minimum=0, exclusive=True)
        self._sticking = {k: tuple(v["rolling"]) for k, v in m.manifest["modes"].items()}
        reset = m.function("velocity_reset")
        xs, sel, tgt, ps = (ca.SX.sym(n, reset.size1_in(i)) for i, n in enumerate(reset.name_in()))
        x_new = reset(xs, sel, tgt, ps)[0]
        self._reset = ca.Function("reset", [xs, sel, tgt, ps], [x_new, ca.jacobian(x_new, xs)])

    # --- the parts ------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The estimated model state (the first entries of the filter state)."""
        return self.x[:len(self.model.state_labels)]

    @property
    def parameters(self) -> np.ndarray:
        """The full parameter vector with the current estimates."""
        p = self.p.copy()
        p[self.param_index] = self.x[len(self.model.state_labels):]
        return p

    @property
    def param_std(self) -> np.ndarray:
        """The standard deviations of the estimated parameters (``estimate``), in their units."""
        nx = len(self.model.state_labels)
        return np.sqrt(np.diag(self.P)[nx:])

    def _valid_parameters(self, theta):
        """The parameter vector with theta, friction kept in the model's valid range
        (mu >= 0, and below friction_top: the generated parameter condition, beyond which the
        robot would tip before sliding)."""
        p = self.p.copy()
        p[self.param_index] = theta
        for k, name in zip(self.param_index, self.param_names):
            if name in self.friction_top:
                p[k] = min(max(p[k], 0.0), self.friction_top[name])
        return self.model.check_parameters(p)

    def enter(self, mode, x, u, p):
        """x mapped into a mode under the torques u [N m] and the parameter vector p, and the
        Jacobian of the map (see the module doc)."""
        stick = self._sticking[mode]
        slip = self.model.slip_velocities(x, p)  # delta_r_dot, delta_l_dot, zeta_dot
        select, target = np.zeros(3), np.zeros(3)
        need = None  # the contact forces rolling would need: (F_LoR, F_LoL, F_La)

        def seed(k, sign):
            nonlocal need
            if need is None:
                need = self.model.outputs(self.model.all_roll, x, u, p)["contact_force"]
            # slip along the force: F_Lo ~ +delta_dot, F_La ~ -zeta_dot (eqs. 19-21, 25)
            select[k], target[k] = 1.0, sign * self.v_seed * (1.0 if need[k] >= 0 else -1.0)

        for k, wheel in enumerate(self.model.manifest["wheels"]):
            if wheel in stick:
                select[k] = 1.0
            elif abs(slip[k]) < self.v_seed:
                seed(k, 1.0)
        if stick:
            select[2] = 1.0  # a rolling wheel holds the shared lateral slip at zero
        elif abs(slip[2]) < self.v_seed:
            seed(2, -1.0)
        if not select.any():
            return x, np.eye(len(x))
        x_new, J = self._reset(x, select, target, p)
        return np.array(x_new).ravel(), np.array(J)

    def _onset_cap(self, mode, used, theta):
        """A wheel that starts to slide needs more friction than it has: entering a slip
        hypothesis from rolling, the friction of its sliding wheels is at most what they
        use rolling (used: wheel -> |F_i| / N_i of the no-slip forces, ``onset_bounds``)."""
        if used is None or mode == self.model.all_roll:
            return theta
        theta = theta.copy()
        for j, top in onset_bounds(self.model, mode, self.param_names, used).items():
            theta[j] = min(theta[j], top)
        return theta

    def _predict(self, mode, u, dt, used=None):
        nx = len(self.model.state_labels)
        theta = self._onset_cap(mode, used, self.x[nx:])
        p = self._valid_parameters(theta)
        xs, J = self.enter(mode, self.x[:nx], u, p)
        f = self.model.rhs(mode, xs, u, p)
        A, _, Pp = self.model.linearize(mode, xs, u, p)
        n = len(self.x)
        F = np.eye(n)
        F[:nx, :nx] = (np.eye(nx) + dt * A) @ J
        F[:nx, nx:] = dt * Pp[:, self.param_index]
        x_pred = np.r_[xs + dt * f, theta]
        P_pred = F @ self.P @ F.T + self.Qc * dt
        return x_pred, P_pred

    def step(self, u, y, dt: float) -> StepInfo:
        """One predict/update cycle with the torques u [N m] applied over dt [s] and the
        sensor values y (MEASUREMENT_LABELS) at the end of the step."""
        nx = len(self.model.state_labels)
        u = vector(u, "u", self.model.input_labels)
        y = vector(y, "y", MEASUREMENT_LABELS)
        dt = scalar(dt, "dt", minimum=0, exclusive=True)
        best, scores, used = None, {}, None
        if self.cap_at_onset and self.mode == self.model.all_roll:
            used = friction_used(self.model, self.model.outputs(self.model.all_roll, self.state, u,
                                                                self._valid_parameters(self.x[nx:])))
        for mode in self.modes or ():  # (a tuple once __post_init__ ran)
            try:
                x_pred, P_pred = self._predict(mode, u, dt, used)
                p = self._valid_parameters(x_pred[nx:])
                yh, Hx, Hp = measurement(self.model, mode, x_pred[:nx], u, p, jacobians=True)
            except InputError:  # a mode that cannot be evaluated here (e.g. non-finite)
                continue
            H = np.hstack([Hx, Hp[:, self.param_index]])
            nu = y - yh
            S = H @ P_pred @ H.T + self.R
            try:
                L = np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                continue
            z = np.linalg.solve(L, nu)
            ll = -0.5 * float(z @ z) - float(np.log(np.diag(L)).sum())
            if mode != self.model.all_roll:
                ll -= self.slip_penalty
            scores[mode] = ll
            if best is None or ll > best[0]:
                best = (ll, mode, x_pred, P_pred, H, nu, S)
        if best is None:
            raise InputError("no mode could be evaluated at the current estimate")
        _, mode, x_pred, P_pred, H, nu, S = best
        K = np.linalg.solve(S, H @ P_pred).T
        self.x = x_pred + K @ nu
        I_KH = np.eye(len(self.x)) - K @ H
        self.P = I_KH @ P_pred @ I_KH.T + K @ self.R @ K.T  # Joseph form
        self.x[nx:] = self._valid_parameters(self.x[nx:])[self.param_index]
        self.mode = mode
        return StepInfo(mode, scores, nu)
