"""Minimum-time point-to-point motion on the no-slip model with friction cones, solved fast.

``solve_min_time()`` transcribes the problem of issue 13 (rest at the start pose to rest
at a target pose, |T| <= T_max, the per-wheel friction cones of ``export_model``) by
multiple shooting with one RK4 step per interval, and solves it with IPOPT.  What makes
it fast, each measured in ``benchmarks/bench_ocp.py`` (the naive Opti formulation of the
issue takes minutes or fails; this one solves in a fraction of a second):

1. **Scaling.**  Every decision variable and every constraint is O(1): states divided by
   their size along the initial guess (at least 1), torques by T_max, lateral forces by
   the static friction limit mu N, the squared cone by (mu N)^2, the shooting defects by
   the state scales.  Unscaled, the squared cone is ~1e3 N^2 next to metres and radians,
   and IPOPT's steps degrade (``scaling=False``: measured in the benchmark).
2. **An initial guess that is a motion.**  A cubic Hermite path of the reference point
   from the start pose to the target pose, with the tangents along the two headings,
   traversed with a rest-to-rest smooth step in a duration estimated from the friction
   acceleration sum(mu N) / m (m: the translational entry of the generated mass matrix),
   its velocities projected onto the rolling constraints with the generated mass-metric
   ``velocity_reset``.  Torques and lateral forces start at zero.
3. **Expanded SX graphs and the exact Hessian.**  The whole NLP is one SX graph (the
   generated functions are SX; one RK4 step and the cones are mapped over the
   intervals), so IPOPT gets exact sparse first and second derivatives cheaply.
4. **Only the states that matter.**  The generated dynamics of the pose and velocities do
   not depend on the wheel angles and rolled distances (theta, rho, zeta: cyclic
   coordinates), so they are dropped from the NLP (``reduced_indices``: the closure of
   the target's states under "the right-hand side of a kept state depends on");
   afterwards the full state is recovered by the same RK4 on the full model with the
   optimal torques, which reproduces the kept states exactly (``Plan.reduction_error``).
5. **No redundant end conditions.**  In no-slip the rolling constraints fix the five
   velocities from the two wheel rates, so "at rest" is imposed on the wheel rates only
   (the other three follow; imposing them too makes the constraint Jacobian rank
   deficient at the solution).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..model import Model
from ..validate import scalar
from .export import OcpModel, export_model

POSE = ("x_c", "y_c", "phi")


def rk4(f, x, u, h, steps: int = 1):
    """`steps` classical RK4 steps of length h / steps for xdot = f(x, u) (symbolic or numeric)."""
    h = h / steps
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def reduced_indices(om: OcpModel, keep=POSE) -> list[int]:
    """The states needed to predict the states `keep` (labels) and every output of the mode:
    the smallest set containing `keep`, closed under "the right-hand side of a kept state,
    or an output, depends on this state" (computed from the generated expressions)."""
    labels = list(om.x_labels)
    missing = [k for k in keep if k not in labels]
    if missing:
        raise InputError(f"keep: unknown state labels {missing}; states: {', '.join(labels)}")
    outs = ca.vertcat(om.cone_sq_expr, om.lat_balance_expr, om.normal_load_expr)
    needed = {i for i in range(len(labels)) if ca.depends_on(outs, om.x[i])}
    needed |= {labels.index(k) for k in keep}
    while True:
        grown = set(needed)
        for i in needed:
            grown |= {j for j in range(len(labels)) if ca.depends_on(om.f_expl_expr[i], om.x[j])}
        if grown == needed:
            return sorted(needed)
        needed = grown


@dataclass
class Replay:
    """An open-loop replay of a plan's torques in the hybrid simulator."""
    results: object  # wmrgen.Results
    position_error: float  # |C(T) - target| [m] at the plan's end time
    heading_error: float  # phi(T) - target [rad]
    speed_at_end: float  # |v_C(T)| [m/s]
    slipped: bool
    time_slipping: float  # [s] outside mode noslip
    switches: int
    seconds: float  # wall time of the simulation


