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
indices follow from ``k``; each random axis draws from its own stream (``distributions``).

This module holds the ``Sweep`` (its construction, run table and identity); the pieces
it is built of live in ``values`` (checked numbers and grid ranges), ``distributions``
(random axes), ``laws`` (torque laws) and ``axes`` (axis names against the model).
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..base.errors import InputError, WmrgenError
from .axes import check_axes, check_axis_name, parameter_targets, read_axes
from .distributions import Choice, LogUniform, Normal, Uniform, draw
from .laws import LAW_FIELDS, law_from_row, law_targets, torque_law
from .values import count, flatten, number

# (Uniform and the other distributions, LAW_FIELDS and law_from_row are imported from here too)
__all__ = ["FORMAT", "LAW_FIELDS", "MAX_RUNS", "Choice", "LogUniform", "Normal", "Sweep", "Uniform", "law_from_row"]

FORMAT = 1
MAX_RUNS = 100_000_000  # beyond this the inputs alone need gigabytes: split the study
NOT_OPTIONS = ("progress",)  # Options fields a sweep does not pass on
TOP_KEYS = ("model", "t_end", "seed", "samples", "trajectories", "chunk_size", "torque", "parameters", "x0",
            "options", "grid", "random")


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
        self.t_end = number(t_end, f"{where}t_end")
        if self.t_end <= 0:
            raise InputError(f"{where}t_end must be > 0 s, got {self.t_end:g}")
        self.seed = count(seed, f"{where}seed", minimum=0)
        self.chunk_size = None if chunk_size is None else count(chunk_size, f"{where}chunk_size")

        # --- the torque law and its fixed values ---
        self.law, fixed_torque = torque_law(torque, where)
        # --- fixed parameters (validated with the model's own checks) ---
        params = dict(parameters or {})
        for k, v in params.items():
            parameter_targets(m, k, f"{where}parameters.{k}")
            number(v, f"{where}parameters.{k}")
        try:
            base_p = m.parameters(**{k: float(v) for k, v in params.items()})
        except InputError as exc:
            raise InputError(f"{where}parameters: {exc}") from None
        self.base_p = base_p
        # --- fixed initial state ---
        self.base_x0 = np.zeros(len(m.state_labels))
        self.base_speed: float | None = None
        for k, v in flatten({"x0": dict(x0 or {})}, where).items():
            self._set_x0(k, number(v, f"{where}{k}"), where)
        self.base_torque = fixed_torque

        # --- axes ---
        self.grid, self.random = read_axes(m, self.law, grid, random, where)
        if not self.grid and not self.random:
            raise InputError(f"{where}the sweep has no axes: give [grid] or [random] axes "
                             f"(`wmrgen simulate` runs one scenario)")
        names = {n for n, _ in self.grid} | {n for n, _ in self.random}
        self._radius = check_axes(m, self.law, names, self.base_x0, self.base_speed, self.base_torque, where)
        if self.random:
            if samples is None:
                raise InputError(f"{where}samples: give the number of random draws (per grid point)")
            self.samples = count(samples, f"{where}samples")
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
    def _set_x0(self, name: str, value: float, where: str):
        label = name.split(".", 1)[1]
        check_axis_name(self.model, self.law, name, f"{where}{name}")
        if label == "speed":
            self.base_speed = value
        else:
            self.base_x0[self.model.state_labels.index(label)] = value

    def _trajectories(self, spec, where) -> np.ndarray:
        n = self.n_runs
        if spec is None or spec is False:
            return np.zeros(0, dtype=np.int64)
        if isinstance(spec, str):
            if spec != "all":
                raise InputError(f"{where}trajectories: a count, a list of run numbers or \"all\", got {spec!r}")
            return np.arange(n, dtype=np.int64)
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            k = count(spec, f"{where}trajectories", minimum=0)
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
            self._draws[name] = draw(self.seed, name, spec, self.n_runs)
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
                for f in law_targets(self.law, name[7:], ""):
                    T[:, fields.index(f)] = v
            else:
                for k in parameter_targets(self.model, name, ""):
                    P[:, k] = v
        if speed is not None and self._radius is not None:  # (check_axes found the radii)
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
