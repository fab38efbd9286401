"""Interacting-multiple-model (IMM) slip detector and friction estimator.

One extended Kalman filter per contact mode of the model (its manifest's mode
table: per mode the rolling and sliding wheels and the contact rows it holds), run
in parallel and mixed every step by a Markov model of the mode switches; the mode
probabilities are the slip detector.  Everything follows the model's wheel list.

The filter state z = (x_K, b, theta):

- x_K, the model states the sensors see or that drive them (found structurally
  from the generated functions; for the paper's robot phi, the wheel angles and
  the five velocities, and x_c, y_c when position fixes are used; the cumulative
  slip displacements rho, zeta influence nothing measured and are left out);
- b = (gyro bias, accelerometer biases lon, lat), random walks;
- theta, the estimated parameters: the friction coefficients (one shared mu or one
  per wheel) and optionally others (e.g. the wheel radii: ``estimate``).

One step (dt, torques u0 at its start and u1 at its end, sensor values y at its end):

1. mixing with state-dependent transitions: a sliding wheel sticks at a prior rate;
   a rolling wheel starts to slide when it needs more friction than it has.  Having
   rolled with the proven bound l (below), it slides within the step if its mu lies
   between l and the friction d = |F|/N it needs now: from mode i the probability is
   the hazard P_i(l < mu <= d) / P_i(mu > l), at least a prior rate's.  Each mode's
   filter starts from the mixture of all modes' estimates (means and covariances
   with their spread);
2. entering mode j (as the hybrid simulator does on a switch, generated
   ``velocity_reset``): the rows the mode holds are projected onto zero slip in the
   mass metric; a sliding wheel (nearly) at rest gets a seed slip of speed v_seed
   along the friction force that would hold it (the all-rolling mode's constraint
   forces at the combined estimate), so the Coulomb direction is defined; the
   hypothesis that it starts to slide now conditions its mu on mu <= d (truncated
   Gaussian).  The covariance goes through the Jacobian of the map; process noise
   through the projection onto the held rows only;
3. prediction with the mode's generated right-hand side and Jacobians: velocities
   by linearly implicit Euler (stable where Coulomb friction near zero slip is
   stiff), positions by the trapezoid rule on the velocities, torques at mid-step;
   what is known of mu fades towards its prior with the distance travelled
   (exp(-|v| dt / friction_length): the ground changes along the path);
4. update with y: encoder angles, gyro = phidot + b_g, accelerometer = R(phi)^T
   (xddot_c, yddot_c) of the mode's right-hand side at the end of the step + b_a, its
   variance grown by (accel_model_error * predicted acceleration)^2 (the parameters
   the filter does not estimate are off); in two branches: mu as predicted, and mu
   drawn afresh from its prior ("jump": other ground, probability h per step), mixed
   by their evidence (measurement likelihood and the probability of the proven
   interval); the measurement likelihood updates the mode probabilities;
5. what the data prove about friction: in mode j a rolling wheel w needs
   |F_w| <= mu_w N_w, so mu_w >= |F_w| / N_w; the bound is carried from step to step
   while the wheels keep rolling (fading with distance like mu itself) -- "mu_lower".
   A sliding wheel's force is mu N, which the update measures.  The estimate each
   mode reports is its Gaussian conditioned on [proven bound, mu_max] (truncated:
   mean and variance, Simon and Simon 2010; mu_max from the model's parameter
   condition), so the combined estimate is never below the bound nor below zero; the
   filter keeps the unconditioned Gaussian (conditioning it again every step on the
   same bound would shrink it without new data);
6. combination: the probability-weighted mean and covariance (with spread).

The step is one CasADi SX function (``IMMFunctions.step``), evaluated by CasADi from
Python or exported to C (``wmrgen.estimation.cexport``); the position-fix update
is a second one (``IMMFunctions.fix``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..errors import InputError
from ..model import Model
from ..validate import scalar, vector
from .sensors import SensorData, SensorSpec, measurement_labels, state_index, wheel_state
from .spec import HybridSpec

BIAS_LABELS = ("b_gyro", "b_acc_lon", "b_acc_lat")
LOG_2PI = math.log(2 * math.pi)
P_FLOOR = 1e-9  # smallest mode probability kept (so a mode can always come back)


# ----------------------------------------------------------------------------------------
# Tuning
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tuning:
    """What the filter assumes beyond the sensors' data sheet (process noise per second,
    switching rates).  Sensor noise variances follow from the SensorSpec; r_scale
    inflates them (quantization is not white at low speed, vibration not Gaussian)."""

    q_position: float = 1e-8        # m^2/s, rad^2/s: x_c, y_c, phi, wheel angles
    q_velocity: float = 4e-3        # (m/s)^2/s: xdot_c, ydot_c (unmodelled forces, parameter mismatch)
    q_yaw_rate: float = 4e-3        # (rad/s)^2/s
    q_wheel_rate: float = 0.4       # (rad/s)^2/s: wheel speeds (unmodelled torques, inertia mismatch)
    q_friction: float = 1e-3        # 1/s: random walk of mu (it changes along the path)
    q_other: float = 1e-10          # relative^2/s: other estimated parameters (e.g. radii), nearly constant
    rate_on: float = 0.5            # 1/s: a rolling wheel starts to slide (prior rate)
    rate_off: float = 2.0           # 1/s: a sliding wheel sticks (prior rate)
    v_seed: float = 1e-3            # m/s: seed slip of a hypothesis whose sliding wheels are at rest
    r_scale: float = 1.0            # factor on the sensor noise variances
    encoder_floor: float = 0.0      # rad^2 added to the encoder variance (LSB^2/12 from the spec)
    threshold: float = 0.97         # slip alarm when P(a wheel slides) exceeds this (chosen on the ROC)
    rate_jump: float = 0.05         # 1/s: the friction jumps to a fresh draw from its prior (new ground)
    friction_length: float = 2.0    # m: what is known of the friction fades towards the prior over this distance
    accel_model_error: float = 0.05  # relative error of the accelerations the model predicts (parameter mismatch)

    def checked(self) -> Tuning:
        for name in ("q_position", "q_velocity", "q_yaw_rate", "q_wheel_rate", "q_friction", "q_other",
                     "rate_on", "rate_off", "v_seed", "r_scale", "rate_jump", "friction_length"):
            scalar(getattr(self, name), f"tuning.{name}", minimum=0, exclusive=True)
        scalar(self.encoder_floor, "tuning.encoder_floor", minimum=0)
        scalar(self.accel_model_error, "tuning.accel_model_error", minimum=0)
        scalar(self.threshold, "tuning.threshold", minimum=0, exclusive=True, maximum=1)
        return self


# ----------------------------------------------------------------------------------------
# Layout of the filter state
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """Where things are in z and y."""

    state_index: tuple[int, ...]      # model states in z (indices into x)
    param_names: tuple[str, ...]      # estimated parameters
    param_index: tuple[int, ...]      # their indices in p
    friction: tuple[str, ...]         # the estimated friction parameters (a subset of param_names)
    labels: tuple[str, ...]           # z
    measurements: tuple[str, ...]     # y
    fixes: bool
    n_dist: int = 0                   # torque disturbance states (one per input)

    @property
    def n(self) -> int:
        return len(self.labels)

    @property
    def n_x(self) -> int:
        return len(self.state_index)

    @property
    def bias_slice(self) -> slice:
        return slice(self.n_x, self.n_x + 3)

    @property
    def dist_slice(self) -> slice:
        return slice(self.n_x + 3, self.n_x + 3 + self.n_dist)

    @property
    def param_slice(self) -> slice:
        return slice(self.n_x + 3 + self.n_dist, self.n)

    def z_index(self, label: str) -> int:
        return self.labels.index(label)


def _depends(expr: ca.SX, x: ca.SX) -> set[int]:
    """Entries of x that expr depends on (structurally)."""
    if expr.numel() == 0:
        return set()
    return set(ca.jacobian(ca.vec(expr), x).sparsity().get_col())


def _kept_states(model: Model, spec: HybridSpec, fixes: bool) -> tuple[int, ...]:
    """The model states the filter must carry: the measured ones and, closing over the
    generated functions the filter evaluates, every state they depend on."""
    nx, nu, npar = len(model.state_labels), len(model.input_labels), len(model.parameter_names)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar)
    sel, tgt = ca.SX.sym("s", len(spec.rows)), ca.SX.sym("t", len(spec.rows))
    keep = {wheel_state(model, "theta", w) for w in spec.wheels}
    keep |= {state_index(model, n) for n in ("phi", "phidot", "xdot_c", "ydot_c")}
    if fixes:
        keep |= {state_index(model, "x_c"), state_index(model, "y_c")}
    # always needed, whatever rows are kept: slip velocities (seeding), loads and demands (bounds)
    always = set(_depends(model.function("slip_velocities").call([x, p])[0], x))
    for m in spec.modes:
        o = model.function(f"{m.name}_outputs").call({"x": x, "u": u, "p": p})
        always |= _depends(ca.vertcat(o["friction"], o["normal_load"]), x)
    keep |= always
    reset = model.function("velocity_reset").call({"x": x, "select": sel, "slip_target": tgt, "p": p})["x_new"]
    rhs = {m.name: model.function(f"{m.name}_rhs").call({"x": x, "u": u, "p": p})["xdot"] for m in spec.modes}
    while True:
        rows = sorted(keep)
        new = set(keep)
        new |= _depends(reset[rows], x)
        for f in rhs.values():
            new |= _depends(f[rows], x)
        if new == keep:
            break
        keep = new
    return tuple(sorted(keep))


def make_layout(model: Model, spec: HybridSpec, estimate=None, fixes: bool = False) -> Layout:
    friction = tuple(spec.friction)
    extra = []
    for e in (estimate or ()):
        hits = [n for n in model.parameter_names if n == e or (n.rsplit("_", 1)[0] == e and e not in
                                                               model.parameter_names)]
        if not hits:
            raise InputError(f"estimate: cannot estimate {e!r}; parameters are {', '.join(model.parameter_names)}")
        extra += [h for h in hits if h not in friction and h not in extra]
    names = (*friction, *extra)
    kept = _kept_states(model, spec, fixes)
    dist = ()  # (torque disturbance states dist_<input> were tried: they let the rolling hypothesis explain slides)
    labels = (*(model.state_labels[k] for k in kept), *BIAS_LABELS, *dist, *names)
    meas = measurement_labels(model) + (("fix_x", "fix_y") if fixes else ())
    return Layout(kept, names, tuple(model.parameter_names.index(n) for n in names), friction, labels,
                  meas[:len(meas) - (2 if fixes else 0)], fixes, len(dist))


# ----------------------------------------------------------------------------------------
# Symbolic helpers
# ----------------------------------------------------------------------------------------
def tri_size(n: int) -> int:
    return n * (n + 1) // 2


def tri_to_sym(v, n: int):
    """Symmetric n x n matrix from its lower triangle stored column by column."""
    M = ca.SX.zeros(n, n) if isinstance(v, ca.SX) else np.zeros((n, n))
    k = 0
    for j in range(n):
        for i in range(j, n):
            M[i, j] = v[k]
            M[j, i] = v[k]
            k += 1
    return M


def sym_to_tri(M, n: int):
    out = [M[i, j] for j in range(n) for i in range(j, n)]
    return ca.vertcat(*out) if isinstance(M, ca.SX) else np.array(out)


def tri_to_np(v: np.ndarray, n: int) -> np.ndarray:
    """numpy: (..., tri) -> (..., n, n)."""
    v = np.asarray(v)
    out = np.zeros((*v.shape[:-1], n, n))
    il = np.array([(i, j) for j in range(n) for i in range(j, n)])
    out[..., il[:, 0], il[:, 1]] = v
    out[..., il[:, 1], il[:, 0]] = v
    return out


def np_to_tri(M: np.ndarray) -> np.ndarray:
    n = M.shape[-1]
    il = np.array([(i, j) for j in range(n) for i in range(j, n)])
    return M[..., il[:, 0], il[:, 1]]


def _cholesky(S):
    n = S.size1()
    L = ca.SX.zeros(n, n)
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s = s - L[j, k] ** 2
        L[j, j] = ca.sqrt(s)
        inv = 1 / L[j, j]
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v = v - L[i, k] * L[j, k]
            L[i, j] = v * inv
    return L


def _forward(L, B):
    """L^-1 B for lower-triangular L (forward substitution)."""
    n = L.size1()
    rows = []
    for i in range(n):
        r = B[i, :]
        for k in range(i):
            r = r - L[i, k] * rows[k]
        rows.append(r / L[i, i])
    return ca.vertcat(*rows)


def _inverse(M):
    """Inverse of a small SX matrix by Gauss-Jordan elimination without pivoting (for
    I - dt A: close to I, or dominated by its diagonal where A is stiff)."""
    n = M.size1()
    A = ca.horzcat(M, ca.SX.eye(n))
    for i in range(n):
        A[i, :] = A[i, :] / A[i, i]
        for r in range(n):
            if r != i:
                A[r, :] = A[r, :] - A[r, i] * A[i, :]
    return A[:, n:]


_ERFC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806, 0.27886807, -1.13520398, 1.48851587,
         -0.82215223, 0.17087277)


def _erfc_poly(t):
    v = _ERFC[-1]
    for c in reversed(_ERFC[:-1]):
        v = c + t * v
    return v


def _log_phi(x):
    return -0.5 * x * x - 0.5 * LOG_2PI


def _mills_pos(a):
    """phi(a) / Q(a) for a >= 0, Q = 1 - Phi, to 1.2e-7 relative: erfc(x) = t exp(-x^2 + poly(t)),
    t = 1 / (1 + x / 2) (Numerical Recipes' erfcc), x = a / sqrt 2; the exp(-a^2/2) cancels."""
    t = 1 / (1 + 0.5 * a / math.sqrt(2))
    return ca.exp(-0.5 * LOG_2PI - ca.log(0.5 * t) - _erfc_poly(t))


def _mills(alpha):
    """The inverse Mills ratio phi(a) / (1 - Phi(a)) for any a."""
    neg = _mills_pos(ca.fabs(alpha))
    dens = ca.exp(_log_phi(alpha))
    return ca.if_else(alpha >= 0, neg, dens / ca.fmax(1 - dens / neg, 1e-30))


def _tail_moments(a, b):
    """For 0 <= a < b: (g1, g2, log Z) of the standard normal on [a, b]:
    g1 = (phi(a) - phi(b)) / Z, g2 = (a phi(a) - b phi(b)) / Z, Z = Phi(b) - Phi(a),
    through the Mills ratios (no cancellation in the tail)."""
    la, lb = _mills_pos(a), _mills_pos(b)
    log_qa = _log_phi(a) - ca.log(la)
    d = (_log_phi(b) - ca.log(lb)) - log_qa  # log(Q(b) / Q(a)) <= 0
    one_r = ca.if_else(d > -1e-3, -d * (1 + d / 2 + d * d / 6), 1 - ca.exp(d))
    one_r = ca.fmax(one_r, 1e-30)
    r = ca.exp(d)
    g1 = (la - lb * r) / one_r
    g2 = (a * la - b * lb * r) / one_r
    return g1, g2, log_qa + ca.log(one_r)


def _std_interval(a, b):
    """Mean, variance and log-mass of the standard normal restricted to [a, b] (b >= a):
    in a tail through the Mills ratios, across the mean directly, and on a very narrow
    interval with the linearised density."""
    width = b - a
    xc = 0.5 * (a + b)
    w = ca.fmax(width, 1e-12)
    # narrow interval: log-density linearised at its centre, density ~ exp(-xc u), |u| <= w / 2
    bw = xc * w
    h = 0.5 * ca.fabs(bw)
    e2 = ca.exp(-2 * ca.fmin(h, 300.0))
    coth = (1 + e2) / ca.fmax(1 - e2, 1e-30)
    sinh2 = ((1 - e2) / (2 * ca.exp(-ca.fmin(h, 300.0)))) ** 2
    small = ca.fabs(bw) < 1e-2
    safe = ca.if_else(small, 1.0, xc)
    off = ca.if_else(small, -xc * w * w / 12, 1 / safe - ca.sign(xc) * (w / 2) * coth)
    n_var = ca.if_else(small, w * w / 12 - xc * xc * w ** 4 / 720,
                       1 / (safe * safe) - (w / 2) ** 2 / ca.fmax(sinh2, 1e-30))
    n_mean = xc + off
    n_logz = ca.log(w) + _log_phi(xc)
    g1u, g2u, lzu = _tail_moments(ca.fmax(a, 0.0), ca.fmax(b, ca.fmax(a, 0.0) + 1e-12))
    g1l, g2l, lzl = _tail_moments(ca.fmax(-b, 0.0), ca.fmax(-a, ca.fmax(-b, 0.0) + 1e-12))
    qa = ca.exp(_log_phi(a) - ca.log(_mills_pos(ca.fabs(a))))  # Q(|a|) = Phi(a) for a < 0
    qb = ca.exp(_log_phi(b) - ca.log(_mills_pos(ca.fabs(b))))  # Q(b)
    z_mid = ca.fmax(1 - qa - qb, 1e-30)
    pa, pb = ca.exp(_log_phi(a)), ca.exp(_log_phi(b))
    g1m, g2m = (pa - pb) / z_mid, (a * pa - b * pb) / z_mid
    upper, lower = a >= 0, b <= 0
    g1 = ca.if_else(upper, g1u, ca.if_else(lower, -g1l, g1m))
    g2 = ca.if_else(upper, g2u, ca.if_else(lower, g2l, g2m))
    logz = ca.if_else(upper, lzu, ca.if_else(lower, lzl, ca.log(z_mid)))
    mean, var = g1, 1 + g2 - g1 * g1
    narrow = width < 0.05
    return (ca.if_else(narrow, n_mean, mean), ca.if_else(narrow, n_var, var),
            ca.if_else(narrow, n_logz, logz))


def _truncate(z, P, k: int, lo, hi):
    """Condition N(z, P) on lo <= z[k] <= hi: moment matching of the truncated Gaussian,
    the correction spread to the correlated entries through P (Simon and Simon 2010).
    An empty interval (hi < lo) is taken as the point lo, with a tiny mass.
    Returns (z, P, log P(lo <= z[k] <= hi))."""
    s2 = P[k, k] + 1e-30
    s = ca.sqrt(s2)
    hi = ca.fmax(hi, lo)
    a = ca.fmin(ca.fmax((lo - z[k]) / s, -30.0), 30.0)
    b = ca.fmin(ca.fmax((hi - z[k]) / s, a), 30.0)
    m, v, logz = _std_interval(a, b)
    new = ca.fmin(ca.fmax(z[k] + s * m, lo), hi)
    ratio = ca.fmin(ca.fmax(v, 1e-8), 1.0)
    pk = P[:, k]
    z = z + pk * ((new - z[k]) / s2)
    P = P - (pk @ pk.T) * ((1 - ratio) / s2)
    return z, P, logz


# ----------------------------------------------------------------------------------------
# The filter functions
# ----------------------------------------------------------------------------------------
class IMMFunctions:
    """Builds the SX functions of one IMM filter for a model (see the module doc).

    step(Z, P, prob, u0, u1, y, dt, p, s) -> (Z, P, prob, z, Pz, loglik, nis, p_slide, mu_lower)
      Z: the modes' means (n x M, column per mode, flattened column-major), P: their
      covariances (lower triangles, one column per mode), prob: mode probabilities,
      p: the full parameter vector (estimated entries are ignored: they come from z),
      s: the settings vector (``settings``).
      Outputs: the new Z, P, prob; the combined mean z and covariance Pz (lower
      triangle); per mode the log-likelihood and NIS of its innovation; per wheel the
      probability that it slides; per friction parameter mu_lower (see the module doc).
    fix(Z, P, prob, fix, r_fix) -> (Z, P, prob, loglik): the update with a position fix."""

    def __init__(self, model: Model, spec: HybridSpec, layout: Layout):
        self.model, self.spec, self.layout = model, spec, layout
        self.nx = len(model.state_labels)
        self.nu = len(model.input_labels)
        self.np = len(model.parameter_names)
        self.M = len(spec.modes)
        n = layout.n
        self.settings_labels = ([f"q_{lab}" for lab in layout.labels] + [f"r_{lab}" for lab in layout.measurements]
                                + ["rate_on", "rate_off", "v_seed"] + [f"max_{f}" for f in layout.friction]
                                + [f"prior_{f}" for f in layout.friction] + [f"prior_std_{f}" for f in layout.friction]
                                + ["rate_jump", "friction_length", "accel_model_error"])
        self._i = {name: state_index(model, name) for name in ("phi", "phidot", "xdot_c", "ydot_c")}
        self._theta = [wheel_state(model, "theta", w) for w in spec.wheels]
        # velocity rows (integrated implicitly): the states named ..dot..; the others are kinematic
        self._vel = {k for k, lab in enumerate(model.state_labels) if "dot" in lab}
        self.n = n

    # --- small maps ------------------------------------------------------------------
    def full_x(self, z):
        x = ca.SX.zeros(self.nx, 1)
        for j, k in enumerate(self.layout.state_index):
            x[k] = z[j]
        return x

    def full_p(self, z, p):
        out = ca.SX(p)
        for j, k in enumerate(self.layout.param_index):
            out[k] = z[self.layout.param_slice.start + j]
        return out

    def z_from_x(self, x, z):
        """z with its model-state entries replaced by those of x."""
        parts = [x[k] for k in self.layout.state_index] + [z[i] for i in range(self.layout.n_x, self.n)]
        return ca.vertcat(*parts)

    def u_eff(self, z, u):
        """The torques acting: the commanded ones plus the estimated disturbance."""
        ds = self.layout.dist_slice
        return u + z[ds.start:ds.stop] if self.layout.n_dist else u

    def measure(self, mode: str, z, u, p):
        x, pf = self.full_x(z), self.full_p(z, p)
        xd = self.model.function(f"{mode}_rhs").call({"x": x, "u": self.u_eff(z, u), "p": pf})["xdot"]
        phi = x[self._i["phi"]]
        c, s = ca.cos(phi), ca.sin(phi)
        ax, ay = xd[self._i["xdot_c"]], xd[self._i["ydot_c"]]
        b = self.layout.bias_slice.start
        y = [x[k] for k in self._theta]
        y += [x[self._i["phidot"]] + z[b], c * ax + s * ay + z[b + 1], -s * ax + c * ay + z[b + 2]]
        return ca.vertcat(*y)

    # --- one mode-matched filter ----------------------------------------------------------
    def mode_function(self, mode, debug: bool = False) -> ca.Function:
        """The filter of one mode (see the module doc):
        (z0, P0, u0, u1, y, dt, p, q, r, v_seed, need, onset, mu_max, mu0, sd0, h, fade, carried)
        -> (z1, P1 (lower triangle), loglik, nis, lo, p_jump, mu_rep, var_rep).

        z0, P0: the mixed estimate; need: the all-rolling constraint forces (seed directions);
        onset: per wheel the friction it uses rolling, |F|/N (the onset bound); mu0, sd0: the
        friction prior (jump branch and fading); h: jump probability of the step; fade: the
        fading factor exp(-|v| dt / L) of the friction over the step; carried: the proven
        lower bound carried from earlier steps (faded).  lo: what this mode's rolling wheels
        prove now; mu_rep, var_rep: the friction estimate conditioned on the proven interval."""
        spec, lay, n = self.spec, self.layout, self.n
        name = mode.name
        rows = len(spec.rows)
        ny, nf = len(lay.measurements), len(lay.friction)
        z0, P0t = ca.SX.sym("z0", n), ca.SX.sym("P0", tri_size(n))
        u0, u1 = ca.SX.sym("u0", self.nu), ca.SX.sym("u1", self.nu)
        y, dt, p = ca.SX.sym("y", ny), ca.SX.sym("dt"), ca.SX.sym("p", self.np)
        q, r, v_seed = ca.SX.sym("q", n), ca.SX.sym("r", ny), ca.SX.sym("v_seed")
        need, mu_max = ca.SX.sym("need", rows), ca.SX.sym("mu_max", nf)
        mu0, sd0, h = ca.SX.sym("mu0", nf), ca.SX.sym("sd0", nf), ca.SX.sym("h")
        onset = ca.SX.sym("onset", len(spec.wheels))
        fade, carried = ca.SX.sym("fade"), ca.SX.sym("carried", nf)
        kappa = ca.SX.sym("kappa")
        P0 = tri_to_sym(P0t, n)
        kf = [lay.param_slice.start + lay.param_names.index(fn) for fn in lay.friction]

        def clipped(z):
            """z with the friction inside [0, mu_max]: what the dynamics are evaluated with."""
            zc = ca.SX(z)
            for jf, k in enumerate(kf):
                zc[k] = ca.fmin(ca.fmax(z[k], 0.0), mu_max[jf])
            return zc

        # 2. enter the mode (a function of z, evaluated after the onset condition below)
        zs = ca.SX.sym("zs", n)
        xs, ps = self.full_x(zs), self.full_p(zs, p)
        held = set(mode.held_rows)
        sliding = set(spec.sliding_rows(mode))
        select, target = [0.0] * rows, [0.0] * rows
        for k in held:
            select[k] = 1.0
        seeded = {}
        if sliding:
            # per sliding wheel: seeded along the force that would hold it if (nearly) at rest
            slip = self.model.function("slip_velocities").call({"x": xs, "p": ps})["slip_velocity"]
            for w in mode.sliding:
                mine = [k for k in spec.wheel_rows(w) if k in sliding]
                if not mine:
                    continue
                speed = ca.sqrt(sum(slip[k] ** 2 for k in mine))
                force = [spec.row_sign[k] * (need[k] + 1e-9) for k in mine]
                norm = ca.sqrt(sum(f ** 2 for f in force))
                seed = speed < v_seed
                seeded[w] = seed
                for k, f in zip(mine, force):
                    select[k] = ca.if_else(seed, 1.0, select[k])
                    target[k] = ca.if_else(seed, v_seed * f / norm, target[k])
        reset = self.model.function("velocity_reset")
        if held or sliding:
            xe = reset.call({"x": xs, "select": ca.vertcat(*select), "slip_target": ca.vertcat(*target),
                             "p": ps})["x_new"]
        else:
            xe = xs
        ze = self.z_from_x(xe, zs)
        # the projection onto the held rows alone: process noise acts within the mode's constraints
        if held:
            xh = reset.call({"x": xs, "select": ca.DM([1.0 if k in held else 0.0 for k in range(rows)]),
                             "slip_target": ca.DM.zeros(rows), "p": ps})["x_new"]
            Jh = ca.jacobian(self.z_from_x(xh, zs), zs)
        else:
            Jh = ca.SX.eye(n)
        seed_flags = ca.vertcat(*[ca.if_else(seeded[w], 1.0, 0.0) if w in seeded else ca.SX(0.0)
                                  for w in spec.wheels])
        enter = ca.Function("enter", [zs, p, v_seed, need], [ze, ca.jacobian(ze, zs), Jh, seed_flags])
        # A wheel that starts to slide here needs more friction than it has: mu_w <= |F_w| / N_w of
        # the all-rolling forces ("onset").  The prior of the hypothesis is conditioned on it, and
        # its probability enters the hypothesis' likelihood.
        _, _, _, flags = enter(z0, p, v_seed, need)
        his = []
        for jf, fname in enumerate(lay.friction):
            hi = mu_max[jf]
            for w in spec.friction[fname]:
                if w in seeded:
                    iw = spec.wheels.index(w)
                    hi = ca.if_else(flags[iw] > 0.5, ca.fmin(hi, onset[iw]), hi)
            his.append(hi)
        onset_rows = [jf for jf, fname in enumerate(lay.friction) if any(w in seeded for w in spec.friction[fname])]

        def onset_bounds(zt, Pt):
            lq_total = 0
            for jf in onset_rows:
                zt, Pt, lq = _truncate(zt, Pt, kf[jf], 0.0, his[jf])
                lq_total = lq_total + lq
            return zt, Pt, lq_total

        zt, P0, lq_onset = onset_bounds(ca.SX(z0), ca.SX(P0))
        ze, J, Jh, _ = enter(clipped(zt), p, v_seed, need)
        for k in kf:
            ze[k] = zt[k]  # the entered state keeps its own friction (the clip is for the dynamics)
        zec = clipped(ze)
        xe, p0 = self.full_x(zec), self.full_p(zec, p)
        # 3. predict: velocities by linearly implicit Euler (stable where Coulomb friction near zero slip
        # is stiff), positions by the trapezoid rule on the velocities; torques at mid-step; the friction
        # fades towards its prior with the distance travelled
        um = self.u_eff(ze, 0.5 * (u0 + u1))
        jac = self.model.function(f"{name}_jacobian").call({"x": xe, "u": um, "p": p0})
        f = self.model.function(f"{name}_rhs").call({"x": xe, "u": um, "p": p0})["xdot"]
        A, B, Pp = jac["df_dx"], jac["df_du"], jac["df_dp"]
        K = list(lay.state_index)
        V = [k for k in K if k in self._vel]
        Q_ = [k for k in K if k not in self._vel]
        blocks = [A[:, K]] + ([B] if lay.n_dist else []) + ([Pp[:, list(lay.param_index)]] if lay.param_index else [])
        Ax = ca.horzcat(*blocks)  # columns: x_K, the disturbances, the estimated parameters
        W = _inverse(ca.SX.eye(len(V)) - dt * A[V, V])
        D = W @ (dt * Ax[V, :])                       # d(v+ - v)/d(x_K, theta)
        dv = W @ (dt * f[V])
        xn = ca.SX(xe)
        for i, k in enumerate(V):
            xn[k] = xe[k] + dv[i]
        Aqv = A[Q_, V]
        dq = dt * f[Q_] + 0.5 * dt * (Aqv @ dv)
        for i, k in enumerate(Q_):
            xn[k] = xe[k] + dq[i]
        zn = self.z_from_x(xn, ze)
        for jf, k in enumerate(kf):
            zn[k] = mu0[jf] + fade * (ze[k] - mu0[jf])
        G = ca.SX.zeros(n, n)
        pos = {k: j for j, k in enumerate(K)}
        rows_q = [pos[k] for k in Q_]
        rows_v = [pos[k] for k in V]
        ncol = Ax.size2()
        G[rows_v, :ncol] = D
        G[rows_q, :ncol] = dt * Ax[Q_, :] + 0.5 * dt * (Aqv @ D)
        cols = list(range(lay.n_x)) + list(range(lay.dist_slice.start, n))  # z has the biases in between
        Gz = ca.SX.zeros(n, n)
        Gz[:, cols] = G[:, :ncol]
        G = Gz
        Phi = ca.SX.eye(n) + G
        for k in kf:
            Phi[k, k] = fade
        F = Phi @ J
        Fq = Phi @ Jh
        Pn = F @ P0 @ F.T + Fq @ (ca.diag(q) * dt) @ Fq.T
        for jf, k in enumerate(kf):
            Pn[k, k] = Pn[k, k] + (1 - fade * fade) * sd0[jf] ** 2
        # 4. update (the measurement Jacobian at the predicted state, by AD), in two branches:
        # the friction as predicted ("kept"), and freshly drawn from its prior ("jumped": the
        # robot met other ground, with probability h per step)
        zm = ca.SX.sym("zm", n)
        ym = self.measure(name, zm, u1, p)
        meas = ca.Function("meas", [zm, u1, p], [ym, ca.jacobian(ym, zm)])

        nw = len(spec.wheels)
        bs = lay.bias_slice.start

        def update(zp, Pp, yh, H):
            # the accelerations the model predicts carry a relative model error kappa (the parameters'
            # mismatch): the accelerometer's variance grows with them
            acc = [yh[nw + 1] - zp[bs + 1], yh[nw + 2] - zp[bs + 2]]
            rr = ca.vertcat(*[r[i] for i in range(nw + 1)], r[nw + 1] + (kappa * acc[0]) ** 2,
                            r[nw + 2] + (kappa * acc[1]) ** 2, *[r[i] for i in range(nw + 3, ny)])
            S = H @ Pp @ H.T + ca.diag(rr)
            L = _cholesky(S)
            e = _forward(L, y - yh)
            U = _forward(L, H @ Pp)
            nis = ca.dot(e, e)
            ll = -0.5 * nis - sum(ca.log(L[i, i]) for i in range(L.size1())) - 0.5 * L.size1() * LOG_2PI
            return zp + U.T @ e, Pp - U.T @ U, ll, nis

        znc = clipped(zn)
        yh, H = meas(znc, u1, p)
        yh = yh + H[:, kf] @ (zn[kf] - znc[kf])
        zk, Pk, llk, nis = update(zn, Pn, yh, H)
        zj, Pj = ca.SX(zn), ca.SX(Pn)
        for jf, k in enumerate(kf):
            zj[k] = mu0[jf]
            Pj[k, :] = 0
            Pj[:, k] = 0
            Pj[k, k] = sd0[jf] ** 2
        zj, Pj, lq_onset_j = onset_bounds(zj, Pj)
        yj = yh + H[:, kf] @ (zj[kf] - zn[kf])  # the jumped branch's measurement, linear in the friction
        zj, Pj, llj, nis_j = update(zj, Pj, yj, H)
        # 5. what this mode's rolling wheels prove now (at the kept branch's posterior), and with
        # what is carried from earlier (only while every wheel of that friction rolls here)
        zkc = clipped(zk)
        x1, p1 = self.full_x(zkc), self.full_p(zkc, p)
        out = self.model.function(f"{name}_outputs").call({"x": x1, "u": u1, "p": p1})
        dem = dict(zip(self.model.labels(f"{name}_outputs", "friction"), ca.vertsplit(out["friction"])))
        load = dict(zip(self.model.labels(f"{name}_outputs", "normal_load"), ca.vertsplit(out["normal_load"])))
        lows, proven = [], []
        for jf, fname in enumerate(lay.friction):
            lo = ca.SX(0.0)
            for w in spec.friction[fname]:
                if w in mode.rolling:
                    lo = ca.fmax(lo, dem[f"demand_{w}"] / ca.fmax(load[f"N_{w}"], 1e-9))
            lo = ca.fmin(lo, mu_max[jf])
            lows.append(lo)
            rolls = all(w in mode.rolling for w in spec.friction[fname])
            proven.append(ca.fmin(ca.fmax(lo, carried[jf]), mu_max[jf]) if rolls else lo)

        def log_mass(z1, P1):
            """log P(every friction inside its proven interval) under N(z1, P1)."""
            total = 0
            for jf, k in enumerate(kf):
                s = ca.sqrt(P1[k, k] + 1e-30)
                a_ = ca.fmin(ca.fmax((proven[jf] - z1[k]) / s, -30.0), 30.0)
                b_ = ca.fmin(ca.fmax((mu_max[jf] - z1[k]) / s, a_), 30.0)
                total = total + _std_interval(a_, b_)[2]
            return total

        # the mode's likelihood: the measurement's, over both branches (the onset condition enters the
        # transition probabilities instead: see step); the branches' evidence adds the bounds
        a_k = ca.log(1 - h) + llk
        a_j = ca.log(h) + llj
        top = ca.fmax(a_k, a_j)
        ll = top + ca.log(ca.exp(a_k - top) + ca.exp(a_j - top))
        b_k = a_k + lq_onset + log_mass(zk, Pk)
        b_j = a_j + lq_onset_j + log_mass(zj, Pj)
        top2 = ca.fmax(b_k, b_j)
        ek, ej = ca.exp(b_k - top2), ca.exp(b_j - top2)
        wk, wj = ek / (ek + ej), ej / (ek + ej)
        z1 = wk * zk + wj * zj
        dk, dj = zk - z1, zj - z1
        P1 = wk * (Pk + dk @ dk.T) + wj * (Pj + dj @ dj.T)
        # the friction reported: conditioned on the proven interval
        reps, vars_ = [], []
        for jf, k in enumerate(kf):
            s = ca.sqrt(P1[k, k] + 1e-30)
            a_ = ca.fmin(ca.fmax((proven[jf] - z1[k]) / s, -30.0), 30.0)
            b_ = ca.fmin(ca.fmax((mu_max[jf] - z1[k]) / s, a_), 30.0)
            mm, vv, _ = _std_interval(a_, b_)
            reps.append(ca.fmin(ca.fmax(z1[k] + s * mm, proven[jf]), mu_max[jf]))
            vars_.append(ca.fmin(ca.fmax(vv, 1e-8), 1.0) * s * s)
        nis = ca.if_else(wj > 0.5, nis_j, nis)  # the NIS of the branch that carries the estimate
        ins = [z0, P0t, u0, u1, y, dt, p, q, r, v_seed, need, onset, mu_max, mu0, sd0, h, fade, carried, kappa]
        if debug:
            return ca.Function("debug", ins, [zt, ze, zn, zk, zj, llk, llj, lq_onset, lq_onset_j, yh,
                                              sym_to_tri(Pn, n)])
        return ca.Function(f"mode_{name}", ins,
                           [z1, sym_to_tri(P1, n), ll, nis, ca.vertcat(*lows), wj, ca.vertcat(*reps),
                            ca.vertcat(*vars_)])

    def _settings(self, s):
        n, ny, nf = self.n, len(self.layout.measurements), len(self.layout.friction)
        q, r = s[:n], s[n:n + ny]
        k = n + ny
        return (q, r, s[k], s[k + 1], s[k + 2], s[k + 3:k + 3 + nf], s[k + 3 + nf:k + 3 + 2 * nf],
                s[k + 3 + 2 * nf:k + 3 + 3 * nf], s[k + 3 + 3 * nf], s[k + 4 + 3 * nf], s[k + 5 + 3 * nf])

    def _combine(self, Zs, Ps, prob):
        zc = sum((prob[j] * Zs[j] for j in range(self.M)), ca.SX.zeros(self.n, 1))
        Pc = ca.SX.zeros(self.n, self.n)
        for j in range(self.M):
            d = Zs[j] - zc
            Pc = Pc + prob[j] * (Ps[j] + d @ d.T)
        return zc, Pc

    def step(self) -> ca.Function:
        n, M, lay, spec = self.n, self.M, self.layout, self.spec
        ny, nt, nf = len(lay.measurements), tri_size(self.n), len(lay.friction)
        Zv, Pv = ca.SX.sym("Z", n * M), ca.SX.sym("P", nt * M)
        prob, bound = ca.SX.sym("prob", M), ca.SX.sym("bound", nf)
        u0, u1 = ca.SX.sym("u0", self.nu), ca.SX.sym("u1", self.nu)
        y, dt = ca.SX.sym("y", ny), ca.SX.sym("dt")
        p = ca.SX.sym("p", self.np)
        s = ca.SX.sym("s", len(self.settings_labels))
        q, r, rate_on, rate_off, v_seed, mu_max, mu0, sd0, rate_jump, length, kappa = self._settings(s)
        h = 1 - ca.exp(-rate_jump * dt)
        Z = [Zv[j * n:(j + 1) * n] for j in range(M)]
        Ps = [tri_to_sym(Pv[j * nt:(j + 1) * nt], n) for j in range(M)]
        # seed directions and onset bounds: the all-rolling mode's forces at the combined estimate
        zc_prev, _ = self._combine(Z, [ca.SX.zeros(n, n)] * M, prob)
        xc, pc = self.full_x(zc_prev), self.full_p(zc_prev, p)
        for k in lay.friction:  # (rolling forces do not depend on friction; keep p valid)
            idx = self.model.parameter_names.index(k)
            pc[idx] = ca.fmin(ca.fmax(pc[idx], 0.0), mu_max[lay.friction.index(k)])
        held_all = self.model.function("velocity_reset").call(
            {"x": xc, "select": ca.DM.ones(len(spec.rows)), "slip_target": ca.DM.zeros(len(spec.rows)),
             "p": pc})["x_new"]
        o = self.model.function(f"{spec.all_rolling}_outputs").call({"x": held_all, "u": u0, "p": pc})
        cf = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "constraint_force"),
                      ca.vertsplit(o["constraint_force"])))
        need = ca.vertcat(*[cf[row] for row in spec.rows])
        fr = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "friction"), ca.vertsplit(o["friction"])))
        ld = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "normal_load"), ca.vertsplit(o["normal_load"])))
        onset = ca.vertcat(*[fr[f"demand_{w}"] / ca.fmax(ld[f"N_{w}"], 1e-9) for w in spec.wheels])
        # friction fades with the distance travelled (correlation length of the ground)
        speed = ca.sqrt(xc[self._i["xdot_c"]] ** 2 + xc[self._i["ydot_c"]] ** 2)
        fade = ca.exp(-speed * dt / length)
        # the carried bound holds while the wheels it was proven on keep rolling
        rolling_prob = []
        for fname in lay.friction:
            rolling_prob.append(sum((prob[j] for j, m in enumerate(spec.modes)
                                     if all(w in m.rolling for w in spec.friction[fname])), ca.SX(0)))
        carried = ca.vertcat(*[fade * bound[jf] for jf in range(nf)])
        # 1. mixing.  A rolling wheel starts to slide when it needs more friction than it has: having
        # rolled with the proven bound l, it slides within the step if mu lies between l and what it
        # needs now, d: from mode i the hazard P_i(l < mu <= d) / P_i(mu > l), at least the prior
        # rate's (slides the model does not explain).  A sliding wheel sticks at the prior rate.
        kf_all = {fname: lay.param_slice.start + lay.param_names.index(fname) for fname in lay.friction}
        wheel_f = {w: next(f for f, ws in spec.friction.items() if w in ws) for w in spec.wheels}
        p_floor = 1 - ca.exp(-rate_on * dt)

        def log_q(x):  # log(1 - Phi(x))
            xa = ca.fabs(x)
            lq = _log_phi(xa) - ca.log(_mills_pos(xa))
            return ca.if_else(x >= 0, lq, ca.log(ca.fmax(1 - ca.exp(lq), 1e-30)))

        onset_p = []
        for i in range(M):
            row = []
            for iw, w in enumerate(spec.wheels):
                jf = lay.friction.index(wheel_f[w])
                k = kf_all[wheel_f[w]]
                sd = ca.sqrt(Ps[i][k, k] + 1e-30)
                b_d = ca.fmin(ca.fmax((onset[iw] - Z[i][k]) / sd, -30.0), 30.0)
                b_l = ca.fmin(ca.fmax((carried[jf] - Z[i][k]) / sd, -30.0), 30.0)
                hazard = ca.if_else(b_d > b_l, 1 - ca.exp(log_q(b_d) - log_q(b_l)), 0.0)
                row.append(ca.fmin(ca.fmax(hazard, p_floor), 1.0))
            onset_p.append(row)
        Pi = spec._transition(dt, rate_on, rate_off, ca.exp, ca.SX, onset_p)
        c = [sum((Pi[i][j] * prob[i] for i in range(M)), ca.SX(0)) for j in range(M)]
        outs = []
        for j, mode in enumerate(spec.modes):
            w = [Pi[i][j] * prob[i] / c[j] for i in range(M)]
            z0 = sum((w[i] * Z[i] for i in range(M)), ca.SX.zeros(n, 1))
            P0 = ca.SX.zeros(n, n)
            for i in range(M):
                d = Z[i] - z0
                P0 = P0 + w[i] * (Ps[i] + d @ d.T)
            outs.append(self.mode_function(mode).call([z0, sym_to_tri(P0, n), u0, u1, y, dt, p, q, r, v_seed,
                                                       need, onset, mu_max, mu0, sd0, h, fade, carried,
                                                       kappa]))
        ll = ca.vertcat(*[o[2] for o in outs])
        nis = ca.vertcat(*[o[3] for o in outs])
        logw = [ca.log(c[j]) + ll[j] for j in range(M)]
        top = logw[0]
        for v in logw[1:]:
            top = ca.fmax(top, v)
        e = [ca.exp(v - top) for v in logw]
        tot = sum(e[1:], e[0])
        pr = [ca.fmax(v / tot, P_FLOOR) for v in e]
        tot2 = sum(pr[1:], pr[0])
        pr = ca.vertcat(*[v / tot2 for v in pr])
        Zs = [o[0] for o in outs]
        Pn = [tri_to_sym(o[1], n) for o in outs]
        # the combination reported: each mode's friction conditioned on its proven interval
        kf = [lay.param_slice.start + lay.param_names.index(fn) for fn in lay.friction]
        Zr, Pr = [], []
        for j, o in enumerate(outs):
            zr, Pj = ca.SX(Zs[j]), ca.SX(Pn[j])
            for jf, k in enumerate(kf):
                zr[k] = o[6][jf]
                scale = ca.sqrt(o[7][jf] / (Pj[k, k] + 1e-30))
                Pj[k, :] = Pj[k, :] * scale
                Pj[:, k] = Pj[:, k] * scale
            Zr.append(zr)
            Pr.append(Pj)
        zc, Pc = self._combine(Zr, Pr, pr)
        p_slide = ca.vertcat(*[sum((pr[j] for j, m in enumerate(spec.modes) if m.slides(w)), ca.SX(0))
                               for w in spec.wheels])
        new_bound = []
        for jf, fname in enumerate(lay.friction):
            now = sum((pr[j] * outs[j][4][jf] for j in range(M)), ca.SX(0))
            keep = sum((pr[j] for j, m in enumerate(spec.modes)
                        if all(w in m.rolling for w in spec.friction[fname])), ca.SX(0))
            new_bound.append(ca.fmax(now, carried[jf] * keep))
        new_bound = ca.vertcat(*new_bound)
        p_jump = sum((pr[j] * outs[j][5] for j in range(M)), ca.SX(0))
        return ca.Function(
            "imm_step", [Zv, Pv, prob, bound, u0, u1, y, dt, p, s],
            [ca.vertcat(*Zs), ca.vertcat(*[sym_to_tri(P, n) for P in Pn]), pr, new_bound, zc, sym_to_tri(Pc, n),
             ll, nis, p_slide, p_jump],
            ["Z", "P", "prob", "bound", "u0", "u1", "y", "dt", "p", "s"],
            ["Z_new", "P_new", "prob_new", "bound_new", "z", "Pz", "loglik", "nis", "p_slide", "p_jump"])

    def fix(self) -> ca.Function:
        n, M, lay = self.n, self.M, self.layout
        if not lay.fixes:
            raise InputError("this filter has no position states (build it with position fixes)")
        nt = tri_size(n)
        Zv, Pv = ca.SX.sym("Z", n * M), ca.SX.sym("P", nt * M)
        prob, yf, rf = ca.SX.sym("prob", M), ca.SX.sym("fix", 2), ca.SX.sym("r_fix")
        H = ca.SX.zeros(2, n)
        H[0, lay.z_index("x_c")] = 1.0
        H[1, lay.z_index("y_c")] = 1.0
        Zs, Ps, ll = [], [], []
        for j in range(M):
            z, P = Zv[j * n:(j + 1) * n], tri_to_sym(Pv[j * nt:(j + 1) * nt], n)
            S = H @ P @ H.T + rf * ca.SX.eye(2)
            L = _cholesky(S)
            e = _forward(L, yf - H @ z)
            U = _forward(L, H @ P)
            Zs.append(z + U.T @ e)
            Ps.append(sym_to_tri(P - U.T @ U, n))
            ll.append(-0.5 * ca.dot(e, e) - ca.log(L[0, 0]) - ca.log(L[1, 1]) - LOG_2PI)
        top = ll[0]
        for v in ll[1:]:
            top = ca.fmax(top, v)
        e = [prob[j] * ca.exp(ll[j] - top) for j in range(M)]
        tot = sum(e[1:], e[0])
        pr = ca.vertcat(*[ca.fmax(v / tot, P_FLOOR) for v in e])
        pr = pr / ca.sum1(pr)
        return ca.Function("imm_fix", [Zv, Pv, prob, yf, rf], [ca.vertcat(*Zs), ca.vertcat(*Ps), pr, ca.vertcat(*ll)],
                           ["Z", "P", "prob", "fix", "r_fix"], ["Z_new", "P_new", "prob_new", "loglik"])


