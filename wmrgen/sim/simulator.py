"""Hybrid simulation of a generated model: one protocol, three routes.

    sim = Simulator("paper")                       # Options() by default
    res = sim.run(torques=Sinusoid(4.0), t_end=10, mu=0.1)
    res.switches, res.normal_load, res.summary()

The switching rules are the generated functions ``<mode>_crossing`` and ``select``
(derive/hybrid/); the hybrid spec in the manifest says which crossing plays which
role.  The routes differ only in how they integrate one mode:

* ``c`` (default where a C compiler exists): the generated C core, DOP853 with dense
  output, event location and mode selection in C (sim/core.py);
* ``cvodes``: CasADi's CVODES over the output grid (sim/cvodes.py), any torque law;
* ``scipy``: scipy's DOP853 stepped by hand (sim/scipy_route.py), any torque law.

``auto`` takes the C core when it can (a C compiler, a time law) and otherwise CVODES,
with a one-line FallbackWarning that says why.
"""

from __future__ import annotations

import functools
import math
import sys
import time as _time
import warnings
from dataclasses import replace

import numpy as np

from ..base.errors import (
    ChatteringWarning,
    FallbackWarning,
    ImplausibleInputWarning,
    InputError,
    SimulationError,
    SwitchLimitWarning,
    TippingWarning,
)
from ..model import Model
from ..results import Fields, Results, Switch
from ..torques import TorqueLaw, as_torque_law, describe, sample_torques
from ..validate import scalar, vector
from . import core as core_module
from .events import Hybrid
from .loop import (
    CORE_OUTCOME,
    NO_MODE,
    SWITCH_LIMIT,
    TIPPED,
    Loop,
    Raw,
    core_failure_message,
    no_mode_message,
    tip_message,
)
from .options import Options
from .spec import HybridSpec, load_spec

# the core's statuses as a run's (loop.CORE_OUTCOME; NO_MODE is raised as such)
_C_STATUS = {**{k: ("ok" if v == "completed" else v) for k, v in CORE_OUTCOME.items()}, "NO_MODE": NO_MODE}


