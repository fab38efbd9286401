"""Truth runs for evaluating estimators: the paper's cases and variants, low-friction
patches along the path, stick-slip cycles, long rolling drives -- with the robot's
parameters off the filter's by up to +-10 %.

Friction along the path.  The simulator takes one parameter vector per run, so a
scenario's friction is a schedule along the arc length s travelled by C:
((0, mu_a), (s_1, mu_b), ...).  A run is simulated segment by segment: each
segment runs with its friction until s passes the next boundary; the next segment
starts from the state at the first output sample past it (the output grid is the
sensor clock, so a patch edge is placed to within one sample, |v| dt along the
path), with the torque law shifted in time, and chooses its contact mode from that
state as at any switch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import wmrgen

from ..base.errors import InputError
from ..model import Model
from .baseline import Sampled, resample
from .sensors import SensorSpec, state_index

FAMILIES = ("paper_I", "paper_II", "paper_III", "stick_slip", "turn_slip", "patch", "rolling")

MISMATCH_FIELDS = (".mass", "_inertia", ".radius", "lumped_height")


@dataclass(frozen=True)
class Scenario:
    """One truth run: the torque law, its duration, the friction schedule along the
    path (tuples (s_from [m], {friction parameter: value})), the true parameters
    (friction entries are set by the schedule), the initial state."""

    name: str
    family: str
    seed: int
    torques: object  # a wmrgen torque law (Constant or Sinusoid)
    t_end: float
    friction: tuple
    p_true: np.ndarray
    x0: np.ndarray | None = None
    notes: str = ""


@dataclass
class Truth:
    """A scenario simulated and sampled on the sensor clock: states, torques, modes,
    state derivatives (``Sampled``), the true friction per sample (N, n_f), the true
    slip velocities (N, rows), the segments' results."""

    scenario: Scenario
    sampled: Sampled
    mu: np.ndarray
    friction_names: tuple
    slip: np.ndarray
    segments: list = field(default_factory=list)
    status: str = "completed"

    @property
    def t(self):
        return self.sampled.t

    @property
    def sliding(self) -> np.ndarray:
        return self.sampled.mode != self._all_rolling

    @property
    def friction_sliding(self) -> np.ndarray:
        """(N, n_f): does a wheel governed by each friction parameter slide at each sample."""
        out = np.zeros((len(self.t), len(self.friction_names)), dtype=bool)
        for mode, wheels in self._sliding_wheels.items():
            sel = self.sampled.mode == mode
            for j, f in enumerate(self.friction_names):
                if any(w in wheels for w in self._friction_wheels[f]):
                    out[sel, j] = True
        return out

    _all_rolling: str = ""  # the model's all-rolling mode (set from its spec)
    _sliding_wheels: dict = field(default_factory=dict)
    _friction_wheels: dict = field(default_factory=dict)


def mismatched(model: Model, rng: np.random.Generator, spread: float = 0.1, p=None) -> np.ndarray:
    """Parameters with every mass, inertia, wheel radius and the mass-centre height
    scaled by U(1 - spread, 1 + spread), independently."""
    p = model.parameters() if p is None else model.check_parameters(p).copy()
    for k, info in enumerate(model.info):
        if any(u.endswith(MISMATCH_FIELDS) for u in info.used_in):
            p[k] *= 1 + spread * rng.uniform(-1, 1)
    return model.check_parameters(p)


def shifted(law, t0: float):
    """The torque law started t0 later: T'(t) = T(t + t0)."""
    if isinstance(law, wmrgen.Constant):
        return law
    if isinstance(law, wmrgen.Sinusoid):
        ph = law.phase if isinstance(law.phase, (tuple, list)) else (law.phase,) * 2
        return wmrgen.Sinusoid(law.amplitude, law.omega, tuple(v + law.omega * t0 for v in ph), law.offset)
    raise InputError(f"scenario torques must be Constant or Sinusoid (time-shiftable), got {type(law).__name__}")