# ----------------------------------------------------------------------------------------
# The filter
# ----------------------------------------------------------------------------------------
@dataclass
class IMMStep:
    """What one step found: mode probabilities, per wheel the probability that it slides,
    the alarm (the largest of these above the threshold), per mode the log-likelihood and
    NIS of its innovation."""

    probabilities: dict
    p_slide: dict
    alarm: bool
    loglik: np.ndarray
    nis: np.ndarray


@dataclass
class IMMRun:
    """A whole run of the filter: per sample (N) the combined estimate z (N, n), its
    covariance (N, n, n), the mode probabilities (N, M), per wheel P(slides) (N, n_w),
    the NIS of the most probable mode, the friction lower bound (N, n_f)."""

    t: np.ndarray
    z: np.ndarray
    Pz: np.ndarray
    prob: np.ndarray
    p_slide: np.ndarray
    nis: np.ndarray
    mu_lower: np.ndarray
    layout: Layout
    modes: tuple
    wheels: tuple
    p_jump: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.einsum("nii->ni", self.Pz), 0.0))

    def column(self, label: str) -> np.ndarray:
        return self.z[:, self.layout.z_index(label)]

    def alarm(self, threshold: float = 0.97) -> np.ndarray:
        return self.p_slide.max(axis=1) > threshold


