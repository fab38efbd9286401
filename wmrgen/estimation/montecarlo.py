"""The Monte Carlo: scenarios -> truth -> sensors -> filters -> metrics.

A plain loop, or a multiprocessing pool (``processes``); each run is seeded by its
scenario (family, seed), so the result does not depend on the order or the number
of processes.  (The sweep engine, ``wmrgen.sweep``, is not used: this module does
not depend on it.)

Filters: "imm" (``SlipIMM``, the C route when a host compiler is there, else CasADi)
and "baseline" (``SlipEKF``, hard mode selection, on the same sensors converted to
what it reads: wheel speeds from count differences; it has no bias states).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

import wmrgen

from ..base.errors import InputError
from ..model import Model
from .evaluate import RunMetrics, evaluate_run, summarize
from .imm import SlipIMM
from .scenarios import FAMILIES, Scenario, Truth, simulate_truth
from .sensors import SensorSpec, baseline_measurements, simulate_sensors
from .tuning import Tuning

PRIOR_MU = 0.5          # the filters' prior mean of every friction coefficient
PRIOR_MU_STD = 0.25


@dataclass
class Series:
    """What the ROC and the figures need of one run and filter, per sample."""

    t: np.ndarray
    sliding: np.ndarray
    slip_speed: np.ndarray
    mu_true: np.ndarray
    p_slide: np.ndarray   # the detector's max over wheels of P(slides) (baseline: 0/1)
    mu: np.ndarray
    mu_std: np.ndarray
    mu_lower: np.ndarray | None = None


@dataclass
class MCResult:
    """Per filter: the runs' metrics and series, and the summary."""

    metrics: dict = field(default_factory=dict)   # filter -> [RunMetrics]
    series: dict = field(default_factory=dict)    # filter -> [Series]
    truths: list = field(default_factory=list)    # per run: compact truth (Series without estimates)
    seconds: dict = field(default_factory=dict)   # filter -> CPU seconds of the filter
    scenarios: list = field(default_factory=list)
    records: list = field(default_factory=list)   # (truth, sensor data) per run, with keep_records

    def summary(self, name: str) -> dict:
        return summarize(self.metrics[name])


def default_backend() -> str:
    from ..cbuild import host_compiler
    try:
        host_compiler()
        return "c"
    except Exception:
        return "casadi"


ESTIMATED_FIELDS = (".radius",)


def physical_estimates(model: Model) -> tuple[str, ...]:
    """The parameters the Monte Carlo's IMM estimates besides friction: the wheel radii (a
    radius off by 10 % reads as a 10 % slip; masses, inertias and h enter through
    Tuning.accel_model_error and the process noise instead: estimated as well, they let a
    wrong contact mode fit by moving them)."""
    return tuple(i.symbol for i in model.info if any(u.endswith(ESTIMATED_FIELDS) for u in i.used_in))


def filter_parameters(model: Model) -> np.ndarray:
    from .spec import HybridSpec
    return model.parameters(**{n: PRIOR_MU for n in HybridSpec.from_model(model).friction})


def make_imm(model: Model, spec: SensorSpec, tuning: Tuning | None = None, backend: str = "c", x0=None,
             estimate=None) -> SlipIMM:
    """The IMM as the Monte Carlo runs it: prior mu ~ N(PRIOR_MU, PRIOR_MU_STD^2), the wheel
    radii (``physical_estimates``) estimated with a prior std of 6 % (a uniform +-10 %)."""
    from .spec import HybridSpec
    est = physical_estimates(model) if estimate is None else tuple(estimate)
    p = filter_parameters(model)
    prior = {n: PRIOR_MU_STD for n in HybridSpec.from_model(model).friction}
    prior.update({n: 0.06 * p[model.parameter_names.index(n)] for n in est})
    return SlipIMM(model, p, spec, tuning, estimate=est, prior_std=prior, backend=backend, x0=x0)