def _arc_length(model: Model, t, x) -> np.ndarray:
    v = np.hypot(x[:, state_index(model, "xdot_c")], x[:, state_index(model, "ydot_c")])
    return np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))]


def simulate_truth(model: Model, scenario: Scenario, sensors: SensorSpec, simulator=None) -> Truth:
    """Simulate a scenario segment by segment and sample it on the sensor clock."""
    from .spec import HybridSpec
    spec = HybridSpec.from_model(model)
    dt = sensors.dt
    sim = simulator or wmrgen.Simulator(model, wmrgen.Options(dt_output=dt))
    if abs(sim.options.dt_output - dt) > 1e-12:
        raise InputError(f"simulator: its output grid ({sim.options.dt_output:g} s) must be the sensor clock "
                         f"({dt:g} s)")
    n_steps = round(scenario.t_end / dt)
    t_end = n_steps * dt
    names = tuple(spec.friction)
    sched = list(scenario.friction)
    if not sched or sched[0][0] != 0:
        raise InputError("scenario.friction must start at s = 0")
    t0, s0, x0 = 0.0, 0.0, scenario.x0
    segs = []
    status = "completed"
    for i, (_, values) in enumerate(sched):
        if t0 >= t_end - 1e-12:
            break
        p = model.parameters(scenario.p_true, **values)
        res = sim.run(x0=x0, torques=shifted(scenario.torques, t0), t_end=t_end - t0, p=p)
        status = res.status
        stop = None
        if i + 1 < len(sched):
            s = s0 + _arc_length(model, res.t, res.x)
            on_grid = np.abs(res.t / dt - np.round(res.t / dt)) < 1e-6
            keep = np.r_[np.diff(res.t) > 0, True]  # the later sample of a switch pair
            past = np.nonzero((s >= sched[i + 1][0]) & on_grid & keep & (res.t > 0))[0]
            if len(past):
                stop = int(past[0])
        if stop is None:
            segs.append((t0, res, p, res.t[-1]))
            t0 = t0 + res.t[-1]
            break
        segs.append((t0, res, p, res.t[stop]))
        s0 = s0 + _arc_length(model, res.t[:stop + 1], res.x[:stop + 1])[-1]
        x0 = res.x[stop].copy()
        t0 = round((t0 + res.t[stop]) / dt) * dt
        if res.status != "completed":
            break
    clock = np.round(np.arange(0, n_steps + 1) * dt, 12)
    clock = clock[clock <= t0 + 1e-9]
    parts, mus = [], []
    for k, (ta, res, p, span) in enumerate(segs):
        last = k == len(segs) - 1
        sel = (clock >= ta - 1e-9) & ((clock <= ta + span + 1e-9) if last else (clock < ta + span - 1e-9))
        if not sel.any():
            continue
        parts.append(resample(model, res, clock[sel] - ta, p))
        parts[-1].t = clock[sel]
        mus.append(np.tile([p[model.parameter_names.index(n)] for n in names], (sel.sum(), 1)))
    sampled = Sampled(np.concatenate([q.t for q in parts]), np.vstack([q.x for q in parts]),
                np.vstack([q.u for q in parts]), np.concatenate([q.mode for q in parts]),
                np.vstack([q.xdot for q in parts]))
    slip = model.slip_velocities(sampled.x, segs[0][2])
    truth = Truth(scenario, sampled, np.vstack(mus), names, np.atleast_2d(slip), [sg[1] for sg in segs], status)
    truth._all_rolling = spec.all_rolling
    truth._sliding_wheels = {m.name: m.sliding for m in spec.modes}
    truth._friction_wheels = dict(spec.friction)
    return truth


def _friction_values(names, value):
    return {n: float(value) for n in names}