_FUNCTION_CACHE: dict = {}


def filter_functions(model: Model, modes=None, estimate=None, fixes: bool = False):
    """The (cached) IMMFunctions and their CasADi step (and fix) functions of a model."""
    key = (str(model.folder.resolve()), model.manifest["model"].get("structure_hash"),
           tuple(modes) if modes else None, tuple(estimate or ()), bool(fixes))
    hit = _FUNCTION_CACHE.get(key)
    if hit is None:
        spec = HybridSpec.from_model(model, modes)
        layout = make_layout(model, spec, estimate, fixes)
        fns = IMMFunctions(model, spec, layout)
        hit = (fns, fns.step(), fns.fix() if fixes else None)
        _FUNCTION_CACHE[key] = hit
    return hit


def friction_ceiling(model: Model, p, name: str) -> float:
    """The largest value of a friction parameter the model's parameter condition allows
    (others as in p): 0.99 of where its margin reaches zero, by bisection (inf without one)."""
    if "parameter_check" not in model.manifest["functions"]:
        return 1e3
    f = model.function("parameter_check")
    k = model.parameter_names.index(name)

    def ok(v):
        q = np.array(p, dtype=float)
        q[k] = v
        return bool(np.all(np.array(f(q)).ravel() > 0))

    lo, hi = 0.0, 1.0
    while ok(hi) and hi < 1e3:
        lo, hi = hi, 2 * hi
    if hi >= 1e3:
        return 1e3
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return 0.99 * lo