@dataclass
class Plan:
    """A solved minimum-time plan: t (N + 1,), U (N, nu) [N m], X (N + 1, nx) (full state,
    recovered by RK4 with the optimal torques), lat (N, n_lat) [N], T [s], and IPOPT's report."""
    t: np.ndarray
    U: np.ndarray
    X: np.ndarray
    lat: np.ndarray
    T: float
    status: str
    success: bool
    iterations: int
    solve_seconds: float  # wall time of the IPOPT call
    build_seconds: float  # building the NLP and the solver
    target: dict
    p: np.ndarray
    reserve: float
    reduced: list[int]
    reduction_error: float  # max |kept states of the NLP - the same states of the full-model RK4|
    om: OcpModel = field(repr=False)

    def cone_values(self) -> np.ndarray:
        """cone_sq / (mu N)^2 of the rolling wheels at every interval start (N, n_wheels); >= 0."""
        f = self.om.friction_cones()
        rows = [k for k, r in enumerate(self.om.cone_rolling) if r]
        out = []
        for k in range(len(self.U)):
            sq, _, _, _, lim = f(self.X[k], self.U[k], self.p, self.lat[k])
            out.append(np.array(sq).ravel()[rows] / np.array(lim).ravel()[rows] ** 2)
        return np.array(out)

    def replay(self, simulator=None, mu=None, **param_overrides) -> Replay:
        """Replay the torques open loop (``wmrgen.PiecewiseConstant``) in the hybrid simulator
        (exact Coulomb friction, switching per wheel) until the plan's end time, with the
        plan's parameters (or `mu`, overrides), and measure the pose error at that time."""
        import wmrgen  # the public simulator API (its modules are being reorganized)
        sim = simulator if simulator is not None else wmrgen.Simulator(self.om.model)
        p = self.p if mu is None and not param_overrides else None
        overrides = dict(param_overrides)
        if mu is not None:
            overrides["mu"] = mu
        law = wmrgen.PiecewiseConstant(self.t, self.U)
        started = time.perf_counter()
        res = sim.run(x0=self.X[0], torques=law, t_end=self.T, p=p, **overrides)
        secs = time.perf_counter() - started
        lab = list(self.om.x_labels)
        end = res.x[-1]
        pos = math.hypot(end[lab.index("x_c")] - self.target["x_c"], end[lab.index("y_c")] - self.target["y_c"])
        speed = math.hypot(end[lab.index("xdot_c")], end[lab.index("ydot_c")])
        slipping = sum(v for mname, v in res.time_in_mode().items() if mname != res.all_roll)
        return Replay(res, pos, float(end[lab.index("phi")] - self.target["phi"]), speed, bool(res.slipped()),
                      float(slipping), len(res.switches), secs)


def _target(target, labels) -> dict:
    if isinstance(target, dict):
        t = {str(k): scalar(v, f"target[{k}]") for k, v in target.items()}
    else:
        try:
            values = list(target)
        except TypeError:
            raise InputError(f"target must be a pose (x_c, y_c, phi) or a dict of state labels, "
                             f"got {target!r}") from None
        if len(values) != len(POSE):
            raise InputError(f"target must be a pose (x_c, y_c, phi) [m, m, rad], got {len(values)} values")
        t = {k: scalar(v, f"target[{k}]") for k, v in zip(POSE, values)}
    bad = [k for k in t if k not in labels]
    if bad:
        raise InputError(f"target: unknown state labels {bad}; states: {', '.join(labels)}")
    for k in POSE:
        t.setdefault(k, 0.0)
    return t