def run_imm(model: Model, truth: Truth, data, tuning: Tuning | None = None, backend: str = "c",
            threshold: float | None = None, estimate=None):
    imm = make_imm(model, data.spec, tuning, backend, truth.scenario.x0, estimate)
    t0 = time.process_time()
    run = imm.run(data)
    cpu = time.process_time() - t0
    lay = run.layout
    kf = [lay.z_index(n) for n in truth.friction_names]
    std = run.std
    states: dict[str, tuple[np.ndarray, ...]] = {}
    x = truth.sampled.x
    for lab in lay.labels[:lay.n_x]:
        if "dot" in lab:
            states[lab] = (run.column(lab), std[:, lay.z_index(lab)], x[:, model.state_labels.index(lab)])
    for j, lab in enumerate(lay.labels[lay.bias_slice]):
        states[lab] = (run.column(lab), std[:, lay.z_index(lab)], data.bias[:, j])
    idx = [lay.z_index(lab) for lab in states] + kf
    tru = np.column_stack([v[2] for v in states.values()] + [truth.mu])
    err = run.z[:, idx] - tru
    states["nees"] = (err, run.Pz[:, idx][:, :, idx])
    th = imm.tuning.threshold if threshold is None else threshold
    ps = run.p_slide.max(axis=1)
    m = evaluate_run(truth, run.t, ps, th, run.z[:, kf], std[:, kf], states, run.nis, len(lay.measurements))
    s = Series(run.t, truth.sliding, np.abs(truth.slip).max(axis=1), truth.mu, ps, run.z[:, kf], std[:, kf],
               run.mu_lower)
    return m, s, cpu


def baseline_filter(model: Model, spec: SensorSpec, x0=None, slip_penalty: float = 3.0):
    """The baseline as notebook 4 set it up, its sensor variances from the spec: encoder
    speeds 2 LSB^2/12/dt^2 (count differences), gyro and accelerometer noise plus their
    bias variance (it has no bias states)."""
    from .baseline import SlipEKF
    r = np.r_[np.full(len(model.manifest["wheels"]), 2 * spec.lsb ** 2 / 12 / spec.dt ** 2),
              spec.gyro_noise ** 2 + spec.gyro_bias ** 2, np.full(2, spec.accel_noise ** 2 + spec.accel_bias ** 2)]
    nx = len(model.state_labels)
    return SlipEKF(model, filter_parameters(model), np.zeros(nx) if x0 is None else x0,
                   P0x=np.r_[np.full(8, 1e-6), np.full(nx - 8, 1e-4)], P0_param=PRIOR_MU_STD ** 2,
                   q_state=np.r_[np.full(8, 1e-8), np.full(nx - 8, 1e-3)], q_param=0.05 ** 2, r=r,
                   slip_penalty=slip_penalty)


def run_baseline(model: Model, truth: Truth, data, slip_penalty: float = 3.0, backend: str = "python"):
    y = baseline_measurements(model, data)
    ekf = baseline_filter(model, data.spec, truth.scenario.x0, slip_penalty)
    n = len(data.t)
    nf = len(ekf.param_index)
    mu, sd = np.zeros((n, nf)), np.zeros((n, nf))
    slide = np.zeros(n)
    mu[0], sd[0] = ekf.parameters[ekf.param_index], ekf.param_std
    t0 = time.process_time()
    if backend == "python":
        for k in range(1, n):
            info = ekf.step(data.u[k - 1], y[k], data.t[k] - data.t[k - 1])
            slide[k] = float(info.mode != ekf.model.all_roll)
            mu[k], sd[k] = ekf.parameters[ekf.param_index], ekf.param_std
    else:
        from .baseline_fast import run_fast
        slide, mu, sd = run_fast(model, ekf, data.u, y, data.t, backend)
    cpu = time.process_time() - t0
    names = [model.parameter_names[k] for k in ekf.param_index]
    order = [names.index(nm) for nm in truth.friction_names]
    m = evaluate_run(truth, data.t, slide, 0.5, mu[:, order], sd[:, order])
    s = Series(data.t, truth.sliding, np.abs(truth.slip).max(axis=1), truth.mu, slide, mu[:, order], sd[:, order])
    return m, s, cpu


_SIM: dict = {}


def _simulator(model: Model, spec: SensorSpec):
    key = (model.name, spec.dt)
    if key not in _SIM:
        integ = "c" if default_backend() == "c" else "cvodes"
        _SIM[key] = wmrgen.Simulator(model, wmrgen.Options(dt_output=spec.dt, integrator=integ))
    return _SIM[key]