class Simulator:
    """Hybrid simulation of one model; integrators and the compiled core are built once
    and reused across runs (parameters, initial states and torques are run inputs).

    model: a Model or the name (or folder) of one; options: the Options of every run
    (default ``Options()``; ``with_options`` makes a simulator with others)."""

    def __init__(self, model: Model | str = "paper", options: Options | None = None):
        self.model = model if isinstance(model, Model) else Model(model)
        inputs = self.model.input_labels
        if len(inputs) != 2:  # the torque laws (wmrgen.torques) give a (right, left) pair
            raise InputError(f"model {self.model.name} has {len(inputs)} inputs ({', '.join(inputs)}); the simulator's "
                             f"torque laws give two, (right, left): let the wheels share them with a [[drives]] table "
                             f"(see models/skid_steer.toml)")
        self.spec: HybridSpec = _spec(self.model)
        self.options = (options or Options()).checked(self.spec.threshold_names)
        self.h = self.spec.h("adaptive", **self.options.thresholds)
        self._hybrid: Hybrid | None = None
        self._core = None
        self._warned: set = set()

    @property
    def modes(self) -> tuple[str, ...]:
        """The model's contact modes, in the generated hybrid spec's order."""
        return self.spec.names

    @property
    def hybrid(self) -> Hybrid:
        """The generated switching functions as CasADi functions (loaded on first use)."""
        if self._hybrid is None:
            self._hybrid = Hybrid(self.model, self.spec)
        return self._hybrid

    # ---- inputs -------------------------------------------------------------------
    def _inputs(self, x0, torques, t_end, p, overrides):
        t_end = scalar(t_end, "t_end", minimum=0, exclusive=True)
        o = self.options
        samples = math.ceil(t_end / o.dt_output - 1e-9) + 1  # the output grid, kept in memory
        if samples > o.max_samples:
            raise InputError(f"t_end = {t_end:g} s at dt_output = {o.dt_output:g} s gives {samples:,} output samples, "
                             f"more than max_samples = {o.max_samples:,}: shorten t_end, or raise dt_output "
                             f"(--dt-output), or Options(max_samples=...)")
        law = as_torque_law(torques)
        if p is None:
            p = self.model.parameters(**overrides)
        else:
            p = self.model.parameters(p, **overrides) if overrides else self.model.check_parameters(p)
        labels = self.model.state_labels
        x0 = np.zeros(len(labels)) if x0 is None else vector(x0, "x0", labels).copy()
        prof = law.profile()
        if prof is None:
            law(0.0, x0)  # fails early on a law that is non-finite at the start
        elif not all(math.isfinite(w(0.0)) for w in prof):
            raise InputError(f"the input law ({self.describe(law)}) is not finite at t = 0")
        return x0, law, t_end, np.asarray(p, float)

    def _check_plausible(self, law: TorqueLaw, x0, p) -> None:
        """One ImplausibleInputWarning per run whose inputs are far beyond what the robot's
        friction can transmit (plausibility.py; the verdict is kept per law and parameters)."""
        from .plausibility import absurd_input
        # kept per process (for every Simulator of this manifest: the verdict follows from its
        # generated functions, whose files the manifest's hashes fix)
        key = (self.model.manifest_sha256, law.key(), p.tobytes(), None if law.profile() is not None else x0.tobytes())
        cache = _PLAUSIBLE
        if key not in cache:
            if len(cache) > 256:
                cache.clear()
            cache[key] = absurd_input(self, law, x0, p)
        if cache[key]:
            warnings.warn(cache[key], ImplausibleInputWarning, stacklevel=3)

    def describe(self, law: TorqueLaw) -> str:
        """The law in the model's own input names and units (V_r, V_l [V] for motors)."""
        return describe(law, self.model.input_labels, self.model.input_units)

    def route_for(self, law: TorqueLaw) -> str:
        """The route a run with this law takes (resolving "auto")."""
        route = self.options.integrator
        if route == "c":
            if law.profile() is None:
                raise InputError(f"the c route evaluates time laws only (constant, sinusoid, step, ramp, time "
                                 f"series); the law {self.describe(law)!r} depends on the state: use "
                                 f"integrator='cvodes' or 'scipy'")
            return "c"
        if route != "auto":
            return route
        if law.profile() is None:
            self._notice("law", f"the input law {self.describe(law)!r} depends on the state, which the compiled "
                                f"core cannot evaluate; running on CVODES (slower)")
            return "cvodes"
        if not core_module.available():
            self._notice("cc", "no C compiler found (gcc or cc; set CC): running on CVODES, about 20x slower "
                               "than the compiled core")
            return "cvodes"
        return "c"

    def _notice(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, FallbackWarning, stacklevel=4)

    def _start(self, x0, law, p, mode: str | None) -> tuple[int, np.ndarray] | Raw:
        """The initial mode and state: chosen by the generated select (as every switch),
        or the given mode with its rows projected to zero slip.  A robot that tips at the
        start (select's tip: a load of the mode it would start in is <= 0) gives the Raw of
        that tip, the initial sample only."""
        hy = self.hybrid
        u0 = law(0.0, x0)
        if mode is None:
            nf = 2 * len(self.spec.wheels)
            m, x, (tip_mode, tip_k) = hy.choose(x0, u0, p, self.h, np.zeros(nf), -1)
            if m < 0 and tip_mode >= 0 and tip_k >= 0:  # (as the C core's tip_mode)
                return Raw([0.0], [np.r_[x0, 0.0, 0.0]], [tip_mode], [], TIPPED, tip_k)
            if not (0 <= m < len(self.spec.modes)) or not np.all(np.isfinite(x)):
                raise SimulationError(no_mode_message(0.0, None, hy.slips(x0, p)))
            return m, x
        if mode not in self.spec.names:
            raise InputError(f"unknown mode {mode!r}; modes: {', '.join(self.spec.names)}")
        m = self.spec.names.index(mode)
        held = self.spec.modes[m].held
        nr = len(self.spec.rows)
        select = np.array([1.0 if k in held else 0.0 for k in range(nr)])
        x = np.array(hy.reset(x0, select, np.zeros(nr), p)[0]).ravel() if held else x0.copy()
        return m, x

    # ---- a run --------------------------------------------------------------------
    def run(self, x0=None, torques=(0.0, 0.0), t_end: float = 10.0, p=None, mode: str | None = None,
            description: str = "", **param_overrides) -> Results:
        """Simulate from x0 (default: at rest at the origin) for t_end [s].

        torques: a pair (T_r, T_l) [N m], a law of wmrgen.torques or a function f(t, x);
        p: the parameter vector (default: the model file's values), with param_overrides by
        name (``mu=0.1``); mode: the initial mode (default: chosen by the generated
        select, as at every switch; a given mode has its rows projected to zero slip);
        description: the run's description in its Results (default: the torque law's)."""
        x0, law, t_end, p = self._inputs(x0, torques, t_end, p, param_overrides)
        self._check_plausible(law, x0, p)
        route = self.route_for(law)
        build_started = _time.perf_counter()
        if route == "c":
            _ = self.core  # built (once per machine) and loaded before the clock of the run starts
        build_time = _time.perf_counter() - build_started
        started = _time.perf_counter()
        forced = None if mode is None else self._start(x0, law, p, mode)
        if route == "c":
            raw, fields = self._run_c(x0, law, t_end, p, forced)
        else:
            raw = self._run_python(route, x0, law, t_end, p, forced)
            fields = None
        raw.stats["wall_time"] = _time.perf_counter() - started  # the run only: no compile, no load
        raw.stats["build_time"] = build_time
        if route == "c" and self.options.progress:  # one call into C: report its end
            print(f"  t = {raw.t[-1]:8.3f} / {t_end:g} s done in {raw.stats['wall_time']:.3f} s, "
                  f"{len(raw.switches)} switches", file=sys.stderr)
        description = description or self.describe(law)
        return self._results(raw, route, law, p, description, fields)

    @property
    def core(self):
        """The compiled core of the model (built on first use, then kept)."""
        if self._core is None:
            self._core = core_module.load(self.model, progress=True if self.options.progress else None)
        return self._core

    def _run_c(self, x0, law, t_end, p, forced):
        o = self.options
        core = self.core
        prof = law.profile()
        run = core.run(p, self.h, prof, x0, t_end, o.rtol, o.atol, o.dt_output, o.event_tol, o.gamma,
                       o.max_switches, o.max_steps, forced=forced, hybrid=self.hybrid if forced else None)
        name = self.spec.status_name(run.status)
        status = _C_STATUS.get(name, "bad")
        if status == "bad":
            s = run.summary
            mode = self.spec.names[s.mode] if 0 <= s.mode < len(self.spec.names) else "?"
            raise SimulationError(core_failure_message(name, float(s.t_end), mode, float(s.h_fail), int(s.fail_index),
                                                       (*self.model.state_labels, "work_torque", "work_friction"),
                                                       o.max_steps))
        raw = Raw(run.t, np.hstack([run.x, run.work]), run.mode, run.switches, status,
                  run.state.last_crossing if run.state is not None else -1)
        if run.summary is not None:
            s = run.summary
            raw.stats.update(steps=int(s.steps), rejected=int(s.rejected), rhs_evaluations=int(s.rhs_evaluations),
                             final_state=np.array(s.x[:], float))  # the integrator's own, unprojected
        return raw, core

    def _run_python(self, route, x0, law, t_end, p, forced) -> Raw:
        from .cvodes import CvodesRoute
        from .scipy_route import ScipyRoute

        o, hy = self.options, self.hybrid
        start = forced if forced is not None else self._start(x0, law, p, None)
        if isinstance(start, Raw):  # it tips at the start
            return start
        m0, xs = start
        stepper: CvodesRoute | ScipyRoute
        if route == "cvodes":
            stepper = CvodesRoute(self.model, self.spec, law, o, p)
            stepper.v_stick = self.h[self.spec.threshold_names.index("v_stick")]
        else:
            stepper = ScipyRoute(self.model, self.spec, law, o, p)
        prof = law.profile()
        jumps = sorted({j for w in prof for j in w.jumps()}) if prof is not None else []
        ufun = law.function(len(self.model.state_labels))

        def u(t: float, x: np.ndarray) -> np.ndarray:
            return np.array(ufun(t, x)).ravel()

        loop = Loop(hy, p, self.h, u, stepper.pieces, jumps, o.dt_output, o.event_tol, o.max_switches,
                    progress=o.progress, u_function=ufun)
        raw = loop.run(m0, np.r_[xs, 0.0, 0.0], t_end)
        if isinstance(stepper, CvodesRoute):
            raw.stats["integrator_calls"] = stepper.calls
            raw.stats["failed_calls"] = stepper.failures
        else:
            raw.stats["rhs_evaluations"] = stepper.evaluations
        return raw

    # ---- results --------------------------------------------------------------------
    def _results(self, raw: Raw, route: str, law: TorqueLaw, p, description: str, core) -> Results:
        spec, model = self.spec, self.model
        nx = len(model.state_labels)
        t = np.asarray(raw.t, float)
        Y = np.asarray(raw.y, float).reshape(len(t), nx + 2)
        modes = np.asarray(raw.mode, dtype=int)
        names = np.array(spec.names, dtype=object)[modes]
        switches = [Switch(float(ts), spec.names[a], spec.names[b], spec.modes[a].crossings[k].label
                           if 0 <= k < len(spec.modes[a].crossings) else "torque jump", float(e))
                    for ts, a, b, k, e in raw.switches]
        status, message = "completed", ""
        t_stop = float(t[-1])
        if raw.status == TIPPED:
            status = "tipped"
            message = tip_message(spec, int(modes[-1]), raw.crossing, t_stop)
            warnings.warn(message, TippingWarning, stacklevel=3)
        elif raw.status == SWITCH_LIMIT:
            status = "switch_limit"
            message = (f"more than max_switches = {self.options.max_switches} switches by t = {t_stop:.9g} s"
                       f"{_switch_pattern(switches)}; run stopped, results up to there are returned")
            warnings.warn(message, SwitchLimitWarning, stacklevel=3)
        elif raw.status == NO_MODE:
            raise SimulationError(no_mode_message(t_stop, spec.names[int(modes[-1])]))
        else:
            message = _chattering(switches, float(raw.stats.get("wall_time", 0.0)))
            if message:
                warnings.warn(message, ChatteringWarning, stacklevel=3)
        X, W = Y[:, :nx], Y[:, nx:]
        labels = self._labels
        field_names = ("u", *spec.record_fields, "kinetic_energy", "potential_energy", "work")

        def compute() -> dict:
            U = _torques_at(law, t, X, modes)
            rows = core.fields(modes, X, U, p) if core is not None else _fields_casadi(self, modes, X, U, p)
            out, c = {}, 0
            for name in field_names[:-2]:
                n = len(labels[name])
                out[name] = rows[:, c:c + n].copy()
                c += n
            pe = model.function("potential_energy").map(len(t))  # the generated V(x, p)
            out["potential_energy"] = np.array(pe(X.T, np.tile(np.reshape(p, (-1, 1)), (1, len(t))))).reshape(-1, 1)
            out["work"] = W.copy()
            return out

        stats = {"route": route, "samples": len(t), "switches": len(switches), **raw.stats}
        return Results(t, X.copy(), names, Fields(compute, field_names), switches, status, message,
                       dict(zip(model.parameter_names, map(float, p))), description, labels,
                       tuple(model.state_labels), route, stats, model.all_roll)

    @functools.cached_property
    def _labels(self) -> dict:
        m = self.model
        first = f"{self.spec.modes[0].name}_outputs"
        labels = {"u": tuple(m.input_labels)}
        for f in self.spec.record_fields:
            labels[f] = tuple(m.labels(first, f))
        labels["kinetic_energy"] = ("kinetic_energy",)
        labels["potential_energy"] = ("potential_energy",)
        labels["work"] = ("W_torque", "W_ground")
        return labels

    # ---- many runs ------------------------------------------------------------------
    def run_batch(self, P, torques, t_end: float, x0=None, threads: int | None = None) -> dict:
        """Summaries of many runs of the compiled core (no samples): P an (N, n_p) array of
        parameter rows (or a list of override dicts), torques one time law or a list of N,
        x0 one state or an (N, n_x) array; t_end [s] the end time of every run; threads: the
        threads to run them on (default: every core).  Returns arrays: status, mode, n_switches,
        first_slip (-1: never), t_end, x (final states), time_in_mode, peak_use (per
        wheel: the largest friction demand / limit) and peak_use_t (when), switch_t and
        switch_to (the first 16 switches: times, modes entered), work_torque, work_ground,
        ke_start, ke_end, reset_energy, steps."""
        o = self.options
        t_end = scalar(t_end, "t_end", minimum=0, exclusive=True)
        if isinstance(P, (list, tuple)) and P and isinstance(P[0], dict):
            P = np.array([self.model.parameters(**d) for d in P])
        else:
            P = vector(P, "P", self.model.parameter_names, allow_batch=True)
            P = np.atleast_2d(P)
            for k in range(len(P)):
                self.model.check_parameters(P[k])
        n = len(P)
        laws = [as_torque_law(w) for w in torques] if isinstance(torques, (list, tuple)) and torques \
            and not isinstance(torques[0], (int, float)) else [as_torque_law(torques)] * n
        if len(laws) != n:
            raise InputError(f"run_batch: {n} parameter rows but {len(laws)} torque laws")
        profiles = [w.profile() for w in laws]
        if any(pr is None for pr in profiles):
            raise InputError("run_batch runs time laws only (the compiled core); a state-feedback law needs run()")
        labels = self.model.state_labels
        X0 = np.zeros((n, len(labels))) if x0 is None else np.atleast_2d(vector(x0, "x0", labels, allow_batch=True))
        if len(X0) == 1 and n > 1:
            X0 = np.repeat(X0, n, axis=0)
        core = self.core
        threads = threads or min(2, n)
        sums = core.run_batch(P, X0, profiles, t_end, self.h, o.rtol, o.atol, o.dt_output, o.event_tol, o.gamma,
                              o.max_switches, o.max_steps, threads=threads)
        nm, nw = len(self.spec.modes), len(self.spec.wheels)
        out = {
            "status": np.array([_C_STATUS.get(self.spec.status_name(s.status), "bad")
                                if self.spec.status_name(s.status) not in ("OK", "SWITCHED") else "completed"
                                for s in sums], dtype=object),
            "mode": np.array([self.spec.names[s.mode] if 0 <= s.mode < nm else "" for s in sums], dtype=object),
            "n_switches": np.array([s.n_switches for s in sums]),
            "first_slip": np.array([s.first_slip for s in sums]),
            "t_end": np.array([s.t_end for s in sums]),
            "x": np.array([list(s.x) for s in sums]),
            "time_in_mode": np.array([list(s.time_in_mode)[:nm] for s in sums]),
            "peak_use": np.array([list(s.peak_use)[:nw] for s in sums]),
            "peak_use_t": np.array([list(s.peak_use_t)[:nw] for s in sums]),
            "switch_t": [list(s.switch_t)[:min(16, s.n_switches)] for s in sums],
            "switch_to": [[self.spec.names[m] for m in list(s.switch_to)[:min(16, s.n_switches)]] for s in sums],
            "work_torque": np.array([s.work_torque for s in sums]),
            "work_ground": np.array([s.work_friction for s in sums]),
            "ke_start": np.array([s.ke_start for s in sums]),
            "ke_end": np.array([s.ke_end for s in sums]),
            "reset_energy": np.array([s.reset_energy for s in sums]),
            "steps": np.array([s.steps for s in sums]),
        }
        return out

    def with_options(self, **changes) -> Simulator:
        """A simulator of the same model with some options changed (changes: Options fields by
        name, e.g. ``integrator="cvodes"``)."""
        return Simulator(self.model, replace(self.options, **changes))


