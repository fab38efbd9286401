"""Wheel-torque laws u(t, x) = (T_r, T_l) [N m] for the simulator.

A law is evaluated symbolically (CasADi SX) inside the integrators, so it runs at
C speed and needs no Python callback.  The laws:

* ``Constant(T_r, T_l)``;
* ``Sinusoid(amplitude, omega, phase, offset)``: offset + amplitude sin(omega t + phase);
* ``Step(time, before, after)``: before until ``time``, after from then on;
* ``Ramp(t_start, t_end, start, end)``: linear from start to end between the two times,
  held outside;
* ``TimeSeries(times, values, interpolation="linear" | "previous")``: a table, e.g.
  from ``TimeSeries.from_csv(path)`` (columns ``t, T_r, T_l``), held outside its range;
* ``PerWheel(right, left)``: the right torque of one law and the left of another;
* ``Expression(f)``: any function ``f(t, x)`` returning two values built from operations
  CasADi understands (``+ - * /``, ``casadi.sin``, ``casadi.if_else``, ...).

Every value given as a number applies to both wheels; a pair ``(right, left)`` gives
one per wheel.  All laws except ``Expression`` depend on time only and have a
``profile()``: per wheel, a piecewise-linear function of t (knots, with repeated
times for jumps) plus a sinusoid.  The compiled simulation routes take laws in that
form.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .base.errors import InputError
from .validate import scalar


@dataclass(frozen=True)
class WheelProfile:
    """T(t) = pwl(t) + amplitude sin(omega t + phase) for one wheel.

    pwl: knots (times[k], values[k]), times non-decreasing; a repeated time is a jump
    (the left value, then the right value); held at values[0] before times[0] and at
    values[-1] after times[-1]."""

    times: tuple[float, ...]
    values: tuple[float, ...]
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def jumps(self) -> list[float]:
        """Times where the torque jumps (the compiled routes end a segment there)."""
        return sorted({t for t, t2 in zip(self.times, self.times[1:]) if t == t2})

    def __call__(self, t: float) -> float:
        return float(_pwl_numeric(self.times, self.values, t) + self.amplitude * math.sin(self.omega * t + self.phase))

    def at(self, t: np.ndarray, left=None) -> np.ndarray:
        """T at many times at once (the same values as calling it at each); where left (a
        boolean mask, or True for all) holds, the limit from the left: at a jump, the value
        before it."""
        t = np.asarray(t, dtype=float)
        kt, kv = np.asarray(self.times, float), np.asarray(self.values, float)
        k = np.searchsorted(kt, t, side="right") - 1  # the last knot at or before t
        if left is not None:  # ... or strictly before t
            k = np.where(np.broadcast_to(left, t.shape), np.searchsorted(kt, t, side="left") - 1, k)
        out = np.where(k < 0, kv[0], kv[-1]).astype(float)
        inside = (k >= 0) & (k < len(kt) - 1)
        ki = k[inside]
        t0, t1 = kt[ki], kt[ki + 1]
        out[inside] = kv[ki] + (kv[ki + 1] - kv[ki]) * (t[inside] - t0) / (t1 - t0)
        if self.amplitude != 0.0:
            out = out + self.amplitude * np.sin(self.omega * t + self.phase)
        return out


def sample_torques(profile, t: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """The inputs at a run's samples (one column per wheel profile).  The sample just before a
    reset (the next sample at the same time, in another mode) takes the value from the left, so
    that a switch a torque jump causes shows the old mode with the old torque (the mode it
    leaves held up to the jump, not after it); every other sample, the value at its time (a
    grid sample on the jump after the switch included)."""
    t = np.asarray(t, dtype=float)
    modes = np.asarray(modes)
    before = np.zeros(len(t), bool)
    before[:-1] = (t[:-1] == t[1:]) & (modes[:-1] != modes[1:])
    return np.stack([w.at(t, left=before) for w in profile], axis=1)


def _pwl_numeric(times: Sequence[float], values: Sequence[float], t: float) -> float:
    if t < times[0]:
        return float(values[0])
    for k in range(len(times) - 1):
        t0, t1 = times[k], times[k + 1]
        if t0 <= t < t1:
            return float(values[k] + (values[k + 1] - values[k]) * (t - t0) / (t1 - t0))
    return float(values[-1])


def _pwl_expression(times: Sequence[float], values: Sequence[float], t):
    """The piecewise-linear function of the knots as an SX expression of t."""
    expr = ca.SX(float(values[-1]))
    for k in reversed(range(len(times) - 1)):
        t0, t1 = times[k], times[k + 1]
        if t1 == t0:
            continue  # a jump: the segment has no length
        seg = values[k] + (values[k + 1] - values[k]) * (t - t0) / (t1 - t0)
        expr = ca.if_else(t < t1, seg, expr)
    return ca.if_else(t < times[0], float(values[0]), expr)


def _pair(value, name: str) -> tuple[float, float]:
    """A number for both wheels, or a (right, left) pair; checked finite."""
    if isinstance(value, (tuple, list, np.ndarray)):
        if len(value) != 2:
            raise InputError(f"{name} must be a number or a pair (right, left), got {len(value)} values")
        return (scalar(value[0], f"{name}[right]"), scalar(value[1], f"{name}[left]"))
    v = scalar(value, name)
    return (v, v)


TRACE_STATES = 64  # the state size a user law is first traced on (every shipped model's state is shorter)


class TorqueLaw:
    """Base class: subclasses define expression(t, x) -> SX of shape (2, 1)."""

    description = "torque law"

    def expression(self, t: ca.SX, x: ca.SX) -> ca.SX:  # pragma: no cover - interface
        """The torques (T_r, T_l) [N m] as a CasADi SX column (2, 1) of the time t [s] and the
        state x (SX symbols)."""
        # the idiom of an abstract method: a subclass that does not define it is a programming error
        raise NotImplementedError(f"{type(self).__name__}.expression: a TorqueLaw defines expression(t, x)")

    def profile(self) -> tuple[WheelProfile, WheelProfile] | None:
        """(right, left) as piecewise-linear + sinusoid profiles, or None if the law is
        not of that form (then only the CasADi routes can evaluate it)."""
        return None

    def function(self, nx: int = 13) -> ca.Function:
        """u(t, x) as a CasADi Function for states of nx entries (the paper model's 13 by
        default; built once per size)."""
        cache = getattr(self, "_functions", None)
        if cache is None:
            cache = {}
            # (object.__setattr__: the dataclass laws are frozen; this is only a cache)
            object.__setattr__(self, "_functions", cache)
        if nx not in cache:
            t, x = ca.SX.sym("t"), ca.SX.sym("x", nx)
            cache[nx] = ca.Function("torque", [t, x], [self.expression(t, x)], ["t", "x"], ["u"])
        return cache[nx]

    def __call__(self, t: float, x) -> np.ndarray:
        """Numeric torques at time t and state x; raises on non-finite values."""
        x = np.asarray(x, dtype=float)
        u = np.array(self.function(x.size)(t, x)).ravel()
        if not np.all(np.isfinite(u)):
            raise InputError(f"the torque law ({self.description}) returned non-finite torques {u.tolist()} "
                             f"at t = {t:.9g} s")
        return u

    def key(self):
        """Hashable identity for caching integrators, or None if not cacheable."""
        return None


class _ProfileLaw(TorqueLaw):
    """A law given by its profile: the expression and the key follow from it."""

    def expression(self, t, x):
        prof = self.profile()
        assert prof is not None
        return ca.vertcat(*[_pwl_expression(w.times, w.values, t) + w.amplitude * ca.sin(w.omega * t + w.phase)
                            for w in prof])

    def key(self):
        return ("profile", self.profile())


@dataclass(frozen=True)
class Constant(_ProfileLaw):
    """Constant torques T_r, T_l [N m] (right, left)."""

    T_r: float
    T_l: float

    def __post_init__(self):
        scalar(self.T_r, "torque T_r")
        scalar(self.T_l, "torque T_l")

    @property
    def description(self):
        return f"T_r = {self.T_r:g} N m, T_l = {self.T_l:g} N m"

    def profile(self):
        return (WheelProfile((0.0,), (float(self.T_r),)), WheelProfile((0.0,), (float(self.T_l),)))


@dataclass(frozen=True)
class Sinusoid(_ProfileLaw):
    """T_i = offset_i + amplitude_i sin(omega t + phase_i) [N m, rad/s, rad].

    amplitude [N m], phase [rad], offset [N m]: a number for both wheels or a (right, left)
    pair; omega [rad/s]: the angular frequency, shared."""

    amplitude: float | tuple = 4.0
    omega: float = 1.0
    phase: float | tuple = 0.0
    offset: float | tuple = 0.0

    def __post_init__(self):
        for name in ("amplitude", "phase", "offset"):
            _pair(getattr(self, name), f"sinusoid {name}")
        scalar(self.omega, "sinusoid omega")

    @staticmethod
    def _pair(v):
        return tuple(v) if isinstance(v, (tuple, list)) else (v, v)

    @property
    def description(self):
        a, ph, o = self._pair(self.amplitude), self._pair(self.phase), self._pair(self.offset)
        if a[0] == a[1] and ph[0] == ph[1] and o[0] == o[1]:
            return "T_r = T_l = " + _sin_text(a[0], self.omega, ph[0], o[0])
        return ", ".join(f"T_{w} = " + _sin_text(a[k], self.omega, ph[k], o[k]) for k, w in enumerate("rl"))

    def profile(self):
        a, ph, o = self._pair(self.amplitude), self._pair(self.phase), self._pair(self.offset)
        return tuple(WheelProfile((0.0,), (float(o[k]),), float(a[k]), float(self.omega), float(ph[k]))
                     for k in range(2))


def _sin_text(a, w, ph, o) -> str:
    s = f"{a:g} sin({w:g} t" + (f" + {ph:g}" if ph else "") + ")"
    return (f"{o:g} + " if o else "") + s + " N m"


@dataclass(frozen=True)
class Step(_ProfileLaw):
    """``before`` until ``time`` [s], ``after`` from then on [N m] (numbers or pairs)."""

    time: float
    before: float | tuple
    after: float | tuple

    def __post_init__(self):
        scalar(self.time, "step time")
        _pair(self.before, "step before")
        _pair(self.after, "step after")

    @property
    def description(self):
        b, a = _pair(self.before, "before"), _pair(self.after, "after")
        return f"step at t = {self.time:g} s from {_pair_text(b)} to {_pair_text(a)}"

    def profile(self):
        b, a = _pair(self.before, "before"), _pair(self.after, "after")
        t = float(self.time)
        return tuple(WheelProfile((t, t), (b[k], a[k])) for k in range(2))


@dataclass(frozen=True)
class Ramp(_ProfileLaw):
    """Linear from ``start`` at ``t_start`` to ``end`` at ``t_end`` [s, N m], held outside."""

    t_start: float
    t_end: float
    start: float | tuple
    end: float | tuple

    def __post_init__(self):
        t0, t1 = scalar(self.t_start, "ramp t_start"), scalar(self.t_end, "ramp t_end")
        if not t1 > t0:
            raise InputError(f"ramp t_end ({t1:g} s) must be after t_start ({t0:g} s)")
        _pair(self.start, "ramp start")
        _pair(self.end, "ramp end")

    @property
    def description(self):
        s, e = _pair(self.start, "start"), _pair(self.end, "end")
        return f"ramp from {_pair_text(s)} at {self.t_start:g} s to {_pair_text(e)} at {self.t_end:g} s"

    def profile(self):
        s, e = _pair(self.start, "start"), _pair(self.end, "end")
        return tuple(WheelProfile((float(self.t_start), float(self.t_end)), (s[k], e[k])) for k in range(2))


def _pair_text(v: tuple[float, float]) -> str:
    return f"{v[0]:g} N m" if v[0] == v[1] else f"({v[0]:g}, {v[1]:g}) N m"


class TimeSeries(_ProfileLaw):
    """Torques from a table: times (N,), values (N, 2) [s, N m].

    interpolation "linear" joins the samples by straight lines; "previous" holds each
    sample until the next (a zero-order hold, as a controller's output).  Outside the
    table the first and last values are held.  description: the law's description in a
    run's Results (default: the table's size and span)."""

    def __init__(self, times, values, interpolation: str = "linear", description: str | None = None):
        t = np.asarray(times, dtype=float).ravel()
        v = np.asarray(values, dtype=float)
        if v.ndim != 2 or v.shape != (len(t), 2):
            raise InputError(f"time series: {len(t)} times need a ({len(t)}, 2) table of torques, got shape {v.shape}")
        if len(t) < 1:
            raise InputError("time series: the table is empty")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            bad = int(np.argmax(~(np.isfinite(t) & np.all(np.isfinite(v), axis=1))))
            raise InputError(f"time series: row {bad} (t = {t[bad]!r}) is not finite")
        if np.any(np.diff(t) <= 0):
            bad = int(np.argmax(np.diff(t) <= 0)) + 1
            raise InputError(f"time series: times must increase strictly; row {bad} has t = {t[bad]:g} s after "
                             f"{t[bad - 1]:g} s")
        if interpolation not in ("linear", "previous"):
            raise InputError(f"time series: interpolation must be 'linear' or 'previous', got {interpolation!r}")
        self.times, self.values, self.interpolation = t, v, interpolation
        self.description = description or (f"time series of {len(t)} samples on [{t[0]:g}, {t[-1]:g}] s "
                                           f"({interpolation})")
        self.function()

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "linear") -> TimeSeries:
        """Read the CSV file at path with a header row naming the columns t [s], T_r, T_l [N m]
        (any order; other columns are ignored); interpolation as in TimeSeries."""
        path = Path(path)
        try:
            with path.open(newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise InputError(f"{path}: cannot read the torque table ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise InputError(f"{path}: not a text (CSV) file") from None
        if not rows:
            raise InputError(f"{path}: empty file; expected a header row 't, T_r, T_l' and samples")
        header = [h.strip() for h in rows[0]]
        missing = [c for c in ("t", "T_r", "T_l") if c not in header]
        if missing:
            raise InputError(f"{path}: line 1: the header must name the columns t, T_r, T_l; missing "
                             f"{', '.join(missing)} (found {', '.join(header) or 'nothing'})")
        cols = [header.index(c) for c in ("t", "T_r", "T_l")]
        data = []
        for line, row in enumerate(rows[1:], start=2):
            if not any(cell.strip() for cell in row):
                continue
            try:
                data.append([float(row[c]) for c in cols])
            except (ValueError, IndexError):
                raise InputError(f"{path}: line {line}: expected numbers in columns t, T_r, T_l, got {row}") from None
        if not data:
            raise InputError(f"{path}: no samples after the header")
        arr = np.array(data)
        try:
            return cls(arr[:, 0], arr[:, 1:], interpolation, description=f"torques from {path.name} "
                       f"({len(arr)} samples, {interpolation})")
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from None

    def profile(self):
        t, v = self.times, self.values
        if self.interpolation == "linear":
            return tuple(WheelProfile(tuple(t.tolist()), tuple(v[:, k].tolist())) for k in range(2))
        times, vals = [float(t[0])], [[float(v[0, 0]), float(v[0, 1])]]
        for k in range(1, len(t)):
            times += [float(t[k]), float(t[k])]
            vals += [[float(v[k - 1, 0]), float(v[k - 1, 1])], [float(v[k, 0]), float(v[k, 1])]]
        return tuple(WheelProfile(tuple(times), tuple(row[k] for row in vals)) for k in range(2))


class PerWheel(_ProfileLaw):
    """The right torque of law ``right`` and the left torque of law ``left``."""

    def __init__(self, right: TorqueLaw, left: TorqueLaw):
        self.right, self.left = as_torque_law(right), as_torque_law(left)
        if self.right.profile() is None or self.left.profile() is None:
            raise InputError("PerWheel combines time laws (Constant, Sinusoid, Step, Ramp, TimeSeries); "
                             "write a state-dependent law as one Expression")
        self.description = f"right: {self.right.description}; left: {self.left.description}"

    def profile(self):
        r, l = self.right.profile(), self.left.profile()
        assert r is not None and l is not None
        return (r[0], l[1])


class Expression(TorqueLaw):
    """A user function fn(t, x) -> (T_r, T_l) [N m] traced once with CasADi symbols (a state
    feedback: it runs on the CVODES route); description: the law's description in a run's
    Results (default: the function's name)."""

    def __init__(self, fn: Callable, description: str | None = None):
        self.fn = fn
        self.description = description or str(getattr(fn, "__name__", "user torque law"))
        # trace now, so a bad law fails here and not mid-run; on a state longer than any model's
        # (a run traces it again on its model's own state size)
        self.function(TRACE_STATES)

    def expression(self, t, x):
        try:
            out = self.fn(t, x)
            n = out.numel() if isinstance(out, (ca.SX, ca.MX, ca.DM)) else len(out)
            if n != 2:
                raise ValueError(f"returned {n} values")  # InputError, just below
            return ca.vertcat(*[ca.SX(out[k]) if not isinstance(out[k], ca.SX) else out[k] for k in range(2)])
        except Exception as exc:  # anything a user function can raise on symbols
            raise InputError(f"torque law {self.description!r} must return two torques (T_r, T_l) built from "
                             f"CasADi-compatible operations of (t, x) (casadi.sin, casadi.if_else, ...): "
                             f"{type(exc).__name__}: {exc}") from None

    def key(self):
        return ("expression", id(self.fn))


def as_torque_law(value: Any) -> TorqueLaw:
    """Accepts a TorqueLaw, a pair of numbers, or a callable f(t, x)."""
    if isinstance(value, TorqueLaw):
        return value
    if callable(value):
        return Expression(value)
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str) and len(value) == 2:
        return Constant(float(scalar(value[0], "torque T_r")), float(scalar(value[1], "torque T_l")))
    raise InputError(f"torques must be a pair (T_r, T_l) in N m, a wmrgen.torques law or a function f(t, x); "
                     f"got {value!r}")


