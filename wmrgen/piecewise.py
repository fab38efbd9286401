"""Piecewise-constant wheel torques: replaying a discretized control plan.

Optimal-control solutions on a grid t_0 < t_1 < ... < t_N hold the torques
constant on each interval.  ``PiecewiseConstant`` turns such a plan into a
torque law the hybrid simulator evaluates symbolically (``casadi.pw_const``),
like any other law in ``wmrgen.torques``:

    law = PiecewiseConstant(times, U)        # times: N + 1 values, U: (N, 2) or (2, N)
    res = Simulator("paper").run(torques=law, t_end=times[-1] + 0.5)
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .base.errors import InputError
from .torques import TorqueLaw


class PiecewiseConstant(TorqueLaw):
    """T(t) = values[k] for times[k] <= t < times[k + 1]  [s, N m].

    times [s]: the N + 1 grid points, strictly increasing.

    values [N m]: N torque pairs (T_r, T_l), as an (N, 2) array; a (2, N) array (the
    layout of an Opti control matrix) is accepted too, except for N = 2, where the array
    is read as (N, 2).

    before: the torques for t < times[0]: "first" (hold values[0], default) or a pair.

    after: the torques for t >= times[-1]: a pair (default (0, 0): the plan has ended) or
    "last" (hold values[-1]).

    description: the law's description in a run's Results (default: the grid's size and
    span).
    """

    def __init__(self, times, values, after=(0.0, 0.0), before="first", description: str | None = None):
        t = np.asarray(times, dtype=float).ravel()
        v = np.asarray(values, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise InputError(f"piecewise-constant torques need at least two grid times, got {len(t)}")
        n = len(t) - 1
        if v.ndim == 2 and v.shape == (2, n) and v.shape != (n, 2):
            v = v.T
        if v.shape != (n, 2):
            raise InputError(f"piecewise-constant torques: {len(t)} grid times need {n} torque pairs "
                             f"as an ({n}, 2) array, got shape {v.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise InputError("piecewise-constant torques: grid times and torques must be finite")
        if np.any(np.diff(t) <= 0):
            raise InputError("piecewise-constant torques: grid times must be strictly increasing")
        self.times, self.values = t, v
        self.after = v[-1].copy() if (isinstance(after, str) and after == "last") else self._pair(after, "after")
        self.before = v[0].copy() if (isinstance(before, str) and before == "first") else self._pair(before, "before")
        self.description = description or (f"piecewise-constant torques, {n} intervals on "
                                           f"[{t[0]:g}, {t[-1]:g}] s")
        self.function()  # build now, so a bad plan fails here and not mid-run

    @staticmethod
    def _pair(value, name):
        try:
            pair = np.asarray(value, dtype=float).ravel()
        except (TypeError, ValueError):
            raise InputError(f"piecewise-constant torques: {name} must be a pair (T_r, T_l) or a keyword, "
                             f"got {value!r}") from None
        if pair.shape != (2,) or not np.all(np.isfinite(pair)):
            raise InputError(f"piecewise-constant torques: {name} must be a finite pair (T_r, T_l), got {value!r}")
        return pair

    def expression(self, t, x):
        breaks = ca.DM(self.times)
        rows = []
        for k in range(2):
            levels = ca.DM(np.r_[self.before[k], self.values[:, k], self.after[k]])
            rows.append(ca.pw_const(t, breaks, levels))
        return ca.vertcat(*rows)

    def profile(self):
        """As a piecewise-linear profile with a jump at every grid time (so the compiled
        core runs it, ending an integration step at each jump)."""
        from .torques import WheelProfile
        out = []
        for k in range(2):
            levels = [self.before[k], *self.values[:, k], self.after[k]]
            times, vals = [], []
            for j, tj in enumerate(self.times):
                times += [float(tj), float(tj)]
                vals += [float(levels[j]), float(levels[j + 1])]
            out.append(WheelProfile(tuple(times), tuple(vals)))
        return tuple(out)

    def key(self):
        return ("piecewise_constant", tuple(self.times.tolist()), tuple(map(tuple, self.values.tolist())),
                tuple(self.before.tolist()), tuple(self.after.tolist()))