class SlipIMM:
    """IMM slip detector and friction estimator (see the module doc).

    model: the generated model; p: the filter's parameter vector (its friction
    entries and any other estimated ones are the prior means); sensors: the
    SensorSpec the data come from (noise variances, rate, position fixes); tuning:
    Tuning; estimate: parameters to estimate besides the friction coefficients
    (e.g. ("r",) or ("r_r", "r_l")); prior_std: the prior standard deviation of each
    estimated parameter (dict name -> value; friction default 0.25, others 5 % of the
    value); x0: the initial model state (13; default at rest at the origin); P0_state:
    initial variances of the model states in z (default 1e-8 positions, 1e-6
    velocities); modes: the hypotheses (default: every mode of the model); backend:
    "casadi" (CasADi's virtual machine) or "c" (the exported C, compiled once with the
    host compiler: wmrgen.estimation.cexport).

    step(u, y, dt=None, fix=None) runs one step; run(data) a whole SensorData record."""

    def __init__(self, model: Model | str, p=None, sensors: SensorSpec | None = None,
                 tuning: Tuning | None = None, estimate=(), prior_std: dict | None = None, x0=None,
                 P0_state=None, modes=None, backend: str = "casadi"):
        self.model = model if isinstance(model, Model) else Model(model)
        m = self.model
        self.sensors = (sensors or SensorSpec()).checked()
        self.tuning = (tuning or Tuning()).checked()
        if backend not in ("casadi", "c"):
            raise InputError(f"backend must be 'casadi' or 'c', got {backend!r}")
        self.fns, self._step_fn, self._fix_fn = filter_functions(m, modes, estimate, self.sensors.has_fixes)
        self.spec, self.layout = self.fns.spec, self.fns.layout
        lay = self.layout
        self.p = m.parameters() if p is None else m.check_parameters(p).copy()
        prior_std = dict(prior_std or {})
        for k in prior_std:
            if k not in lay.param_names:
                raise InputError(f"prior_std: {k!r} is not estimated (estimated: {', '.join(lay.param_names)})")
        self.modes = self.spec.mode_names
        self.M, self.n = len(self.modes), lay.n
        x0 = np.zeros(len(m.state_labels)) if x0 is None else vector(x0, "x0", m.state_labels)
        self._x_full = x0.copy()
        z = np.r_[x0[list(lay.state_index)], np.zeros(3), self.p[list(lay.param_index)]]
        if P0_state is None:
            var_x = np.array([1e-6 if "dot" in m.state_labels[k] else 1e-8 for k in lay.state_index])
        else:
            var_x = np.broadcast_to(np.asarray(P0_state, float), (lay.n_x,)).copy()
            if np.any(~np.isfinite(var_x)) or np.any(var_x <= 0):
                raise InputError("P0_state must be positive variances")
        s = self.sensors
        var_b = np.array([s.gyro_bias, s.accel_bias, s.accel_bias]) ** 2 + 1e-12
        var_t = []
        self.prior_std = {}
        for name, val in zip(lay.param_names, self.p[list(lay.param_index)]):
            sd = prior_std.get(name, 0.25 if name in lay.friction else 0.05 * abs(val))
            self.prior_std[name] = scalar(sd, f"prior_std[{name}]", minimum=0, exclusive=True)
            var_t.append(self.prior_std[name] ** 2)
        P = np.diag(np.r_[var_x, var_b, var_t])
        self.Z = np.tile(z, (self.M, 1))                       # (M, n)
        self.P = np.tile(P, (self.M, 1, 1))                    # (M, n, n)
        self.prob = np.full(self.M, 1e-3)
        self.prob[self.modes.index(self.spec.all_rolling)] = 1.0
        self.prob /= self.prob.sum()
        self._u_prev = None
        self.settings = self.settings_vector()
        self.backend = backend
        self._c = None
        if backend == "c":
            from .cexport import compiled_filter
            self._c = compiled_filter(m, self)
        self.last: IMMStep | None = None
        self.bound = np.zeros(len(lay.friction))  # the proven lower bound of each friction parameter
        self.p_jump = 0.0
        self._reported = None                     # (z, Pz) of the last step

    # --- settings ---------------------------------------------------------------------
    def settings_vector(self) -> np.ndarray:
        lay, s, tu = self.layout, self.sensors, self.tuning
        q = []
        for lab in lay.labels:
            if lab in ("xdot_c", "ydot_c"):
                q.append(tu.q_velocity)
            elif lab == "phidot":
                q.append(tu.q_yaw_rate)
            elif lab.startswith("thetadot_"):
                q.append(tu.q_wheel_rate)
            elif lab == "b_gyro":
                q.append(s.gyro_bias_walk ** 2 + 1e-14)
            elif lab.startswith("b_acc"):
                q.append(s.accel_bias_walk ** 2 + 1e-14)
            elif lab in lay.friction:
                q.append(tu.q_friction)
            elif lab in lay.param_names:
                q.append(tu.q_other * self.p[self.model.parameter_names.index(lab)] ** 2 + 1e-18)
            else:
                q.append(tu.q_position)
        r = []
        for lab in lay.measurements:
            if lab.startswith("encoder_"):
                r.append(s.lsb ** 2 / 12 + tu.encoder_floor)
            elif lab == "gyro":
                r.append(s.gyro_noise ** 2)
            else:
                r.append(s.accel_noise ** 2)
        r = np.array(r) * tu.r_scale
        mu_max = [friction_ceiling(self.model, self.p, f) for f in lay.friction]
        mu0 = [self.p[self.model.parameter_names.index(f)] for f in lay.friction]
        sd0 = [self.prior_std[f] for f in lay.friction]
        return np.r_[q, r, tu.rate_on, tu.rate_off, tu.v_seed, mu_max, mu0, sd0, tu.rate_jump, tu.friction_length,
                     tu.accel_model_error]

    # --- estimates ----------------------------------------------------------------------
    def _combined(self):
        z = self.prob @ self.Z
        d = self.Z - z
        return z, np.einsum("j,jab->ab", self.prob, self.P + d[:, :, None] * d[:, None, :])

    @property
    def z(self) -> np.ndarray:
        """The combined estimate of z (layout.labels); its friction entries conditioned on
        the interval the data prove (see the module doc)."""
        return (self._reported or self._combined())[0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return (self._reported or self._combined())[1].copy()

    @property
    def state(self) -> np.ndarray:
        """The combined estimate of the model state x (13): the states the filter carries,
        and the others (e.g. rho, zeta) integrated from the estimate (dead reckoning)."""
        x = self._x_full.copy()
        x[list(self.layout.state_index)] = self.z[:self.layout.n_x]
        return x

    @property
    def parameters(self) -> np.ndarray:
        p = self.p.copy()
        p[list(self.layout.param_index)] = self.z[self.layout.param_slice]
        return p

    @property
    def param_std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance)[self.layout.param_slice])

    @property
    def biases(self) -> np.ndarray:
        return self.z[self.layout.bias_slice]

    @property
    def probabilities(self) -> dict:
        return dict(zip(self.modes, self.prob))

    @property
    def mu_lower(self) -> np.ndarray:
        """Per friction parameter: the lower bound rolling proves (the probability-weighted
        friction the rolling wheels need per unit load, carried while they keep rolling and
        fading with the distance travelled); the reported estimate is never below it."""
        return self.bound.copy()

    # --- stepping ----------------------------------------------------------------------
    def _inputs(self, u, y, dt):
        u = vector(u, "u", self.model.input_labels)
        y = vector(y, "y", self.layout.measurements)
        dt = self.sensors.dt if dt is None else scalar(dt, "dt", minimum=0, exclusive=True)
        return u, y, dt

    def step(self, u, y, dt: float | None = None, fix=None) -> IMMStep:
        """One step: u the torques at the end of the step (at the sensor sample; the
        torques of the previous call are taken for its start), y the sensor values
        (layout.measurements), dt [s] (default: the sensor period), fix an optional
        position fix (x_c, y_c)."""
        u, y, dt = self._inputs(u, y, dt)
        u0 = u if self._u_prev is None else self._u_prev
        if fix is not None:
            if not self.layout.fixes:
                raise InputError("fix: this filter was built without position fixes (SensorSpec.fix_rate = 0)")
            fix = vector(fix, "fix", ("x_c", "y_c"))
        n, M, nt = self.n, self.M, tri_size(self.n)
        Pt = np_to_tri(self.P)
        args = (self.Z.ravel(), Pt.ravel(), self.prob, self.bound, u0, u, y, dt, self.p, self.settings)
        if self._c is not None:
            out = self._c.step(*args)
        else:
            out = [np.array(v).ravel() for v in self._step_fn(*args)]
        Zn, Pn, prob, bound, zc, Pc, ll, nis, p_slide, p_jump = out
        if not all(np.all(np.isfinite(v)) for v in (Zn, Pn, prob, zc, Pc)):
            raise InputError("the filter step produced non-finite values (y or u far from the model's range?)")
        self.Z, self.P, self.prob, self.bound = Zn.reshape(M, n), tri_to_np(Pn.reshape(M, nt), n), prob, bound
        self._reported = (zc, tri_to_np(Pc, n))
        self.p_jump = float(p_jump[0])
        if fix is not None:
            r = self._fix_fn(self.Z.ravel(), np_to_tri(self.P).ravel(), self.prob, fix, self.sensors.fix_noise ** 2)
            Zn, Pn, prob = (np.array(v).ravel() for v in r[:3])
            self.Z, self.P, self.prob = Zn.reshape(M, n), tri_to_np(Pn.reshape(M, nt), n), prob
            z, P = self._combined()
            kf = [self.layout.z_index(f) for f in self.layout.friction]
            z[kf] = zc[kf]  # the fix moves the friction hardly at all: keep the conditioned estimate
            self._reported = (z, P)
        self._dead_reckon(u, dt)
        self._u_prev = u
        ps = dict(zip(self.spec.wheels, p_slide))
        self.last = IMMStep(self.probabilities, ps, bool(max(p_slide) > self.tuning.threshold), ll, nis)
        return self.last

    def _dead_reckon(self, u, dt):
        hidden = [k for k in range(len(self.model.state_labels)) if k not in self.layout.state_index]
        if not hidden:
            return
        mode = self.modes[int(np.argmax(self.prob))]
        x = self.state
        xd = self.model.rhs(mode, x, u, self.parameters)
        self._x_full[hidden] = x[hidden] + dt * xd[hidden]

    def run(self, data: SensorData) -> IMMRun:
        """The filter over a whole record (from its current estimate; the first sample is
        taken as the initial time, its values are not used)."""
        if not isinstance(data, SensorData):
            raise InputError(f"data must be a SensorData (simulate_sensors), got {type(data).__name__}")
        if data.y.shape[1] != len(self.layout.measurements):
            raise InputError(f"data: y has {data.y.shape[1]} columns, the filter reads {len(self.layout.measurements)} "
                             f"({', '.join(self.layout.measurements)})")
        N, n, M = len(data.t), self.n, self.M
        if self._c is not None:
            return self._c.run(self, data)
        zs, Ps, probs = np.zeros((N, n)), np.zeros((N, n, n)), np.zeros((N, M))
        ps, nis = np.zeros((N, len(self.spec.wheels))), np.full(N, np.nan)
        low = np.zeros((N, len(self.layout.friction)))
        jump = np.zeros(N)
        zs[0], Ps[0], probs[0] = self.z, self.covariance, self.prob
        self._u_prev = data.u[0]
        fixes = data.has_fix
        for k in range(1, N):
            st = self.step(data.u[k], data.y[k], data.t[k] - data.t[k - 1],
                           fix=data.fix[k] if (fixes[k] and self.layout.fixes) else None)
            zs[k], Ps[k], probs[k] = self.z, self.covariance, self.prob
            ps[k] = list(st.p_slide.values())
            nis[k] = st.nis[int(np.argmax(self.prob))]
            low[k] = self.bound
            jump[k] = self.p_jump
        return IMMRun(data.t.copy(), zs, Ps, probs, ps, nis, low, self.layout, self.modes, self.spec.wheels, jump)


def with_tuning(tuning: Tuning, **changes) -> Tuning:
    return replace(tuning, **changes).checked()


__all__ = [
    "BIAS_LABELS",
    "IMMFunctions",
    "IMMRun",
    "IMMStep",
    "Layout",
    "SlipIMM",
    "Tuning",
    "filter_functions",
    "make_layout",
    "np_to_tri",
    "tri_size",
    "tri_to_np",
    "with_tuning",
]