def one_run(model: Model, scenario: Scenario, spec: SensorSpec, filters=("imm",), tuning=None,
            imm_backend: str | None = None, baseline_backend: str = "python", slip_penalty: float = 3.0,
            keep: bool = False):
    """Truth, sensors and every filter of one scenario: {filter: (metrics, series, cpu)}, truth."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        truth = simulate_truth(model, scenario, spec, _simulator(model, spec))
    rng = np.random.default_rng([scenario.seed, FAMILIES.index(scenario.family), 7])
    data = simulate_sensors(model, truth.sampled, spec, rng)
    out = {}
    for f in filters:
        if f == "imm":
            out[f] = run_imm(model, truth, data, tuning, imm_backend or default_backend())
        elif f == "baseline":
            out[f] = run_baseline(model, truth, data, slip_penalty, baseline_backend)
        else:
            raise InputError(f"filters: unknown filter {f!r} (imm, baseline)")
    if keep:
        truth.segments = []
        out["_record"] = (truth, data)
    return out, truth


_MODELS: dict = {}


def _worker(args):
    model_name, scenario, spec, filters, tuning, imm_backend, baseline_backend, slip_penalty, keep = args
    if model_name not in _MODELS:
        _MODELS[model_name] = Model(model_name)
    model = _MODELS[model_name]
    out, truth = one_run(model, scenario, spec, filters, tuning, imm_backend, baseline_backend, slip_penalty, keep)
    record = None
    if keep:
        record = out.pop("_record")
    return out, Series(truth.t, truth.sliding, np.abs(truth.slip).max(axis=1), truth.mu, None, None, None), record


def monte_carlo(model: Model, scenarios, spec: SensorSpec | None = None, filters=("imm",), tuning=None,
                processes: int = 1, imm_backend: str | None = None, baseline_backend: str | None = None,
                slip_penalty: float = 3.0, progress=None, keep_records: bool = False) -> MCResult:
    """Every scenario through every filter; processes > 1 runs them in a pool.  The baseline
    runs compiled (``baseline_fast``, equal to SlipEKF step by step) where a compiler is, else
    as its SX function in CasADi; baseline_backend="python" runs SlipEKF itself (slow)."""
    if baseline_backend is None:
        baseline_backend = "c" if default_backend() == "c" else "casadi"
    spec = (spec or SensorSpec()).checked()
    res = MCResult(scenarios=list(scenarios))
    for f in filters:
        res.metrics[f], res.series[f], res.seconds[f] = [], [], 0.0
    jobs = [(model.name if not isinstance(model, str) else model, sc, spec, tuple(filters), tuning, imm_backend,
             baseline_backend, slip_penalty, keep_records) for sc in scenarios]
    # build the compiled routes once, before any worker needs them
    if "imm" in filters and (imm_backend or default_backend()) == "c":
        make_imm(model, spec, tuning, "c")
    if scenarios:
        _simulator(model, spec)
    if "baseline" in filters and baseline_backend == "c":
        from .baseline_fast import _library
        _library(model, baseline_filter(model, spec))
    if processes > 1:
        import multiprocessing as mp
        ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
        with ctx.Pool(processes) as pool:
            results = pool.map(_worker, jobs, chunksize=1)
    else:
        results = []
        for k, j in enumerate(jobs):
            results.append(_worker(j))
            if progress:
                progress(k + 1, len(jobs))
    for out, tr, record in results:
        res.truths.append(tr)
        if record is not None:
            res.records.append(record)
        for f, (m, s, cpu) in out.items():
            res.metrics[f].append(m)
            res.series[f].append(s)
            res.seconds[f] += cpu
    return res


def roc_rows(result: MCResult, name: str, thresholds) -> list[dict]:
    """ROC of a filter whose series hold probabilities (the IMM): per threshold the false
    alarms per hour of rolling and the median delay of the fast events."""
    from .evaluate import summarize as _summ

    class _T:  # the part of a Truth that evaluate_run reads
        def __init__(self, s, sc):
            self.scenario, self.t, self.sliding, self.mu = sc, s.t, s.sliding, s.mu_true
            self.slip = s.slip_speed[:, None]

    rows = []
    for th in thresholds:
        runs = [evaluate_run(_T(tr, sc), s.t, s.p_slide, th)
                for tr, s, sc in zip(result.truths, result.series[name], result.scenarios)]
        sm = _summ(runs)
        rows.append({"threshold": float(th), "false_per_hour": sm["false_per_hour"],
                     "delay_median_fast": sm["delay_median_fast"], "delay5_median": sm["delay5_median"],
                     "missed_fast": sm["missed_fast"], "fast_events": sm["fast_events"]})
    return rows


__all__ = [
    "MCResult",
    "RunMetrics",
    "Series",
    "baseline_filter",
    "monte_carlo",
    "one_run",
    "roc_rows",
    "run_baseline",
    "run_imm",
]


STANDARD = {"paper_I": 10, "paper_II": 10, "paper_III": 10, "stick_slip": 50, "turn_slip": 30, "patch": 60,
            "rolling": 30}


def standard_scenarios(model: Model, scale: float = 1.0, seed0: int = 0, extra_rolling: int = 0,
                       mismatch: float = 0.1) -> list[Scenario]:
    """The Monte Carlo's scenario set: STANDARD (200 runs: the paper's three cases as stated,
    50 stick-slip runs of Case II's law at low friction, 30 turning slides of Case III's
    torques, 60 low-friction patch crossings, 30 rolling drives of 20 s), each count times
    scale, plus extra_rolling rolling drives (seeds after the standard ones) for the
    false-alarm rate."""
    from .scenarios import scenario_set
    counts = {f: max(1, round(n * scale)) for f, n in STANDARD.items()}
    out = scenario_set(model, counts, seed0, mismatch)
    if extra_rolling:
        from .scenarios import make_scenario
        out += [make_scenario(model, "rolling", seed0 + 1000 + k, mismatch) for k in range(extra_rolling)]
    return out


def baseline_roc(model: Model, records, penalties=(0.0, 1.0, 3.0, 6.0, 10.0, 20.0),
                 backend: str | None = None) -> list[dict]:
    """The baseline's trade-off: its slip_penalty is its threshold (a slip mode must win by it),
    so each value is a run of the baseline over the records ((truth, sensor data) pairs, e.g.
    MCResult.records)."""
    be = backend or ("c" if default_backend() == "c" else "casadi")
    rows = []
    for pen in penalties:
        runs = [run_baseline(model, tr, d, pen, be)[0] for tr, d in records]
        s = summarize(runs)
        rows.append({"slip_penalty": float(pen), "false_per_hour": s["false_per_hour"],
                     "delay_median_fast": s["delay_median_fast"], "delay5_median": s["delay5_median"],
                     "missed_fast": s["missed_fast"], "fast_events": s["fast_events"]})
    return rows


def targets(summary: dict) -> list[dict]:
    """The issue's targets against a summary: value, target, met."""
    rows = [
        ("median detection delay once the slip reaches 5 cm/s", summary["delay5_median"], "<= 0.050 s",
         summary["delay5_median"] <= 0.050),
        ("median detection delay from the onset, slides reaching 5 cm/s", summary["delay_median_fast"], "<= 0.050 s",
         summary["delay_median_fast"] <= 0.050),
        ("false alarms per hour of rolling", summary["false_per_hour"], "<= 6 /h (one per 10 min)",
         summary["false_per_hour"] <= 6.0),
        ("median |mu error| 0.5 s after the onset (slides >= 0.5 s)", summary["mu_err05_median"], "<= 0.02",
         summary["mu_err05_median"] <= 0.02),
        ("share of those slides with |mu error| <= 0.02 at 0.5 s", summary["mu_within_002"], "every slide (1.0)",
         summary["mu_within_002"] >= 1.0),
        ("2 sigma coverage of mu (all samples)", summary["cover_mu"], "0.90 .. 0.98",
         0.90 <= summary["cover_mu"] <= 0.98),
    ]
    return [{"what": a, "value": b, "target": c, "met": bool(d)} for a, b, c, d in rows]