# --- the command line's torque language ---------------------------------------------------

TORQUE_SYNTAX = ("a number (N m); sin(A, w[, phase[, offset]]); step(t, before, after); "
                 "ramp(t0, t1, from, to); csv:FILE (columns t, T_r, T_l; csv-previous:FILE holds each sample); "
                 "or, for both wheels at once, 'T_r,T_l' and 'A*sin(w*t)'")

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_CALL = re.compile(r"(sin|step|ramp)\((.*)\)")


def _numbers(text: str, what: str, counts: tuple[int, ...]) -> list[float]:
    parts = [p.strip() for p in text.split(",")] if text.strip() else []
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{what}: expected numbers, got {text!r}") from None
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        want = " or ".join(str(c) for c in counts)
        raise InputError(f"{what}: expected {want} finite numbers, got {text!r}")
    return values


def parse_torque(text: str, option: str = "--torques") -> TorqueLaw:
    """A torque law from the command line (TORQUE_SYNTAX).  With ``option`` naming a
    single wheel ('--torque-r'), the law applies to both wheels and the caller takes
    the wheel it wants (PerWheel)."""
    s = text.strip()
    what = f"{option} {text!r}"
    if not s:
        raise InputError(f"{option}: empty torque law; give {TORQUE_SYNTAX}")
    if s.startswith(("csv:", "csv-previous:")):
        kind, _, name = s.partition(":")
        return TimeSeries.from_csv(name, "previous" if kind == "csv-previous" else "linear")
    if re.fullmatch(_NUMBER, s):
        v = _numbers(s, what, (1,))[0]
        return Constant(v, v)
    if re.fullmatch(rf"{_NUMBER}\s*,\s*{_NUMBER}", s):
        a, b = _numbers(s, what, (2,))
        return Constant(a, b)
    compact = s.replace(" ", "")
    m = re.fullmatch(rf"({_NUMBER})\*?sin\((?:({_NUMBER})\*?)?t\)", compact)
    if m:
        return Sinusoid(float(m.group(1)), float(m.group(2) or 1.0))
    m = _CALL.fullmatch(compact)
    if m:
        name, args = m.group(1), m.group(2)
        if name == "sin":
            sin_args = _numbers(args, what, (2, 3, 4)) + [0.0, 0.0]
            return Sinusoid(sin_args[0], sin_args[1], sin_args[2], sin_args[3])
        if name == "step":
            t0, before, after = _numbers(args, what, (3,))
            return Step(t0, before, after)
        t0, t1, start, end = _numbers(args, what, (4,))
        return Ramp(t0, t1, start, end)
    raise InputError(f"{what}: not a torque law; give {TORQUE_SYNTAX}")

def describe(law: TorqueLaw, labels=("T_r", "T_l"), units=("N m", "N m")) -> str:
    """The law's one-line description in the model's own input names and unit: the laws
    describe themselves as wheel torques T_r, T_l [N m]; a model driven by motors takes
    voltages V_<wheel> [V] (the manifest's input labels and units)."""
    text = law.description
    labels, units = tuple(labels), tuple(units)
    if len(labels) == 2:
        text = re.sub(r"\bT_r\b", "\x00", text)
        text = re.sub(r"\bT_l\b", labels[1], text).replace("\x00", labels[0])
    if units and len(set(units)) == 1 and units[0] != "N m":
        text = re.sub(r"\bN m\b", units[0], text)
    return text
