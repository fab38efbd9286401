"""The CVODES route (no compiler needed; any torque law, also state feedback).

CVODES integrates each mode over a scaled time tau in [0, 1] (t = t0 + tau H, with t0
and H run-time parameters), so one integrator per mode and output count serves every
interval.  A chunk of output-grid intervals is one integrator call; the chunks grow
(x4, to ``CvodesSettings.max_chunk`` intervals) while no event happens, since every
call restarts CVODES's step-size history, and they shrink after a chunk that failed.
The work integrals are quadratures outside the error test (in rolling modes the
ground-force power is rounding noise that would otherwise reject steps).  A state inside
an interval (to locate a crossing) is a short integrator call from the interval's start.
Sliding modes take short chunks: CVODES stalls where a slip passes zero (the Coulomb law
switches direction there), and a failed call is retried on half the interval down to
``event_tol``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ..base.errors import SimulationError
from ..model import Model
from ..torques import TorqueLaw
from .loop import Piece
from .ode import rhs_expressions
from .options import Options
from .spec import HybridSpec

SLIDING_CHUNK = 20  # output intervals per call at most in a mode with a sliding wheel


class CvodesRoute:
    def __init__(self, model: Model, spec: HybridSpec, law: TorqueLaw, options: Options, p: ArrayLike):
        self.model, self.spec, self.law, self.o = model, spec, law, options
        self.p = np.asarray(p, float)
        self.nx = len(model.state_labels)
        self._integrators: dict[tuple[int, int, int], ca.Function] = {}
        self._slips = model.function("slip_velocities")
        self.v_stick: float | None = None  # set by the simulator (the thresholds of the run)
        self.calls = 0
        self.failures = 0  # integrator calls that failed (and were retried on a shorter interval)

    def _integrator(self, mode: int, n_out: int, max_steps: int) -> ca.Function:
        key = (mode, n_out, max_steps)
        f = self._integrators.get(key)
        if f is None:
            m = self.model
            npar = len(m.parameter_names)
            tau, x = ca.SX.sym("tau"), ca.SX.sym("x", self.nx)
            pp = ca.SX.sym("pp", npar + 3)
            p, t0, H, t_cap = pp[:npar], pp[npar], pp[npar + 1], pp[npar + 2]
            # the law is read at t <= t_cap (just before the end of the segment): at a jump of the
            # torques, the end of the step must see the torques before it, not after
            t = ca.fmin(t0 + tau * H, t_cap)
            xdot, power = rhs_expressions(m, self.spec.modes[mode], self.law, self.o.gamma, t, x, p)
            opts: dict[str, Any] = {"abstol": self.o.atol, "reltol": self.o.rtol, "max_num_steps": max_steps,
                    "linear_multistep_method": "adams", "nonlinear_solver_iteration": "newton",
                    "quad_err_con": False, "print_stats": False, "show_eval_warnings": False,
                    "disable_internal_warnings": True}
            grid = [k / n_out for k in range(1, n_out + 1)]
            f = ca.integrator(f"cvodes_{self.spec.modes[mode].name}", "cvodes",
                              {"x": x, "p": pp, "t": tau, "ode": H * xdot, "quad": H * power}, 0.0, grid, opts)
            self._integrators[key] = f
        return f

    def integrate(self, mode: int, t0: float, y0: np.ndarray, H: float, n_out: int,
                  max_steps: int = 3000) -> np.ndarray | None:
        """y at t0 + H k / n_out, k = 1..n_out, shape (n_out, nx + 2); None if CVODES fails."""
        self.calls += 1
        try:
            t1 = t0 + H
            r = self._integrator(mode, n_out, max_steps)(x0=y0[:self.nx],
                                                         p=np.r_[self.p, t0, H, t1 - 1e-12 * max(1.0, abs(t1))])
        except RuntimeError:
            self.failures += 1
            return None
        Y = np.vstack([np.array(r["xf"]), np.array(r["qf"]) + np.reshape(y0[self.nx:], (2, 1))]).T
        if not np.all(np.isfinite(Y)):
            self.failures += 1
            return None
        return Y

    def _call(self, mode: int, t: float, y: np.ndarray, H: float, n: int) -> tuple[float, np.ndarray]:
        """integrate, and on failure retry one interval of half the length, down to event_tol."""
        Y = self.integrate(mode, t, y, H, n)
        if Y is not None:
            return H, Y
        H0 = H
        H = H / n
        while H > self.o.event_tol:
            H *= 0.5
            Y = self.integrate(mode, t, y, H, 1, max_steps=400)
            if Y is not None:
                return H, Y
        # a torque law that turns non-finite is the likeliest cause: say so (law() raises)
        for tq in np.linspace(t, t + H0, 201):
            self.law(float(tq), y[:self.nx])
        raise SimulationError(f"CVODES cannot integrate mode {self.spec.modes[mode].name} past t = {t:.9g} s "
                              f"(no crossing reached zero there)")

    def _piece(self, mode: int, ta: float, ya: np.ndarray, tb: float, yb: np.ndarray) -> Piece:
        def at(tq: float) -> np.ndarray:
            if tq >= tb:
                return yb
            if tq <= ta:
                return ya
            _, r = self._call(mode, ta, ya, tq - ta, 1)
            y_at: np.ndarray = r[0]
            return y_at
        return Piece(ta, ya, tb, yb, at)

    def _time_to_land(self, mode: int, t: float, y: np.ndarray) -> float:
        """The time until a decelerating sliding wheel's slip speed is down to v_stick / 2
        (90 % of the linear prediction from its rate now), inf if none decelerates.  CVODES stalls where
        a slip passes zero (the Coulomb force switches direction there); a piece that ends
        there instead lets the slip-speed crossing be seen first."""
        m = self.spec.modes[mode]
        if not m.sliding:
            return np.inf
        x = y[:self.nx]
        u = self.law(t, x)
        xdot = np.array(self.model.function(f"{m.name}_rhs")(x, u, self.p)).ravel()
        delta = 1e-6
        s0 = np.array(self._slips(x, self.p)).ravel()
        s1 = np.array(self._slips(x + delta * xdot, self.p)).ravel()
        rows = {r: k for k, r in enumerate(self.spec.rows)}
        v_stick = self.v_stick
        assert v_stick is not None, "the simulator sets v_stick before a run"
        best = np.inf
        for w, lat in zip(m.sliding, m.lateral):
            idx = [rows[f"lon_{w}"]] + ([rows[lat]] if lat else [])
            a = float(np.linalg.norm(s0[idx]))
            rate = float(s0[idx] @ (s1[idx] - s0[idx])) / (delta * a) if a > 0 else 0.0  # d|s|/dt
            if rate < 0 and a > v_stick:
                best = min(best, 0.9 * (a - 0.5 * v_stick) / -rate)  # 0.9: the rate may grow
        return best

    def pieces(self, mode: int, t: float, y: np.ndarray, t_stop: float) -> Iterator[Piece | list[Piece]]:
        dt, o = self.o.dt_output, self.o
        quiet = 0  # chunks without an event since this mode was entered
        # the longest chunk after a failed one: a chunk that fails costs its max_steps internal steps
        # (a slip ahead that CVODES cannot pass), so it shrinks x4 at each failure and grows x2 after
        # each chunk that succeeds, instead of failing again at every grid interval
        cap = o.cvodes.max_chunk
        while t < t_stop:
            # first to the next grid time (or t_stop), then whole grid intervals in one call
            k = np.floor(t / dt + 1e-9) + 1
            t_grid = k * dt
            if t_grid - t < 1e-9 * dt:
                t_grid += dt
            first = min(t_grid, t_stop)
            land = self._time_to_land(mode, t, y)
            if land < first - t:  # a slip reaches the stick speed before the next grid time
                H, Y = self._call(mode, t, y, max(land, o.event_tol), 1)
                yield self._piece(mode, t, y, t + H, Y[0])
                t, y = t + H, Y[0]
                continue
            t0 = t
            H, Y = self._call(mode, t, y, first - t, 1)
            yield self._piece(mode, t, y, t + H, Y[0])
            t, y = t + H, Y[0]
            n = min(o.cvodes.max_chunk, o.cvodes.chunk * 4 ** min(quiet, 8), cap)
            if self.spec.modes[mode].sliding:
                n = min(n, SLIDING_CHUNK)
            m = min(n, int(np.floor((t_stop - t) / dt + 1e-9)))
            if np.isfinite(land):  # approach a stick in halves: the chunk ends before it
                m = min(m, int(np.floor(0.5 * (land - (first - t0)) / dt)))
            if m >= 1:
                H, Y = self._call(mode, t, y, m * dt, m)
                cap = min(2 * cap, o.cvodes.max_chunk) if len(Y) == m else max(1, m // 4)
                ends = t + H * np.arange(1, len(Y) + 1) / len(Y) if len(Y) == m else [t + H]
                chunk = []  # the chunk's grid intervals, watched together (Loop._points)
                for te, ye in zip(ends, Y):
                    chunk.append(self._piece(mode, t, y, float(te), ye))
                    t, y = float(te), ye
                yield chunk
            quiet += 1
