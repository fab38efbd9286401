"""The MPC's friction estimate (``FrictionEstimator``) from the measured states and the applied torques.

While the wheels roll, mu is not observable (the no-slip dynamics do not depend on it):
rolling proves only mu >= |F| / N of the forces used, and after ``hold`` seconds without a
slip the estimate recovers towards its prior (multiplicatively, time constant ``recovery``).
At a slip onset the friction the state needed exceeded mu N: mu_hat <= the friction used at
the start of the interval by the wheels that slide.  These two rules are the estimation
baseline's (``wmrgen.estimation.baseline``: ``friction_lower_bound``, ``onset_bound``), one
implementation for both.  While a wheel slides, mu is observable: it is fitted by a 1-D least
squares of the interval's end velocities predicted with the sliding mode the slip velocities
indicate (a log grid of mu refined by golden sections; mu values for which the predicted slip
reverses within the interval are excluded, as the Coulomb prediction is not valid there and
fits anything; a fit is taken only if it explains the velocity change to 1 %; the range of mu
stays below the model's parameter condition, where the slip-mode load transfer is singular).

Unlike ``wmrgen.estimation.SlipEKF`` (encoders and an IMU) it sees the full state, and its one
mu_hat stands for the floor's friction under every wheel (``with_mu``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..estimation.baseline import friction_lower_bound, onset_bound
from ..model import Model
from ..validate import scalar
from .transcription import rk4


def friction_symbols(m: Model) -> list[str]:
    """The parameter names of the wheels' friction coefficients that act while sliding (the
    manifest's roles): a wheel's one coefficient mu, or its kinetic one mu_k."""
    names = [n for n in m.friction_parameters() if m.friction_kind(n) in ("mu", "mu_k")]
    if not names:
        raise InputError(f"model {m.name!r} has no friction coefficient parameter")
    return names


def friction_top(m: Model, p) -> float:
    """The largest mu_hat the model's generated parameter condition admits at p (eq. 26 for the
    paper's load transfer): ``Model.friction_ceiling`` of every coefficient mu_hat stands for
    (``with_mu``), moved together: where the condition couples the wheels' coefficients this is
    below each one's own ceiling (``unequal_wheels``: mu_r alone may reach 1.36 and mu_l alone
    1.55, both together only 1.02), and the fit's predictions with a shared mu above the joint
    limit are singular."""
    return m.friction_ceiling(friction_symbols(m), np.asarray(p, dtype=float))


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
        top = friction_top(model, self.p)
        if self.bounds[1] > top:
            # above it the slip-mode load transfer (eq. 26) is singular: predictions are meaningless
            self.bounds = (self.bounds[0], top)
        self._grid = np.geomspace(self.bounds[0], self.bounds[1], 61)
        self.fit_tol = 0.01  # a fit is accepted if it explains the velocity change to 1 %
        self.last_fit: tuple[float, float, float] | None = None  # (mu, its misfit, the velocity change)
        self.since_slip = math.inf
        self._slip = model.function("slip_velocities")
        self._fit: dict = {}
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
            used = friction_lower_bound(self.model, x_next, u, self.p)
            self.since_slip += dt
            mu = self.mu_hat
            if self.since_slip > self.hold:
                mu = min(self.prior, mu * math.exp(dt / self.recovery))
            self.mu_hat = min(max(mu, used, lo), hi)
            event = "rolling"
        elif was is None:
            # onset: the wheels that began to slide needed more than mu N in the interval
            m = self.model
            used_w = dict(zip(m.manifest["wheels"], friction_lower_bound(m, x_prev, u, self.p, per_wheel=True)))
            top = onset_bound(m, now, m.manifest["wheels"], used_w)  # (not None: `now` slides)
            self.mu_hat = min(max(min(self.mu_hat, top), lo), hi)
            self.since_slip = 0.0
            event = "onset"
        elif was != now:
            # the sliding mode changed inside the interval: no single mode to fit; hold
            self.since_slip = 0.0
            event = "mode change"
        else:
            self.since_slip = 0.0
            event = self._fit_sliding(now, x_prev, u, x_next, dt)
        self.history.append((event, self.mu_hat))
        return self.mu_hat

    def _fit_sliding(self, mode: str, x_prev, u, x_next, dt: float) -> str:
        """mu is observable while sliding: 1-D least squares of the interval's end velocities
        predicted with the sliding mode, minimised over a log grid of mu and refined by golden
        sections (the residual is not smooth in mu when a slip reverses in the interval).
        Sets mu_hat where the fit explains the interval; returns the event."""
        lo, hi = self.bounds
        fit, rows = self._fitter(mode, dt)
        grid = self._grid
        pred, valid = (np.array(v) for v in fit["map"](x_prev, u, grid.reshape(1, -1)))
        cost = ((pred - x_next[rows][:, None]) ** 2).sum(axis=0)
        cost[valid.ravel() <= 0] = np.inf
        change = float(np.sum((x_next[rows] - x_prev[rows]) ** 2))
        if not np.isfinite(cost).any():
            return f"no fit ({mode})"
        k = int(np.argmin(cost))

        def c(mu):
            out, ok = fit["one"](x_prev, u, mu)
            if float(ok) <= 0:
                return math.inf
            r = np.array(out).ravel() - x_next[rows]
            return float(r @ r)

        best = _golden_section(c, grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)])
        self.last_fit = (best, c(best), change)
        if c(best) <= self.fit_tol ** 2 * max(change, 1e-12):
            self.mu_hat = min(max(best, lo), hi)
            return f"fit ({mode})"
        return f"no fit ({mode})"  # the sliding mode does not explain the interval: hold


def _golden_section(c, a_: float, b_: float, iterations: int = 25) -> float:
    """The middle of the bracket [a_, b_] of a minimum of c after golden-section steps."""
    g = (math.sqrt(5) - 1) / 2
    c1, c2 = b_ - g * (b_ - a_), a_ + g * (b_ - a_)
    f1, f2 = c(c1), c(c2)
    for _ in range(iterations):
        if f1 < f2:
            b_, c2, f2 = c2, c1, f1
            c1 = b_ - g * (b_ - a_)
            f1 = c(c1)
        else:
            a_, c1, f1 = c1, c2, f2
            c2 = a_ + g * (b_ - a_)
            f2 = c(c2)
    return 0.5 * (a_ + b_)
