"""A sweep's specification: what varies, how, and the run table it expands to.

A sweep fixes a model, a torque law, the simulated time and the simulator options,
and varies *inputs* along *axes*:

* a model parameter by name (``mu``, ``m_p``; a per-wheel base name such as ``mu`` on a
  model with ``mu_r`` and ``mu_l`` sets both wheels);
* an initial-state entry ``x0.<label>`` (``x0.thetadot_r``), or ``x0.speed``: a straight
  rolling start at that forward speed [m/s] along the initial heading;
* a torque-law field ``torque.<field>`` (``torque.amplitude`` sets both wheels,
  ``torque.amplitude_r`` one);
* ``t_end``, the simulated time [s].

Grid axes are crossed (full factorial, the first axis varying slowest); random axes are
drawn independently per run, ``samples`` draws per grid point.  Run ``k`` of a sweep is
the same scenario whatever the chunking, the engine or the number of workers: grid
indices follow from ``k``; each random axis draws from its own stream, seeded by
``(seed, crc32(axis name))`` with numpy's PCG64, and transforms the generator's
uniform doubles itself (so the values do not depend on numpy's distribution code, and
adding an axis leaves the draws of the others unchanged).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import InputError, WmrgenError
from .chunk import column_name, result_columns

FORMAT = 1
MAX_RUNS = 100_000_000  # beyond this the inputs alone need gigabytes: split the study

# torque law -> the per-run parameter vector of the law (the chunk contract's `torque` columns)
LAW_FIELDS: dict[str, tuple[str, ...]] = {
    "constant": ("T_r", "T_l"),
    "sinusoid": ("amplitude_r", "amplitude_l", "omega", "phase_r", "phase_l", "offset_r", "offset_l"),
    "step": ("time", "before_r", "before_l", "after_r", "after_l"),
    "ramp": ("t_start", "t_end", "start_r", "start_l", "end_r", "end_l"),
}
# fields given for both wheels at once (name -> name_r, name_l)
LAW_PAIRS = {"constant": ("T",), "sinusoid": ("amplitude", "phase", "offset"), "step": ("before", "after"),
             "ramp": ("start", "end")}
LAW_DEFAULTS = {"sinusoid": {"amplitude_r": 4.0, "amplitude_l": 4.0, "omega": 1.0, "phase_r": 0.0, "phase_l": 0.0,
                             "offset_r": 0.0, "offset_l": 0.0}}
NOT_OPTIONS = ("progress",)  # Options fields a sweep does not pass on
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice")
TOP_KEYS = ("model", "t_end", "seed", "samples", "trajectories", "chunk_size", "torque", "parameters", "x0",
            "options", "grid", "random")
ROLLING_BODY = ("xdot_c", "ydot_c", "phidot")  # with every wheel's thetadot_<w>: what x0.speed sets


def rolling_start(state_labels) -> tuple[str, ...]:
    """The states x0.speed sets: the body's velocities and every wheel's spin rate."""
    return ROLLING_BODY + tuple(n for n in state_labels if n.startswith("thetadot_"))


# --------------------------------------------------------------------------------------
# Distributions of random axes
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def spec(self):
        return {"uniform": [self.low, self.high]}


@dataclass(frozen=True)
class LogUniform:
    low: float
    high: float

    def spec(self):
        return {"loguniform": [self.low, self.high]}


@dataclass(frozen=True)
class Normal:
    mean: float
    sd: float

    def spec(self):
        return {"normal": [self.mean, self.sd]}


@dataclass(frozen=True)
class Choice:
    values: tuple

    def spec(self):
        return {"choice": list(self.values)}


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{where}: {v!r} is not finite")
    return v


def _count(value, where: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{where}: expected a whole number, got {value!r}")
    v = int(value)
    if v < 0:
        raise InputError(f"{where}: a negative count ({v})")
    if v < minimum:
        raise InputError(f"{where}: must be at least {minimum}, got {v}")
    return v


def _distribution(spec, where: str) -> dict[str, list[float]]:
    if hasattr(spec, "spec") and callable(spec.spec):
        spec = spec.spec()
    if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise InputError(f"{where}: a random axis is one of {{uniform = [low, high]}}, {{loguniform = [low, high]}}, "
                         f"{{normal = [mean, sd]}}, {{choice = [v1, v2, ...]}}; got {spec!r}")
    kind, args = next(iter(spec.items()))
    if not isinstance(args, (Sequence, np.ndarray)) or isinstance(args, str):
        raise InputError(f"{where}: {kind} takes a list of numbers, got {args!r}")
    vals = [_number(a, f"{where}.{kind}") for a in args]
    if kind == "choice":
        if not vals:
            raise InputError(f"{where}: choice from an empty list")
        return {kind: vals}
    if len(vals) != 2:
        raise InputError(f"{where}: {kind} takes 2 numbers, got {len(vals)}")
    a, b = vals
    if kind in ("uniform", "loguniform") and not a < b:
        raise InputError(f"{where}: {kind} [{a:g}, {b:g}] is an empty range (low must be < high)")
    if kind == "loguniform" and a <= 0:
        raise InputError(f"{where}: loguniform needs low > 0, got {a:g}")
    if kind == "normal" and not b > 0:
        raise InputError(f"{where}: normal needs sd > 0, got {b:g}")
    return {kind: vals}


def _grid_values(spec, where: str) -> list[float]:
    """A list of numbers, {start, stop, num [, scale = "log"]} or {start, stop, step}."""
    if isinstance(spec, np.ndarray):
        spec = spec.tolist()
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys - {"start", "stop", "num", "step", "scale"} or not {"start", "stop"} <= keys or \
                ("num" in keys) == ("step" in keys):
            raise InputError(f"{where}: a range is {{start, stop, num}} (optionally scale = \"log\") or "
                             f"{{start, stop, step}}; got keys {sorted(keys)}")
        a, b = _number(spec["start"], f"{where}.start"), _number(spec["stop"], f"{where}.stop")
        scale = spec.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise InputError(f"{where}.scale: 'linear' or 'log', got {scale!r}")
        if "num" in spec:
            n = spec["num"]
            if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n == 0:
                raise InputError(f"{where}: an empty range (num = 0)")
            n = _count(n, f"{where}.num")
            if n > 1 and a == b:
                raise InputError(f"{where}: an empty range (start = stop = {a:g}); give a list for one value")
            if scale == "log":
                if a <= 0 or b <= 0:
                    raise InputError(f"{where}: a log range needs start and stop > 0")
                return np.geomspace(a, b, n).tolist()
            return np.linspace(a, b, n).tolist()
        if scale != "linear":
            raise InputError(f"{where}: scale = \"log\" goes with num, not step")
        step = _number(spec["step"], f"{where}.step")
        if step == 0 or (b - a) * step < 0 or a == b:
            raise InputError(f"{where}: an empty range (from {a:g} to {b:g} in steps of {step:g})")
        n = math.floor((b - a) / step * (1 + 1e-12) + 1e-9) + 1
        return [a + k * step for k in range(n)]
    if isinstance(spec, (Sequence,)) and not isinstance(spec, str):
        if len(spec) == 0:
            raise InputError(f"{where}: an empty list of values")
        return [_number(v, f"{where}[{k}]") for k, v in enumerate(spec)]
    raise InputError(f"{where}: a grid axis is a list of numbers, {{start, stop, num}} or {{start, stop, step}}; "
                     f"got {spec!r}")


def _flatten(table: Mapping, where: str, prefix: str = "") -> dict[str, Any]:
    """TOML dotted keys (torque.amplitude = ...) arrive as nested tables; a value that is
    itself a range or distribution table stays whole."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping) and k in ("torque", "x0") and not prefix:
            out.update(_flatten(v, where, f"{name}."))
        else:
            out[name] = v
    return out