_SPECS: dict[str, HybridSpec] = {}  # manifest sha256 -> its hybrid spec
_PLAUSIBLE: dict = {}  # (manifest sha256, law, p, x0) -> absurd_input's verdict


def _spec(model: Model) -> HybridSpec:
    """The hybrid spec of a model's manifest (read once per process and manifest)."""
    spec = _SPECS.get(model.manifest_sha256)
    if spec is None:
        spec = load_spec(model.manifest, str(model.folder / "manifest.json"))
        if len(_SPECS) >= 64:
            _SPECS.clear()
        _SPECS[model.manifest_sha256] = spec
    return spec


CHATTER = 1e-3  # switches closer than this [s] are chattering, not stick-slip
CHATTER_NOTICE = 50  # a completed run with this many switches within CHATTER of the one before says so


def _chattering(switches: list, wall_time: float) -> str:
    """The notice of a completed run whose switches came within CHATTER of each other at least
    CHATTER_NOTICE times ("" otherwise): how many, between which modes, when, and what it cost."""
    if len(switches) <= CHATTER_NOTICE:
        return ""
    times = np.array([s.time for s in switches])
    close = np.nonzero(np.diff(times) < CHATTER)[0] + 1  # switches close to the one before
    if len(close) < CHATTER_NOTICE:
        return ""
    pairs: dict[tuple[str, ...], int] = {}
    for k in close:  # the pair of modes it most often switches between (ties: the first seen)
        key = tuple(sorted((switches[k].from_mode, switches[k].to_mode)))
        pairs[key] = pairs.get(key, 0) + 1
    a, b = max(pairs, key=lambda pair: pairs[pair])
    return (f"chattering: {len(close)} of {len(switches)} switches came within {CHATTER * 1e3:g} ms of the one "
            f"before, most often between {a} and {b}, from t = {times[close[0]]:.6g} to {times[close[-1]]:.6g} s; "
            f"each costs a mode selection and a restart of the integrator, which is where most of this run's "
            f"{wall_time:.3g} s went (either the input switches the contacts that fast, or the modes chatter: "
            f"a tie the thresholds do not resolve, see Options.thresholds)")


