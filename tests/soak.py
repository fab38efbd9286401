"""A seeded random soak of the simulator: scenarios as pure functions of (seed, model), and the
invariants every run must keep (issue 27).  Used by tests/test_soak.py (a few hundred runs)
and benchmarks/bench_soak.py (thousands, with latency and memory figures).

A scenario draws, from numpy's PCG64 seeded with (seed, the model's name):
  * every friction coefficient of the model (Model.friction_parameters) set to one mu ~ U(0.05, 0.9);
  * per input a random staircase (up to four steps) or a sinusoid, of a size that scales with
    the wheels an input drives (torques) or the motors' supply (voltages);
  * the start: at rest, spinning wheels on a body at rest, or a skidding body (a lateral and
    a yaw rate) with random wheel speeds;
  * t_end ~ U(0.5, 3) s.

The invariants (check): the run ends at t_end unless it stopped for a reason it names
(tipped, switch_limit), every sample is finite, the ground forces never do positive work
(P_ground <= tolerance; up to the tip sample of a tipped run, whose load is <= 0), and the
rows a mode holds do not drift (|slip| <= tolerance)."""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from wmrgen.model import Model
from wmrgen.sim.spec import load_spec
from wmrgen.torques import Sinusoid, TimeSeries, TorqueLaw

POWER_TOL = 1e-9  # W: friction power may not be positive beyond this
DRIFT_TOL = 1e-8  # m/s: a held row's slip velocity


@dataclass
class Scenario:
    seed: int
    model: str
    mu: float
    torques: TorqueLaw
    x0: np.ndarray
    t_end: float
    start: str  # rest | spin | skid
    params: dict = field(default_factory=dict)


def scenario(seed: int, model: Model) -> Scenario:
    rng = np.random.default_rng([seed, zlib.crc32(model.name.encode())])
    mu = float(rng.uniform(0.05, 0.9))
    spec = load_spec(model.manifest)
    n_in = len(model.input_labels)
    voltages = model.input_labels[0].startswith("V")
    per_input = max(1, len(spec.wheels) // n_in)  # wheels an input drives
    scale = 18.0 if voltages else 6.0 * per_input
    t_end = float(rng.uniform(0.5, 3.0))
    if rng.random() < 0.6:
        n_steps = int(rng.integers(1, 5))
        times = np.concatenate([[0.0], np.sort(rng.uniform(0.0, t_end, n_steps))])
        values = rng.uniform(-scale, scale, (n_steps + 1, n_in))
        law: TorqueLaw = TimeSeries(times, values, interpolation="previous")
    else:
        amp = tuple(float(v) for v in rng.uniform(0.2, 1.0, n_in) * scale)
        offset = tuple(float(v) for v in rng.uniform(-0.5, 0.5, n_in) * scale)
        law = Sinusoid(amp, float(rng.uniform(0.5, 8.0)), tuple(float(v) for v in rng.uniform(0, 2 * np.pi, n_in)),
                       offset)
    labels = list(model.state_labels)
    x0 = np.zeros(len(labels))
    start = str(rng.choice(["rest", "spin", "skid"]))
    spins = [k for k, n in enumerate(labels) if n.startswith("thetadot_")]
    if start in ("spin", "skid"):
        x0[spins] = rng.uniform(-20.0, 20.0, len(spins))
    if start == "skid":
        for name, lo, hi in (("xdot_c", -1.5, 1.5), ("ydot_c", -1.0, 1.0), ("phidot", -2.0, 2.0)):
            x0[labels.index(name)] = rng.uniform(lo, hi)
    return Scenario(seed, model.name, mu, law, x0, t_end, start, {n: mu for n in model.friction_parameters()})


@dataclass
class Verdict:
    ok: bool
    problems: list
    power_max: float  # the largest ground-force power on any sample [W]
    drift_max: float  # the largest held-row slip on any sample and of the integrator's final state [m/s]


def check(r, sc: Scenario, model: Model) -> Verdict:
    """The invariants of one finished run (a Results).  The samples are projected onto their
    mode's held rows, so the drift is also measured on the integrator's own final state
    (Results.stats["final_state"], unprojected)."""
    spec = load_spec(model.manifest)
    problems = []
    if r.status not in ("completed", "tipped", "switch_limit"):
        problems.append(f"status {r.status}")
    if r.status == "completed" and abs(r.t[-1] - sc.t_end) > 1e-12 * (1 + sc.t_end):
        problems.append(f"ends at {r.t[-1]!r}, not t_end = {sc.t_end!r}")
    if not np.all(np.isfinite(r.x)):
        problems.append("a non-finite state")
    power = np.asarray(r.data["power"], float)
    ground = power[:, list(r.labels["power"]).index("P_friction")]
    if r.status == "tipped" and len(ground) and np.min(r.normal_load[-1]) <= 0:
        # the last sample of a tipped run is where the planar model stops being valid: a load
        # there is <= 0 (it can jump below zero at a torque step or a reset), and a friction
        # law mu N with N < 0 pushes along the slip.  The invariant holds up to there.
        ground = ground[:-1]
    power_max = float(np.max(ground)) if len(ground) else 0.0
    if power_max > POWER_TOL:
        k = int(np.argmax(ground))
        problems.append(f"the ground forces do work: P = {power_max:.3g} W at t = {r.t[k]:.9g} s in {r.mode[k]}")
    slip = np.asarray(r.slip_velocities, float)
    rows = list(spec.rows)
    drift_max = 0.0
    for name in set(r.mode):
        held = [rows.index(h) if isinstance(h, str) else int(h) for h in spec.mode(name).held]
        if held:
            drift_max = max(drift_max, float(np.max(np.abs(slip[np.asarray(r.mode) == name][:, held]))))
    final = r.stats.get("final_state")
    if r.status == "completed" and final is None:
        problems.append("no final_state in the run's stats")
    elif r.status == "completed":
        held = [rows.index(h) if isinstance(h, str) else int(h) for h in spec.mode(r.mode[-1]).held]
        w = np.array(model.function("slip_velocities")(final, model.parameters(**sc.params))).ravel()
        drift_max = max(drift_max, float(np.max(np.abs(w[held]))) if held else 0.0)
    if drift_max > DRIFT_TOL:
        problems.append(f"a held row drifts by {drift_max:.3g} m/s")
    return Verdict(not problems, problems, power_max, drift_max)