# --------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------
class Sweep:
    """A parameter study over one model.

    >>> sw = Sweep("paper", torque={"law": "sinusoid", "amplitude": 4.0}, t_end=10.0,
    ...            grid={"torque.amplitude": {"start": 1, "stop": 8, "num": 8}},
    ...            random={"mu": Uniform(0.05, 0.3)}, samples=100, seed=1)
    >>> sw.n_runs
    800

    Every argument is checked here, against the model: an unknown name, an empty range,
    a negative count or a parameter value the model refuses raises InputError (one line)."""

    def __init__(self, model="paper", *, torque="sinusoid", t_end: float = 10.0, parameters=None, x0=None,
                 grid=None, random=None, samples: int | None = None, seed: int = 0, trajectories=None,
                 options=None, chunk_size: int | None = None, source: str = ""):
        from wmrgen import Model
        where = f"{source}: " if source else ""
        self.source = source
        try:
            self.model = model if isinstance(model, Model) else Model(model)
        except WmrgenError as exc:
            raise type(exc)(f"{where}model: {exc}") from None
        m = self.model
        self.model_ref = _model_ref(model, m)
        self.t_end = _number(t_end, f"{where}t_end")
        if self.t_end <= 0:
            raise InputError(f"{where}t_end must be > 0 s, got {self.t_end:g}")
        self.seed = _count(seed, f"{where}seed", minimum=0)
        self.chunk_size = None if chunk_size is None else _count(chunk_size, f"{where}chunk_size")

        # --- the torque law and its fixed values ---
        self.law, fixed_torque = self._torque(torque, where)
        # --- fixed parameters (validated with the model's own checks) ---
        params = dict(parameters or {})
        for k, v in params.items():
            self._parameter_targets(k, f"{where}parameters.{k}")
            _number(v, f"{where}parameters.{k}")
        try:
            base_p = m.parameters(**{k: float(v) for k, v in params.items()})
        except InputError as exc:
            raise InputError(f"{where}parameters: {exc}") from None
        self.base_p = base_p
        # --- fixed initial state ---
        self.base_x0 = np.zeros(len(m.state_labels))
        self.base_speed: float | None = None
        for k, v in _flatten({"x0": dict(x0 or {})}, where).items():
            self._set_x0(k, _number(v, f"{where}{k}"), where)
        self.base_torque = fixed_torque

        # --- axes ---
        self.grid: list[tuple[str, list[float]]] = []
        self.random: list[tuple[str, dict]] = []
        seen: set[str] = set()
        for kind, table in (("grid", grid), ("random", random)):
            if table is None:
                continue
            items = list(table.items()) if isinstance(table, Mapping) else list(table)
            flat: list[tuple[str, Any]] = []
            for item in items:
                if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str)):
                    raise InputError(f"{where}{kind}: expected a table of axis = values, got {item!r}")
                flat += list(_flatten({item[0]: item[1]}, where).items())
            for name, spec in flat:
                w = f"{where}{kind}.{name}"
                self._check_axis_name(name, w)
                if name in seen:
                    raise InputError(f"{w}: the axis {name!r} is given twice")
                seen.add(name)
                if kind == "grid":
                    self.grid.append((name, _grid_values(spec, w)))
                else:
                    self.random.append((name, _distribution(spec, w)))
        if not self.grid and not self.random:
            raise InputError(f"{where}the sweep has no axes: give [grid] or [random] axes "
                             f"(`wmrgen simulate` runs one scenario)")
        self._check_conflicts(where)
        if self.random:
            if samples is None:
                raise InputError(f"{where}samples: give the number of random draws (per grid point)")
            self.samples = _count(samples, f"{where}samples")
        else:
            if samples not in (None, 1):
                raise InputError(f"{where}samples = {samples!r} but no axis is random: the runs would repeat")
            self.samples = 1
        n = self.samples
        for _, values in self.grid:
            n *= len(values)
        if n > MAX_RUNS:
            raise InputError(f"{where}the sweep has {n} runs; at most {MAX_RUNS} in one sweep (split it)")
        self.n_runs = n
        self.grid_shape = tuple(len(v) for _, v in self.grid)
        self.trajectory_runs = self._trajectories(trajectories, where)
        self.options = self._options(options, where)
        self._draws: dict[str, np.ndarray] = {}
        self._validate_all(where)

    # ---- pieces of the constructor ------------------------------------------------------
    def _torque(self, torque, where):
        from ..torques import Constant, Ramp, Sinusoid, Step
        if isinstance(torque, (Constant, Sinusoid, Step, Ramp)):
            law = {Constant: "constant", Sinusoid: "sinusoid", Step: "step", Ramp: "ramp"}[type(torque)]
            prof = {f: getattr(torque, f) for f in torque.__dataclass_fields__}
            torque = {"law": law, **prof}
        if isinstance(torque, str):
            torque = {"law": torque}
        if not isinstance(torque, Mapping) or "law" not in torque:
            raise InputError(f"{where}torque: give the law (torque.law = constant | sinusoid | step | ramp) and its "
                             f"values, got {torque!r}")
        law = str(torque["law"]).strip().lower()
        if law not in LAW_FIELDS:
            raise InputError(f"{where}torque.law: unknown law {torque['law']!r}; laws: {', '.join(LAW_FIELDS)}")
        values = dict(LAW_DEFAULTS.get(law, {}))
        for k, v in torque.items():
            if k == "law":
                continue
            w = f"{where}torque.{k}"
            if isinstance(v, (tuple, list)) and k in LAW_PAIRS[law]:
                if len(v) != 2:
                    raise InputError(f"{w}: a pair (right, left), got {len(v)} values")
                values[f"{k}_r"], values[f"{k}_l"] = _number(v[0], w), _number(v[1], w)
                continue
            for f in self._torque_targets(law, k, w):
                values[f] = _number(v, w)
        return law, values

    def _torque_targets(self, law: str, key: str, where: str) -> list[str]:
        if key in LAW_FIELDS[law]:
            return [key]
        if key in LAW_PAIRS[law]:
            return [f"{key}_r", f"{key}_l"]
        fields = sorted(set(LAW_FIELDS[law]) | set(LAW_PAIRS[law]))
        raise InputError(f"{where}: the {law} law has no field {key!r}; fields: {', '.join(fields)}")

    def _parameter_targets(self, key: str, where: str) -> list[int]:
        names = self.model.parameter_names
        targets = [k for k, n in enumerate(names)
                   if n == key or (key not in names and n.endswith(("_r", "_l")) and n.rsplit("_", 1)[0] == key)]
        if not targets:
            raise InputError(f"{where}: unknown parameter {key!r} for model {self.model.name!r}; parameters: "
                             f"{', '.join(names)}")
        return targets

    def _set_x0(self, name: str, value: float, where: str):
        label = name.split(".", 1)[1]
        self._check_axis_name(name, f"{where}{name}")
        if label == "speed":
            self.base_speed = value
        else:
            self.base_x0[self.model.state_labels.index(label)] = value

    def _check_axis_name(self, name: str, where: str):
        labels = self.model.state_labels
        if name == "t_end":
            return
        if name.startswith("x0."):
            label = name[3:]
            if label != "speed" and label not in labels:
                raise InputError(f"{where}: unknown state entry {label!r}; entries: speed, {', '.join(labels)}")
            return
        if name.startswith("torque."):
            self._torque_targets(self.law, name[7:], where)
            return
        self._parameter_targets(name, where)

    def _check_conflicts(self, where):
        names = {n for n, _ in self.grid} | {n for n, _ in self.random}
        reserved = set(result_columns(self.model.modes))
        cols: dict[str, str] = {}
        for n in sorted(names):
            c = column_name(n)
            if c in cols or c in reserved:
                raise InputError(f"{where}the axis {n!r} would share the summary column {c!r} with "
                                 f"{cols.get(c, 'a result column')!r}")
            cols[c] = n
        speed = self.base_speed is not None or "x0.speed" in names
        if speed:
            start = rolling_start(self.model.state_labels)
            clash = sorted({f"x0.{s}" for s in start} & names) + \
                [f"x0.{s}" for s in start if self.base_x0[self.model.state_labels.index(s)] != 0.0]
            if clash:
                raise InputError(f"{where}x0.speed sets a straight rolling start ({', '.join(start)}; phidot = 0); "
                                 f"do not give {', '.join(sorted(set(clash)))} as well")
            self._radius = self._wheel_radii(where)
        missing = [f for f in LAW_FIELDS[self.law] if f not in self.base_torque
                   and not any(f in self._torque_targets(self.law, n[7:], "")
                               for n in names if n.startswith("torque."))]
        if missing:
            raise InputError(f"{where}torque: the {self.law} law needs {', '.join(missing)} (a fixed value in "
                             f"[torque] or an axis torque.<field>)")

    def _wheel_radii(self, where) -> dict[str, int]:
        """wheel -> the index of the parameter that is its radius."""
        wheels = [n[len("thetadot_"):] for n in self.model.state_labels if n.startswith("thetadot_")]
        idx = {}
        for k, info in enumerate(self.model.info):
            for use in info.used_in:
                for w in wheels:
                    if use == f"wheels[{w}].radius":
                        idx[w] = k
        if set(idx) != set(wheels):
            raise InputError(f"{where}x0.speed: model {self.model.name!r} does not name its wheel radii")
        return idx

    def _trajectories(self, spec, where) -> np.ndarray:
        n = self.n_runs
        if spec is None or spec is False:
            return np.zeros(0, dtype=np.int64)
        if isinstance(spec, str):
            if spec != "all":
                raise InputError(f"{where}trajectories: a count, a list of run numbers or \"all\", got {spec!r}")
            return np.arange(n, dtype=np.int64)
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            k = _count(spec, f"{where}trajectories", minimum=0)
            if k > n:
                raise InputError(f"{where}trajectories = {k}, but the sweep has only {n} runs")
            return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.int64)) if k else np.zeros(0, np.int64)
        if isinstance(spec, (Sequence, np.ndarray)):
            ids = []
            for v in spec:
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    raise InputError(f"{where}trajectories: run numbers are whole numbers, got {v!r}")
                if not 0 <= int(v) < n:
                    raise InputError(f"{where}trajectories: run {int(v)} is outside 0..{n - 1}")
                ids.append(int(v))
            return np.unique(np.array(ids, dtype=np.int64))
        raise InputError(f"{where}trajectories: a count, a list of run numbers or \"all\", got {spec!r}")

    def _options(self, spec, where) -> dict[str, Any]:
        """Keyword arguments of wmrgen.Options (checked by it); the compiled route by default."""
        import dataclasses

        import wmrgen
        spec = dict(spec or {})
        known = [f.name for f in dataclasses.fields(wmrgen.Options) if f.name not in NOT_OPTIONS]
        unknown = sorted(set(spec) - set(known))
        if unknown:
            raise InputError(f"{where}options: unknown option {unknown[0]!r}; options: {', '.join(known)}")
        if "integrator" in known:
            spec.setdefault("integrator", "c")
        try:
            json.dumps(spec)
            o = wmrgen.Options(**spec)
            if hasattr(o, "checked"):
                o.checked()
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise InputError(f"{where}options: {exc}") from None
            raise InputError(f"{where}options: {exc}") from None
        return spec

    # ---- the run table --------------------------------------------------------------------
    @property
    def axes(self) -> list[str]:
        return [n for n, _ in self.grid] + [n for n, _ in self.random]

    def _draw(self, name: str, spec: dict) -> np.ndarray:
        if name not in self._draws:
            ss = np.random.SeedSequence(self.seed, spawn_key=(zlib.crc32(name.encode()),))
            u = np.random.Generator(np.random.PCG64(ss)).random(self.n_runs)
            kind, a = next(iter(spec.items()))
            if kind == "uniform":
                v = a[0] + (a[1] - a[0]) * u
            elif kind == "loguniform":
                v = np.exp(math.log(a[0]) + (math.log(a[1]) - math.log(a[0])) * u)
            elif kind == "normal":
                # Box-Muller with a second stream of the same axis
                ss2 = np.random.SeedSequence(self.seed, spawn_key=(zlib.crc32(name.encode()), 1))
                u2 = np.random.Generator(np.random.PCG64(ss2)).random(self.n_runs)
                v = a[0] + a[1] * np.sqrt(-2.0 * np.log1p(-u)) * np.cos(2.0 * math.pi * u2)
            else:  # choice
                vals = np.array(a, dtype=float)
                v = vals[np.minimum((u * len(vals)).astype(np.int64), len(vals) - 1)]
            self._draws[name] = v
        return self._draws[name]

    def inputs(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """The value of every axis for runs lo..hi-1 (axis name -> float array)."""
        hi = self.n_runs if hi is None else hi
        runs = np.arange(lo, hi, dtype=np.int64)
        out: dict[str, np.ndarray] = {}
        if self.grid:
            idx = np.unravel_index(runs // self.samples, self.grid_shape)
            for (name, values), i in zip(self.grid, idx):
                out[name] = np.asarray(values, dtype=float)[i]
        for name, spec in self.random:
            out[name] = self._draw(name, spec)[lo:hi]
        return out

    def scenarios(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """The arrays of the chunk contract for runs lo..hi-1: run, p, x0, torque, t_end, trajectory."""
        hi = self.n_runs if hi is None else hi
        n = hi - lo
        values = self.inputs(lo, hi)
        P = np.tile(self.base_p, (n, 1))
        X = np.tile(self.base_x0, (n, 1))
        fields = LAW_FIELDS[self.law]
        T = np.tile(np.array([self.base_torque.get(f, np.nan) for f in fields]), (n, 1))
        t_end = np.full(n, self.t_end)
        speed = None if self.base_speed is None else np.full(n, self.base_speed)
        labels = self.model.state_labels
        for name, v in values.items():
            if name == "t_end":
                t_end = v.copy()
            elif name == "x0.speed":
                speed = v
            elif name.startswith("x0."):
                X[:, labels.index(name[3:])] = v
            elif name.startswith("torque."):
                for f in self._torque_targets(self.law, name[7:], ""):
                    T[:, fields.index(f)] = v
            else:
                for k in self._parameter_targets(name, ""):
                    P[:, k] = v
        if speed is not None:
            phi = X[:, labels.index("phi")]
            X[:, labels.index("xdot_c")] = speed * np.cos(phi)
            X[:, labels.index("ydot_c")] = speed * np.sin(phi)
            X[:, labels.index("phidot")] = 0.0
            for w, k in self._radius.items():
                X[:, labels.index(f"thetadot_{w}")] = speed / P[:, k]
        runs = np.arange(lo, hi, dtype=np.int64)
        return {"run": runs, "p": P, "x0": X, "torque": T, "t_end": t_end,
                "trajectory": np.isin(runs, self.trajectory_runs)}

    def _validate_all(self, where: str, block: int = 100_000):
        """Every run's inputs, before any run: parameter rules and the model's parameter
        condition (vectorized), torque laws, finite initial states and positive times."""
        m = self.model
        # the refusing conditions (the manifest's roles), as Model.check_parameters reads them; the
        # diagnostics (the load-transfer bound) refuse nothing
        checks = [(m.function(name), strict) for name, (strict, _) in m.conditions.items()]
        for lo in range(0, self.n_runs, block):
            hi = min(self.n_runs, lo + block)
            s = self.scenarios(lo, hi)
            P = s["p"]
            bad = ~np.all(np.isfinite(P), axis=1)
            for k, info in enumerate(m.info):
                if info.rule == "positive":
                    bad |= P[:, k] <= 0
                elif info.rule == "nonnegative":
                    bad |= P[:, k] < 0
            for check, strict in checks if not bad.any() else ():
                margins = np.array(check.map(hi - lo)(P.T)).reshape(-1, hi - lo)
                bad |= ~np.all(margins > 0 if strict else margins >= 0, axis=0)
            bad |= ~np.all(np.isfinite(s["x0"]), axis=1) | ~np.all(np.isfinite(s["torque"]), axis=1)
            bad |= ~(s["t_end"] > 0)
            if self.law == "ramp":
                f = LAW_FIELDS["ramp"]
                bad |= ~(s["torque"][:, f.index("t_end")] > s["torque"][:, f.index("t_start")])
            if bad.any():
                i = int(np.argmax(bad))
                run = lo + i
                desc = ", ".join(f"{a} = {v[0]:g}" for a, v in self.inputs(run, run + 1).items())
                try:
                    m.check_parameters(P[i])
                    law_from_row(self.law, s["torque"][i])
                    if not np.all(np.isfinite(s["x0"][i])):
                        raise InputError("the initial state is not finite")
                    if not s["t_end"][i] > 0:
                        raise InputError(f"t_end must be > 0 s, got {s['t_end'][i]:g}")
                    raise InputError("its inputs are not valid")
                except InputError as exc:
                    raise InputError(f"{where}run {run} ({desc}): {exc}") from None

    # ---- identity ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The normalized specification (every default resolved, ranges expanded): a valid
        specification itself, stored with the results; Sweep.from_dict rebuilds the same runs."""
        d: dict[str, Any] = {
            "format": FORMAT,
            "model": self.model_ref,
            "t_end": self.t_end,
            "seed": self.seed,
            "samples": self.samples,
            "torque": {"law": self.law, **{f: float(v) for f, v in self.base_torque.items()}},
            "parameters": dict(zip(self.model.parameter_names, map(float, self.base_p))),
            "x0": {**{f"{k}": float(v) for k, v in zip(self.model.state_labels, self.base_x0) if v != 0.0},
                   **({"speed": self.base_speed} if self.base_speed is not None else {})},
            "options": dict(self.options),
            "grid": [[n, list(map(float, v))] for n, v in self.grid],
            "random": [[n, s] for n, s in self.random],
            "trajectories": ("all" if self.n_runs > 1 and len(self.trajectory_runs) == self.n_runs
                             else self.trajectory_runs.tolist()),
        }
        return d

    def identity(self) -> dict[str, Any]:
        """What makes two sweeps the same runs: the normalized spec without the model's
        location, plus the model's name and structure hash."""
        d = self.to_dict()
        d.pop("model")
        d["model_name"] = self.model.name
        d["structure_hash"] = self.model.manifest["model"]["structure_hash"]
        return d

    @property
    def hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def structure_hash(self) -> str:
        return str(self.model.manifest["model"]["structure_hash"])

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "", model=None) -> Sweep:
        if not isinstance(data, Mapping):
            raise InputError(f"{source or 'sweep'}: a specification is a table, got {type(data).__name__}")
        data = dict(data)
        data.pop("format", None)
        unknown = sorted(set(data) - set(TOP_KEYS))
        if unknown:
            where = f"{source}: " if source else ""
            raise InputError(f"{where}unknown key {unknown[0]!r}; keys: {', '.join(TOP_KEYS)}")
        for table in ("torque", "parameters", "x0", "options", "grid", "random"):
            if table in data and not isinstance(data[table], (Mapping, list)):
                raise InputError(f"{source + ': ' if source else ''}{table} must be a table, got {data[table]!r}")
        kw = {k: v for k, v in data.items() if k != "model"}
        return cls(model if model is not None else data.get("model", "paper"), source=source, **kw)

    @classmethod
    def from_toml(cls, path: str | Path) -> Sweep:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError(f"{path}: no such sweep file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read the sweep file ({exc})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path}: not valid TOML ({exc})") from None
        model = data.get("model")
        if isinstance(model, str) and ("/" in model or model.startswith(".")):
            data["model"] = str((path.parent / model).resolve())
        return cls.from_dict(data, source=str(path))

    def describe(self) -> str:
        axes = [f"{n} ({len(v)} values)" for n, v in self.grid]
        axes += [f"{n} ~ {next(iter(s))}{next(iter(s.values()))}" for n, s in self.random]
        draws = f" x {self.samples} draws" if self.random else ""
        return (f"{self.n_runs} runs of model {self.model.name} ({self.law} torques, {self.t_end:g} s): "
                + ", ".join(axes) + draws)


def _model_ref(model, m) -> str:
    """How workers find the model: a shipped model by name, any other by its absolute folder."""
    import os

    from ..locate import generated_dir
    if isinstance(model, str) and "/" not in model and os.sep not in model and not model.startswith("."):
        return model
    folder = m.folder.resolve()
    try:
        if folder.parent == generated_dir().resolve():
            return folder.name
    except OSError:
        pass
    return str(folder)


def law_from_row(law: str, row) -> Any:
    """The torque law of one run from its row of the contract's `torque` array."""
    from ..torques import Constant, Ramp, Sinusoid, Step
    v = dict(zip(LAW_FIELDS[law], map(float, row)))
    if law == "constant":
        return Constant(v["T_r"], v["T_l"])
    if law == "sinusoid":
        return Sinusoid((v["amplitude_r"], v["amplitude_l"]), v["omega"], (v["phase_r"], v["phase_l"]),
                        (v["offset_r"], v["offset_l"]))
    if law == "step":
        return Step(v["time"], (v["before_r"], v["before_l"]), (v["after_r"], v["after_l"]))
    return Ramp(v["t_start"], v["t_end"], (v["start_r"], v["start_l"]), (v["end_r"], v["end_l"]))