def _switch_pattern(switches: list) -> str:
    """What the last switches look like: periodic stick-slip (seconds apart: raise
    max_switches) or chattering (switches within CHATTER of each other: a tie the
    thresholds do not resolve)."""
    if len(switches) < 2:
        return ""
    gaps = np.diff([s.time for s in switches[-8:]])
    pair = f"{switches[-1].from_mode} and {switches[-1].to_mode}"
    if float(np.median(gaps)) < CHATTER:
        return (f": chattering between {pair}, switches {float(np.median(gaps)):.3g} s apart "
                f"(a tie the thresholds do not resolve; see Options.thresholds)")
    return (f": periodic stick-slip between {pair}, switches {float(np.median(gaps)):.3g} s apart "
            f"(raise max_switches, or 0 for no limit)")


def _torques_at(law: TorqueLaw, t: np.ndarray, X: np.ndarray, modes: np.ndarray) -> np.ndarray:
    prof = law.profile()
    if prof is not None:
        return sample_torques(prof, t, modes)
    f = law.function(X.shape[1]).map(len(t))
    return np.array(f(t.reshape(1, -1), X.T)).T


def _fields_casadi(sim: Simulator, modes: np.ndarray, X: np.ndarray, U: np.ndarray, p) -> np.ndarray:
    """The record rows [u, record fields..., kinetic energy] by the generated CasADi
    functions (the C core's record_fields does the same in C)."""
    m = sim.model
    parts = []
    for name in sim.spec.record_fields:
        parts.append(len(m.labels(f"{sim.spec.modes[0].name}_outputs", name)))
    rows = np.empty((len(modes), U.shape[1] + sum(parts) + 1))
    rows[:, :U.shape[1]] = U
    for k, mode in enumerate(sim.spec.modes):
        idx = np.nonzero(modes == k)[0]
        if not len(idx):
            continue
        f = m.function(f"{mode.name}_outputs").map(len(idx))
        res = f.call({"x": X[idx].T, "u": U[idx].T, "p": np.tile(np.reshape(p, (-1, 1)), (1, len(idx)))})
        c = U.shape[1]
        for name, n in zip(sim.spec.record_fields, parts):
            rows[idx, c:c + n] = np.array(res[name]).T
            c += n
    e = m.function("energy").map(len(modes))
    rows[:, -1] = np.array(e(X.T, np.tile(np.reshape(p, (-1, 1)), (1, len(modes))))).ravel()
    return rows


def simulate(model: Model | str = "paper", x0=None, torques=(0.0, 0.0), t_end: float = 10.0, p=None,
             options: Options | None = None, **kw) -> Results:
    """One-call hybrid simulation: ``Simulator(model, options).run(x0, torques, t_end, p, **kw)``.

    model: a Model or a model's name; x0: the initial state (default: at rest at the
    origin); torques: a pair (T_r, T_l) [N m], a torque law or a function f(t, x); t_end [s]:
    the end time; p: the parameter vector (default: the model file's); options: Options;
    kw: what Simulator.run takes besides (``mode``, ``description``, parameter overrides by
    name such as ``mu=0.1``)."""
    return Simulator(model, options).run(x0, torques, t_end, p, **kw)
