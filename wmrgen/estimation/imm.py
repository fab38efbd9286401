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

The step is one CasADi SX function (``IMMFunctions.step``, in ``imm_functions``), evaluated by CasADi from
Python or exported to C (``wmrgen.estimation.cexport``); the position-fix update
is a second one (``IMMFunctions.fix``).
"""


from __future__ import annotations

import numpy as np

from ..base.errors import InputError
from ..model import Model
from ..validate import scalar, vector
from .gaussian import np_to_tri, tri_size, tri_to_np
from .imm_functions import filter_functions
from .records import IMMRun, IMMStep
from .sensors import SensorData, SensorSpec
from .tuning import Tuning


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
        self._reported: tuple[np.ndarray, np.ndarray] | None = None  # (z, Pz) of the last step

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
        variances = []
        for lab in lay.measurements:
            if lab.startswith("encoder_"):
                variances.append(s.lsb ** 2 / 12 + tu.encoder_floor)
            elif lab == "gyro":
                variances.append(s.gyro_noise ** 2)
            else:
                variances.append(s.accel_noise ** 2)
        r = np.array(variances) * tu.r_scale
        mu_max = [self.model.friction_ceiling(f, self.p) for f in lay.friction]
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