def make_scenario(model: Model, family: str, seed: int, mismatch: float = 0.1) -> Scenario:
    """One seeded scenario of a family (FAMILIES):

    paper_I, paper_II, paper_III: the paper's cases as stated (they roll: Case I and II
      10 s, Case III 5 s -- constant torque with no motor limit accelerates without end);
    stick_slip: Case II's law T = A sin(omega t), A ~ U(3.5, 5) N m, omega ~ U(0.8, 2) rad/s,
      mu ~ U(0.06, 0.15): slides near each torque peak, sticks as the torque falls; 6 s;
    turn_slip: Case III's differential constant torques T_r ~ U(2, 4), T_l ~ U(4, 6) N m,
      mu ~ U(0.08, 0.19); 3 s;
    patch: T = A_i sin(omega t), A ~ U(2, 4) N m (the wheels within +-20 %), omega ~ U(1.5, 3),
      mu ~ U(0.5, 0.9) with a patch of mu ~ U(0.03, 0.12) from s ~ U(0.05, 0.3) m, U(0.3, 1) m
      long; 6 s;
    rolling: T_i = A_i sin(omega t + phi_i), A_i ~ U(0.5, 2.5) N m, omega ~ U(0.5, 3), mu ~ U(0.4,
      0.9): a drive that should not slide; 20 s.
    Every scenario draws its parameter mismatch (``mismatched``, +-mismatch)."""
    if family not in FAMILIES:
        raise InputError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    rng = np.random.default_rng([seed, FAMILIES.index(family)])
    from .spec import HybridSpec
    names = tuple(HybridSpec.from_model(model).friction)
    p = mismatched(model, rng, mismatch)
    u = rng.uniform
    law: wmrgen.TorqueLaw
    fr: tuple[tuple[float, dict], ...]  # (arc length [m], the friction values from there)
    if family == "paper_I":
        law, t_end, fr = wmrgen.Sinusoid(4.0, 1.0), 10.0, ((0.0, _friction_values(names, 0.7)),)
    elif family == "paper_II":
        law, t_end, fr = wmrgen.Sinusoid(4.0, 1.0), 10.0, ((0.0, _friction_values(names, 0.3)),)
    elif family == "paper_III":
        law, t_end, fr = wmrgen.Constant(3.0, 5.0), 5.0, ((0.0, _friction_values(names, 0.7)),)
    elif family == "stick_slip":
        law = wmrgen.Sinusoid(float(u(3.5, 5.0)), float(u(0.8, 2.0)))
        t_end, fr = 6.0, ((0.0, _friction_values(names, u(0.06, 0.15))),)
    elif family == "turn_slip":
        law = wmrgen.Constant(float(u(2.0, 4.0)), float(u(4.0, 6.0)))
        t_end, fr = 3.0, ((0.0, _friction_values(names, u(0.08, 0.19))),)
    elif family == "patch":
        a = float(u(2.0, 4.0))
        law = wmrgen.Sinusoid((a, a * float(u(0.8, 1.2))), float(u(1.5, 3.0)))
        hi, lo = u(0.5, 0.9), u(0.03, 0.12)
        s1 = float(u(0.05, 0.3))
        s2 = s1 + float(u(0.3, 1.0))
        t_end = 6.0
        fr = ((0.0, _friction_values(names, hi)), (s1, _friction_values(names, lo)), (s2, _friction_values(names, hi)))
    else:  # rolling
        law = wmrgen.Sinusoid((float(u(0.5, 2.5)), float(u(0.5, 2.5))), float(u(0.5, 3.0)),
                       (float(u(0, 2 * math.pi)), float(u(0, 2 * math.pi))))
        t_end, fr = 20.0, ((0.0, _friction_values(names, u(0.4, 0.9))),)
    return Scenario(f"{family}-{seed}", family, seed, law, t_end, fr, p)


def scenario_set(model: Model, counts: dict, seed0: int = 0, mismatch: float = 0.1) -> list[Scenario]:
    """counts: family -> number of runs; seeds seed0, seed0 + 1, ... per family."""
    out = []
    for fam, n in counts.items():
        for k in range(int(n)):
            out.append(make_scenario(model, fam, seed0 + k, mismatch))
    return out