def path_guess(om: OcpModel, p, x0, target: dict, n: int, duration: float) -> np.ndarray:
    """States (n + 1, nx) along a cubic Hermite path of the reference point from x0's pose to
    the target pose (tangents along the start and end headings), traversed with a smooth
    rest-to-rest step in `duration`, velocities projected onto the rolling constraints
    (generated ``velocity_reset``, mass metric)."""
    m = om.model
    lab = list(om.x_labels)
    ix, iy, ip = (lab.index(k) for k in POSE)
    ivx, ivy, ivp = (lab.index(k) for k in ("xdot_c", "ydot_c", "phidot"))
    P0, P1 = np.array([x0[ix], x0[iy]]), np.array([target["x_c"], target["y_c"]])
    phi0, phi1 = float(x0[ip]), float(target["phi"])
    chord = float(np.hypot(*(P1 - P0)))
    tau = np.linspace(0.0, 1.0, n + 1)
    s, ds = 3 * tau ** 2 - 2 * tau ** 3, (6 * tau - 6 * tau ** 2) / duration
    m0, m1 = chord * np.array([math.cos(phi0), math.sin(phi0)]), chord * np.array([math.cos(phi1), math.sin(phi1)])
    h00, h10, h01, h11 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s, -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    d00, d10, d01, d11 = 6 * s ** 2 - 6 * s, 3 * s ** 2 - 4 * s + 1, -6 * s ** 2 + 6 * s, 3 * s ** 2 - 2 * s
    pos = np.outer(h00, P0) + np.outer(h10, m0) + np.outer(h01, P1) + np.outer(h11, m1)
    tan = np.outer(d00, P0) + np.outer(d10, m0) + np.outer(d01, P1) + np.outer(d11, m1)
    if chord > 1e-9:
        phi = np.unwrap(np.arctan2(tan[:, 1], tan[:, 0]))
        phi += phi0 - phi[0]
        phi[-1] = phi1 + 2 * math.pi * round((phi[-1] - phi1) / (2 * math.pi))
        phi = phi + (phi1 - phi[-1]) * s  # end exactly at the target heading
    else:
        phi = phi0 + (phi1 - phi0) * s
    X = np.tile(np.asarray(x0, float), (n + 1, 1))
    X[:, ix], X[:, iy], X[:, ip] = pos[:, 0], pos[:, 1], phi
    X[:, ivx], X[:, ivy] = tan[:, 0] * ds, tan[:, 1] * ds
    X[:, ivp] = np.gradient(phi, tau) / duration
    reset = m.function("velocity_reset")
    held = m.manifest["modes"][om.mode]["held_rows"]
    select = [1.0 if k in held else 0.0 for k in range(len(m.manifest["contact_rows"]))]
    npar = len(m.parameter_names)
    for k in range(n + 1):
        X[k] = np.array(reset(X[k], select, np.zeros(len(select)), p[:npar])[0]).ravel()
    return X


def friction_acceleration(om: OcpModel, p) -> float:
    """sum of the wheels' friction limits at rest over the translational mass [m/s^2]."""
    m = om.model
    npar = len(m.parameter_names)
    mass = float(np.array(m.function("kinematics")(np.zeros(len(om.x_labels)), p[:npar])[0])[0, 0])
    return float(np.sum(om.cone_scale(p)) / mass)


