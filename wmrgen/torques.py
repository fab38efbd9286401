"""Wheel-torque laws u(t, x) = (T_r, T_l) for the simulator.

A law is evaluated symbolically (CasADi SX) inside the integrator, so it runs at
C speed and needs no Python callback.  Give one as

* a constant pair ``(T_r, T_l)``,
* ``Sinusoid(amplitude, omega, phase, offset)`` (both wheels or per wheel),
* any Python function ``f(t, x)`` returning two values and built from operations
  CasADi understands (``+ - * /``, ``casadi.sin``, ``casadi.if_else``, ...).  Use
  casadi's functions, not numpy's: numpy ufuncs on CasADi symbols are deprecated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from .errors import InputError
from .validate import scalar


class TorqueLaw:
    """Base class: subclasses define expression(t, x) -> SX of shape (2, 1)."""

    description = "torque law"

    def expression(self, t, x):  # pragma: no cover - interface
        raise NotImplementedError

    def function(self) -> ca.Function:
        """u(t, x) as a CasADi Function (built once)."""
        if getattr(self, "_function", None) is None:
            t, x = ca.SX.sym("t"), ca.SX.sym("x", 13)
            # (object.__setattr__: the dataclass laws are frozen; this is only a cache)
            object.__setattr__(self, "_function",
                               ca.Function("torque", [t, x], [self.expression(t, x)], ["t", "x"], ["u"]))
        return self._function

    def __call__(self, t: float, x) -> np.ndarray:
        """Numeric torques at time t and state x; raises on non-finite values."""
        u = np.array(self.function()(t, np.asarray(x, dtype=float))).ravel()
        if not np.all(np.isfinite(u)):
            raise InputError(f"the torque law ({self.description}) returned non-finite torques {u.tolist()} "
                             f"at t = {t:.9g} s")
        return u

    def key(self):
        """Hashable identity for caching integrators, or None if not cacheable."""
        return None


@dataclass(frozen=True)
class Constant(TorqueLaw):
    T_r: float
    T_l: float

    def __post_init__(self):
        scalar(self.T_r, "torque T_r")
        scalar(self.T_l, "torque T_l")

    @property
    def description(self):
        return f"T_r = {self.T_r:g} N m, T_l = {self.T_l:g} N m"

    def expression(self, t, x):
        return ca.vertcat(self.T_r, self.T_l)

    def key(self):
        return ("constant", float(self.T_r), float(self.T_l))


@dataclass(frozen=True)
class Sinusoid(TorqueLaw):
    """T_i = offset_i + amplitude_i sin(omega t + phase_i) [N m, rad/s, rad]."""

    amplitude: float | tuple = 4.0
    omega: float = 1.0
    phase: float | tuple = 0.0
    offset: float | tuple = 0.0

    def __post_init__(self):
        for name in ("amplitude", "phase", "offset"):
            for k, v in enumerate(self._pair(getattr(self, name))):
                scalar(v, f"sinusoid {name}[{'rl'[k]}]")
        scalar(self.omega, "sinusoid omega")

    @staticmethod
    def _pair(v):
        return tuple(v) if isinstance(v, (tuple, list)) else (v, v)

    @property
    def description(self):
        a, ph, o = self._pair(self.amplitude), self._pair(self.phase), self._pair(self.offset)
        parts = []
        for k, w in enumerate(("R", "L")):
            s = f"{a[k]:g} sin({self.omega:g} t" + (f" + {ph[k]:g}" if ph[k] else "") + ")"
            parts.append(f"T_{w} = " + (f"{o[k]:g} + " if o[k] else "") + s + " N m")
        return ", ".join(parts)

    def expression(self, t, x):
        a, ph, o = self._pair(self.amplitude), self._pair(self.phase), self._pair(self.offset)
        return ca.vertcat(*[o[k] + a[k] * ca.sin(self.omega * t + ph[k]) for k in range(2)])

    def key(self):
        return ("sinusoid", self._pair(self.amplitude), float(self.omega), self._pair(self.phase),
                self._pair(self.offset))


class Expression(TorqueLaw):
    """A user function f(t, x) -> (T_r, T_l) traced once with CasADi symbols."""

    def __init__(self, fn: Callable, description: str | None = None):
        self.fn = fn
        self.description = description or getattr(fn, "__name__", "user torque law")
        self.function()  # trace now, so a bad law fails here and not mid-run

    def expression(self, t, x):
        try:
            out = self.fn(t, x)
            n = out.numel() if isinstance(out, (ca.SX, ca.MX, ca.DM)) else len(out)
            if n != 2:
                raise ValueError(f"returned {n} values")
            return ca.vertcat(*[ca.SX(out[k]) if not isinstance(out[k], ca.SX) else out[k] for k in range(2)])
        except Exception as exc:  # anything a user function can raise on symbols
            raise InputError(f"torque law {self.description!r} must return two torques (T_r, T_l) built from "
                             f"CasADi-compatible operations of (t, x) (casadi.sin, casadi.if_else, ...): "
                             f"{type(exc).__name__}: {exc}") from None

    def key(self):
        return ("expression", id(self.fn))


def as_torque_law(value) -> TorqueLaw:
    """Accepts a TorqueLaw, a pair of numbers, or a callable f(t, x)."""
    if isinstance(value, TorqueLaw):
        return value
    if callable(value):
        return Expression(value)
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str) and len(value) == 2:
        return Constant(float(scalar(value[0], "torque T_r")), float(scalar(value[1], "torque T_l")))
    raise InputError(f"torques must be a pair (T_r, T_l) in N m, a wmrgen.torques law or a function f(t, x); "
                     f"got {value!r}")


def parse_torque(text: str) -> TorqueLaw:
    """Command-line torque law: 'T_r,T_l' (constants) or 'A*sin(w*t)' for both wheels,
    e.g. '4*sin(t)', '3,5', '2.5*sin(0.5*t)'."""
    s = text.replace(" ", "")
    if "," in s:
        try:
            a, b = (float(v) for v in s.split(","))
        except ValueError:
            raise InputError(f"--torques {text!r}: expected 'T_r,T_l' in N m or 'A*sin(w*t)'") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise InputError(f"--torques {text!r}: torques must be finite")
        return Constant(a, b)
    import re
    m = re.fullmatch(r"([-+0-9.eE]+)\*?sin\((?:([-+0-9.eE]+)\*?)?t\)", s)
    if not m:
        raise InputError(f"--torques {text!r}: expected 'T_r,T_l' in N m or 'A*sin(w*t)'")
    try:
        amp, omega = float(m.group(1)), float(m.group(2) or 1.0)
    except ValueError:
        raise InputError(f"--torques {text!r}: could not read the numbers") from None
    return Sinusoid(amp, omega)