def solve_min_time(model: str | Model = "paper", target=(2.0, 1.0, 0.0), *, n: int = 60, torque_max: float = 5.0,
                   mu: float | None = 0.15, p=None, x0=None, reserve: float = 0.0, cone: str = "squared",
                   guess: str = "path", duration_bounds=(0.2, 20.0), hessian: str = "exact", tol: float = 1e-8,
                   cone_delta: float = 0.01, scaling: bool = True,
                   max_iter: int = 500, max_cpu_time: float | None = None, verbose: bool = False) -> Plan:
    """Minimum time from rest at x0 (default: the origin) to rest at `target`, in the no-slip
    model, ``|T| <= torque_max`` [N m], every rolling wheel in its friction cone (reduced by `reserve`,
    a fraction: the cone radius is (1 - reserve) mu N) at every interval start.

    target: a pose (x_c, y_c, phi) or a dict {state label: value}.  mu: the friction
    coefficient (every wheel's), or None to keep p's.  cone: "squared" (cone_sq, the
    faster to solve) or "margin" (cone_margin).  guess: "path" (module docstring) or
    "rest" (all states at x0, only the duration guessed).  hessian: "exact" or
    "limited-memory".  scaling=False leaves variables and constraints in SI units (to measure
    what the scaling is worth).  The solve does not raise when IPOPT fails: check ``plan.success``."""
    started = time.perf_counter()
    m = model if isinstance(model, Model) else Model(model)
    if not (isinstance(n, int) and n >= 2):
        raise InputError(f"n (number of intervals) must be an integer >= 2, got {n!r}")
    torque_max = scalar(torque_max, "torque_max", minimum=0, exclusive=True)
    reserve = scalar(reserve, "reserve", minimum=0, maximum=0.99)
    if cone not in ("squared", "margin"):
        raise InputError(f"cone must be 'squared' or 'margin', got {cone!r}")
    if guess not in ("path", "rest"):
        raise InputError(f"guess must be 'path' or 'rest', got {guess!r}")
    if hessian not in ("exact", "limited-memory"):
        raise InputError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
    try:
        t_lo, t_hi = (scalar(v, "duration_bounds") for v in duration_bounds)
    except TypeError:
        raise InputError(f"duration_bounds must be a pair (min, max) [s], got {duration_bounds!r}") from None
    if not 0 < t_lo < t_hi:
        raise InputError(f"duration_bounds must satisfy 0 < min < max, got {duration_bounds!r}")
    om = export_model(m, mode=m.all_roll, cone_delta=cone_delta)
    if p is None:
        p = m.parameters() if mu is None else m.parameters(mu=mu)
    else:
        p = m.parameters(p) if mu is None else m.parameters(p, mu=mu)
    nx, nu, nl = len(om.x_labels), len(om.u_labels), om.lat.numel()
    x0 = np.zeros(nx) if x0 is None else _vector(x0, om.x_labels)
    tgt = _target(target, om.x_labels)
    # at rest: the wheel rates (the rolling constraints fix the other velocities)
    rates = [f"thetadot_{w}" for w in m.manifest["wheels"]]
    if not all(r in om.x_labels for r in rates):
        raise InputError(f"model {m.name!r} has no wheel-rate states {rates}")
    vel = [om.x_labels.index(r) for r in rates]
    keep = reduced_indices(om, keep=(*tgt, *rates))
    ns = len(keep)

    # --- the reduced model and the pieces of the NLP (SX) ---
    s, u, lat, h = ca.SX.sym("s", ns), ca.SX.sym("u", nu), ca.SX.sym("lat", nl), ca.SX.sym("h")
    full = ca.SX(x0)
    for i, k in enumerate(keep):
        full[k] = s[i]
    f_full = ca.Function("f", [om.x, om.u], [ca.substitute(om.f_expl_expr, om.p, ca.DM(p))])
    fr = ca.Function("f_reduced", [s, u], [f_full(full, u)[keep]])
    step = ca.Function("rk4", [s, u, h], [rk4(fr, s, u, h)])
    lim0 = om.cone_scale(p)
    c_scale = float(np.min(lim0)) if scaling else 1.0
    cone_f = om.friction_cones()
    sq, margin, bal, _, lim = cone_f(full, u, ca.DM(p), lat)
    rows = [k for k, r in enumerate(om.cone_rolling) if r]
    radius = (1.0 - reserve)
    if cone == "squared":
        # (1 - reserve)^2 (mu N)^2 - |F|^2 = cone_sq - (1 - (1 - reserve)^2) (mu N)^2
        c_expr = (sq[rows] - (1 - radius ** 2) * lim[rows] ** 2) / c_scale ** 2
    else:
        c_expr = (margin[rows] - reserve * lim[rows]) / c_scale
    path_c = ca.Function("cones", [s, u, lat], [c_expr, bal / c_scale])

    # --- initial guess and scales ---
    a_fric = friction_acceleration(om, p) * radius
    chord = math.hypot(tgt["x_c"] - x0[om.x_labels.index("x_c")], tgt["y_c"] - x0[om.x_labels.index("y_c")])
    length = chord + 0.2 * abs(tgt["phi"] - x0[om.x_labels.index("phi")])
    t_guess = min(max(math.sqrt(6 * length / max(0.5 * a_fric, 1e-6)), t_lo * 1.01), t_hi * 0.99)
    if guess == "path":
        Xg = path_guess(om, p, x0, tgt, n, t_guess)[:, keep]
    else:
        Xg = np.tile(x0[keep], (n + 1, 1))
    sx = np.maximum(1.0, np.abs(Xg).max(axis=0)) if scaling else np.ones(ns)

    X, U, L, T = ca.SX.sym("X", ns, n + 1), ca.SX.sym("U", nu, n), ca.SX.sym("L", nl, n), ca.SX.sym("T")
    Sx = ca.DM(np.tile(sx[:, None], (1, n + 1)))
    u_scale = torque_max if scaling else 1.0
    Xp, Up, Lp = X * Sx, U * u_scale, L * c_scale
    nxt = step.map(n)(Xp[:, :-1], Up, ca.repmat(T / n, 1, n))
    defects = (nxt - Xp[:, 1:]) / Sx[:, 1:]
    cvals, bvals = path_c.map(n)(Xp[:, :-1], Up, Lp)
    g = ca.vertcat(ca.vec(defects), ca.vec(cvals), ca.vec(bvals))
    lbg = np.r_[np.zeros(defects.numel()), np.zeros(cvals.numel()), np.zeros(bvals.numel())]
    ubg = np.r_[np.zeros(defects.numel()), np.full(cvals.numel(), np.inf), np.zeros(bvals.numel())]
    w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(L), T)
    nX, nU, nL = ns * (n + 1), nu * n, nl * n
    lbw, ubw = np.full(w.numel(), -np.inf), np.full(w.numel(), np.inf)
    lbw[:ns] = ubw[:ns] = x0[keep] / sx
    end = ns * n
    for label, value in tgt.items():
        i = keep.index(om.x_labels.index(label))
        lbw[end + i] = ubw[end + i] = value / sx[i]
    for k in vel:
        i = keep.index(k)
        lbw[end + i] = ubw[end + i] = 0.0
    lbw[nX:nX + nU], ubw[nX:nX + nU] = -torque_max / u_scale, torque_max / u_scale
    lbw[-1], ubw[-1] = t_lo, t_hi
    ipopt = {"print_level": 5 if verbose else 0, "sb": "yes", "max_iter": int(max_iter), "tol": float(tol)}
    if hessian == "limited-memory":
        ipopt["hessian_approximation"] = "limited-memory"
    if max_cpu_time is not None:
        ipopt["max_cpu_time"] = scalar(max_cpu_time, "max_cpu_time", minimum=0, exclusive=True)
    solver = ca.nlpsol("min_time", "ipopt", {"x": w, "f": T, "g": g}, {"print_time": False, "ipopt": ipopt})
    w0 = np.r_[(Xg / sx).ravel(), np.zeros(nU + nL), t_guess]
    built = time.perf_counter()
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    solved = time.perf_counter()
    st = solver.stats()
    wv = np.array(sol["x"]).ravel()
    Tv = float(wv[-1])
    Xr = wv[:nX].reshape(n + 1, ns) * sx
    Uv = wv[nX:nX + nU].reshape(n, nu) * u_scale
    Lv = wv[nX + nU:nX + nU + nL].reshape(n, nl) * c_scale
    # the full state: the same RK4 on the full model with the optimal torques
    xf, xu = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    full_step = ca.Function("rk4_full", [xf, xu, h], [rk4(f_full, xf, xu, h)])
    Xf = np.zeros((n + 1, nx))
    Xf[0] = x0
    for k in range(n):
        Xf[k + 1] = np.array(full_step(Xf[k], Uv[k], Tv / n)).ravel()
    err = float(np.abs(Xf[:, keep] - Xr).max())
    return Plan(np.linspace(0.0, Tv, n + 1), Uv, Xf, Lv, Tv, st["return_status"], bool(st["success"]),
                int(st["iter_count"]), solved - built, built - started, tgt, p, reserve, keep, err, om)


def _vector(x, labels):
    from ..validate import vector
    return vector(x, "x0", labels)
