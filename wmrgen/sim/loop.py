"""The event loop of the Python routes (CVODES, scipy): the C core's protocol, in Python.

A route supplies *pieces* of the trajectory in the current mode (a piece is an
integrator step or an output-grid interval, with a way to evaluate the state inside
it); this loop watches the crossings on them, locates the first one that reaches zero,
and asks the generated ``select`` what happens there (events.py).  The protocol is
that of derive/backends/c/templates/run.c.in:

* the crossings are checked at each piece's end and at the output-grid samples inside
  it, with the chord test of a slip passing zero (``passage_values``);
* a crossing is located by the Illinois method to ``event_tol``;
* a jump of the torque law ends the integration there and the crossings are checked
  with the new torques at once;
* a slip-speed crossing whose select kept the mode (a wheel below v_stick that cannot roll
  yet) lingers: select is asked again at each piece's end until the wheel rolls or its
  slip is back above v_stick.
"""

from __future__ import annotations

import functools
import math
import sys
import time as _time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from ..base.errors import SimulationError
from .events import Hybrid, Maps, is_load, passage_values
from .spec import SLIP_SPEED, HybridSpec

OK, SWITCHED, TIPPED, NO_MODE, SWITCH_LIMIT = "ok", "switched", "tipped", "no_mode", "switch_limit"
# the compiled core's statuses (by name: the manifest's table) that end a run normally, as the
# outcome of a run; any other status is a failure (a NO_MODE one is raised as such)
CORE_OUTCOME = {"OK": "completed", "SWITCHED": "completed", "TIPPED": TIPPED, "SWITCH_LIMIT": SWITCH_LIMIT}


def tip_message(spec: HybridSpec, mode: int, crossing: int, t: float) -> str:
    """What a tip says (the load crossing `crossing` of mode `mode` vanished at t), on every
    route and in a sweep's summary: one wording."""
    crs = spec.modes[mode].crossings if 0 <= mode < len(spec.modes) else ()
    cr = crs[crossing] if 0 <= crossing < len(crs) else None
    where = f"the normal load {cr.label} of contact {cr.contact}" if cr else "a normal load"
    return (f"{where} reached zero at t = {t:.9g} s: the robot tips and the planar model is no "
            f"longer valid; results up to there are returned")


def no_mode_message(t: float, previous: str | None, slips: ArrayLike | None = None) -> str:
    """What an inconsistent state says (select found no mode, and none even without the
    load conditions: no mode holds its rows at rest or fits its friction) -- not a tip."""
    at = "with the initial state at t = 0" if previous is None else f"at t = {t:.9g} s (from {previous})"
    extra = f" (slip velocities {np.asarray(slips).tolist()})" if slips is not None else ""
    return (f"no contact mode is consistent {at}{extra}: no mode holds its rolling rows at rest within its "
            f"friction limits (not a tip: the loads are not what fails)")


def core_failure_message(status: str, t: float, mode: str, h_fail: float, fail_index: int,
                         labels: tuple[str, ...], max_steps: int) -> str:
    """What a failed integration of the compiled core says, per cause (the statuses
    MAX_STEPS, STEP_UNDERFLOW, NOT_FINITE; labels: the state's, then the two work integrals)."""
    where = f"the compiled core stopped at t = {t:.9g} s in mode {mode}"
    if status == "MAX_STEPS":
        return (f"{where}: more than max_steps = {max_steps} steps (accepted and rejected; the last step tried "
                f"{h_fail:.3g} s); raise Options(max_steps=...), or look for a stretch the integrator crawls through")
    if status == "STEP_UNDERFLOW":
        return (f"{where}: the step size underflowed (the error test failed down to h = {h_fail:.3g} s): rtol/atol "
                f"beyond double precision, or a jump of the right-hand side that no guard reports")
    if status == "NOT_FINITE":
        what = labels[fail_index] if 0 <= fail_index < len(labels) else "an entry"
        return (f"{where}: the state or its rate became non-finite ({what} first) at every step size down to "
                f"h = {h_fail:.3g} s: inputs or parameters outside the model's range")
    if status == "RECORD_FULL":
        return (f"{where}: its record was full (grid samples, and one sample per event: millions of events "
                f"that keep the mode, a chattering guard); a coarser Options(dt_output=...) leaves more room")
    return f"{where}: status {status}"


@dataclass
class Piece:
    """A stretch [t0, t1] of the trajectory in one mode; at(t) is the state y (x and the
    two work integrals) at t in [t0, t1]."""

    t0: float
    y0: np.ndarray
    t1: float
    y1: np.ndarray
    at: Callable[[float], np.ndarray]


# a point the protocol checks: (t, y, on the output grid, smallest armed value, its index, crossing values)
Point = tuple[float, np.ndarray, bool, float, int, np.ndarray]


@dataclass
class Raw:
    """What a route returns: samples, switches and how the run ended."""

    t: list[float] = field(default_factory=list)
    y: list[np.ndarray] = field(default_factory=list)
    mode: list[int] = field(default_factory=list)
    switches: list[tuple[float, int, int, int, float]] = field(default_factory=list)  # (t, from, to,
    # crossing index, energy jump)
    status: str = OK
    crossing: int = -1  # the crossing of the last event (the tip's load guard)
    stats: dict[str, Any] = field(default_factory=dict)
    unprojected: list[int] = field(default_factory=list)  # samples not projected (a mode it tips entering)

    def sample(self, t: float, y: np.ndarray, mode: int) -> None:
        """Record one sample: its time, state and mode."""
        self.t.append(t)
        self.y.append(y)
        self.mode.append(mode)


class Loop:
    """One run of a Python route.  pieces(mode, t, y, t_stop) yields the pieces of the
    integration in a mode from (t, y) towards t_stop; u(t, x) is the torque law."""

    def __init__(self, hy: Hybrid, p: ArrayLike, h: Sequence[float], u: Callable[[float, np.ndarray], np.ndarray],
                 pieces: Callable[[int, float, np.ndarray, float], Iterator[Piece | list[Piece]]],
                 jumps: list[float], dt_output: float, event_tol: float, max_switches: int, progress: bool = False,
                 u_function: ca.Function | None = None):
        self.hy, self.spec = hy, hy.spec
        self.p, self.h = np.asarray(p, float), list(h)
        self.u, self.pieces, self.jumps = u, pieces, sorted(jumps)
        self.u_function = u_function  # u(t, x) as a CasADi function (evaluated at many points at once), or None
        self._u_maps: Maps = {}
        self._h = np.asarray(h, float)
        self.dt, self.tol, self.max_switches, self.progress = dt_output, event_tol, max_switches, progress
        self.nx = len(hy.model.state_labels)
        self.evaluations = 0

    # ---- the protocol at one point --------------------------------------------------
    def _watch(self, mode: int, t: float, y: np.ndarray, armed: np.ndarray,
               s0: np.ndarray | None) -> tuple[float, int, np.ndarray, np.ndarray]:
        """(smallest armed crossing value incl. the slip passage from s0, its index,
        crossing values, wheel forces)."""
        name = self.spec.modes[mode].name
        x = y[:self.nx]
        c, f = self.hy.crossings(name, x, self.u(t, x), self.p, self.h)
        self.evaluations += 1
        pv = None if s0 is None else passage_values(self.spec, name, s0, self.hy.slips(x, self.p), self.h)
        v, k = self.hy.first_crossing(c, armed, self.h, pv)
        return v, k, c, f

    def _points(self, mode: int, batch: list[Piece], armed: np.ndarray,
                k_grid: int) -> tuple[list[np.ndarray | None], list[list[Point]]]:
        """The points the protocol checks on a batch of consecutive pieces (per piece: the
        output-grid samples inside it, then its end), with the crossing values and the
        smallest armed one at each, evaluated together (Hybrid.many: a few mapped calls,
        not several calls per point).  The crossings armed at a point are those armed at
        the batch's start and those > 0 at an earlier piece's end, as the point-by-point
        protocol has them (an event ends the batch).  Per piece: its slips at the start
        (None outside sliding) and its points as (t, y, on the grid, value, index, crossing
        values)."""
        name, hy, nx = self.spec.modes[mode].name, self.hy, self.nx
        where: list[tuple[int, float, bool, np.ndarray]] = []
        k = k_grid
        for j, piece in enumerate(batch):
            tol = 1e-12 * max(1.0, abs(piece.t1))
            while k * self.dt < piece.t1 - tol:
                where.append((j, k * self.dt, True, piece.at(k * self.dt)))
                k += 1
            where.append((j, piece.t1, False, piece.y1))
            if abs(piece.t1 - k * self.dt) <= tol:
                k += 1
        n = len(where)
        self.evaluations += n
        X = np.array([y[:nx] for _, _, _, y in where], float).T
        T = np.array([[tp for _, tp, _, _ in where]])
        if self.u_function is not None:
            U = hy.many(self.u_function, T, X, maps=self._u_maps)[0]
        else:
            U = np.array([self.u(tp, X[:, i]) for i, tp in enumerate(T[0])]).T
        C, _ = hy.many(hy.crossing[name], X, U, self.p, self._h)
        nc = C.shape[0]
        A = np.empty((nc, n), bool)
        a = np.array(armed, bool)
        for i, (_, _, on_grid, _) in enumerate(where):
            A[:, i] = a
            if not on_grid:  # a piece's end: what is > 0 there is armed from the next piece on
                a = a | (C[:, i] > 0)
        s0s: list[np.ndarray | None] = [None] * len(batch)
        P = np.full((nc, n), 1e30)
        if self.spec.modes[mode].sliding:
            S0 = hy.many(hy.slip, np.array([pc.y0[:nx] for pc in batch], float).T, self.p)[0]
            S = hy.many(hy.slip, X, self.p)[0]
            s0s = [S0[:, j].copy() for j in range(len(batch))]
            for i, (j, _, _, _) in enumerate(where):
                P[:, i] = passage_values(self.spec, name, S0[:, j], S[:, i], self.h)
        pad = hy.maxc - nc
        V, K = hy.many(hy.first, np.vstack([C, np.full((pad, n), 1e30)]), np.vstack([A, np.zeros((pad, n))]),
                       np.vstack([P, np.full((pad, n), 1e30)]), self._h)
        per: list[list[Point]] = [[] for _ in batch]
        for i, (j, tp, on_grid, y) in enumerate(where):
            per[j].append((tp, y, on_grid, float(V[0, i]), int(K[0, i]), C[:, i]))
        return s0s, per

    def _first_value(self, c: np.ndarray, armed: np.ndarray) -> float:
        return self.hy.first_crossing(c, armed, self.h)[0]

    def _locate(self, mode: int, piece: Piece, armed: np.ndarray, s0: np.ndarray | None, lo: float, fa: float,
                hi: float, fb: float, k: int) -> tuple[float, np.ndarray, int]:
        """Illinois on [lo, hi] with value(lo) > 0 >= value(hi): the end of the final bracket,
        the state there and the crossing."""
        y_ev = piece.at(hi)
        side = 0
        for _ in range(200):
            if hi - lo <= self.tol:
                break
            if fa > 0 > fb and math.isfinite(fb):
                tm = (lo * fb - hi * fa) / (fb - fa)
                tm = min(max(tm, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
            else:
                tm = 0.5 * (lo + hi)
            ym = piece.at(tm)
            fm, km, _, _ = self._watch(mode, tm, ym, armed, s0)
            if fm <= 0 and km >= 0:
                hi, fb, k, y_ev = tm, fm, km, ym
                if side == -1:
                    fa *= 0.5
                side = -1
            else:
                lo, fa = tm, fm
                if side == 1:
                    fb *= 0.5
                side = 1
        return hi, y_ev, k

    def _event(self, st: dict[str, Any], t: float, y: np.ndarray, k: int, raw: Raw) -> str:
        """An armed crossing k of st["mode"] reached zero at (t, y): tip, switch or carry on."""
        mode = st["mode"]
        name = self.spec.modes[mode].name
        raw.crossing = k
        if is_load(self.spec, name, k):
            return TIPPED
        x = y[:self.nx]
        u = self.u(t, x)
        _, force = self.hy.crossings(name, x, u, self.p, self.h)
        m_new, x_new, (tip_mode, tip_k) = self.hy.choose(x, u, self.p, self.h, force, mode)
        if m_new < 0 and tip_mode >= 0 and tip_k >= 0:  # the mode it would take has a load <= 0: it tips here
            raw.crossing = tip_k
            if tip_mode != mode:  # the sample there, in that mode (as the C core records it: unprojected)
                raw.unprojected.append(len(raw.t))
                raw.sample(t, np.array(y, float), tip_mode)
            return TIPPED
        if not (0 <= m_new < len(self.spec.modes)) or not np.all(np.isfinite(x_new)):
            return NO_MODE
        if m_new == mode:
            # re-armed once the crossing is > 0 again; a sliding wheel whose slip fell below
            # v_stick but cannot roll yet lingers: select is asked again after every piece while
            # its slip stays below, so it rolls once rolling fits (the C core's poll)
            st["armed"][k] = False
            st["linger"][k] = self.spec.modes[mode].crossings[k].role == SLIP_SPEED
            return OK
        if self.max_switches > 0 and len(raw.switches) >= self.max_switches:
            return SWITCH_LIMIT
        jump = self.hy.kinetic(x_new, self.p) - self.hy.kinetic(x, self.p)
        raw.switches.append((t, mode, m_new, k, jump))
        self.enter(st, m_new, t, np.r_[x_new, y[self.nx:]])
        return SWITCHED

    def enter(self, st: dict[str, Any], mode: int, t: float, y: np.ndarray) -> None:
        """Enter a mode at (t, y): its crossings are armed where > 0."""
        name = self.spec.modes[mode].name
        c, _ = self.hy.crossings(name, y[:self.nx], self.u(t, y[:self.nx]), self.p, self.h)
        st.update(mode=mode, y=np.array(y, float), armed=c > 0, linger=np.zeros(len(c), bool))

    # ---- the run --------------------------------------------------------------------
    def run(self, mode: int, y0: np.ndarray, t_end: float) -> Raw:
        raw = Raw()
        st: dict[str, Any] = {}
        self.enter(st, mode, 0.0, y0)
        t = 0.0
        raw.sample(t, st["y"].copy(), st["mode"])
        k_grid = 1
        started = last = _time.perf_counter()
        while t < t_end and raw.status == OK:
            jump = next((j for j in self.jumps if j > t), math.inf)
            t_stop = min(t_end, jump)
            mode = st["mode"]
            v_start: float | Callable[[], float]  # a value, or a function that gives it when needed
            v_start, _, _, _ = self._watch(mode, t, st["y"], st["armed"], None)
            event = polled = None
            for item in self.pieces(mode, t, st["y"], t_stop):
                batch = item if isinstance(item, list) else [item]  # a route may give several pieces at once
                s0s, points = self._points(mode, batch, st["armed"], k_grid)
                for piece, s0, at in zip(batch, s0s, points):
                    # (s0: the slip passage is watched only where a wheel slides)
                    t_check = piece.t0
                    v_check: float | Callable[[], float] = v_start
                    for tp, yp, on_grid, v, k, _ in at:
                        if v <= 0 and k >= 0:
                            if callable(v_check):
                                v_check = v_check()
                            if not v_check > 0:  # already at zero at the start: the event is there
                                event = (t_check, piece.at(t_check), k)
                            else:
                                event = (*self._locate(mode, piece, st["armed"], s0, t_check, v_check, tp, v, k),)
                            break
                        if on_grid:
                            raw.sample(tp, yp.copy(), mode)
                            k_grid += 1
                            t_check, v_check = tp, v
                    if event is not None:
                        break
                    t, st["y"] = piece.t1, piece.y1.copy()
                    c = at[-1][5]  # the crossing values at the piece's end
                    st["armed"] |= c > 0
                    st["linger"] &= ~(c > 0)  # back above v_stick: armed again
                    # the smallest armed value at the piece's end, which the next piece starts from:
                    # needed only where an event follows at once (evaluated then)
                    v_start = functools.partial(self._first_value, c, st["armed"].copy())
                    if abs(t - k_grid * self.dt) <= 1e-12 * max(1.0, abs(t)) or t >= t_end:
                        raw.sample(t, st["y"].copy(), mode)
                        if abs(t - k_grid * self.dt) <= 1e-12 * max(1.0, abs(t)):
                            k_grid += 1
                    if st["linger"].any() and t < t_stop:
                        # a wheel below v_stick that could not roll: select again here
                        y_before = st["y"].copy()
                        r = self._event(st, t, y_before, int(np.argmax(st["linger"])), raw)
                        if r != OK:
                            polled = (y_before, r)
                            break
                    if self.progress and _time.perf_counter() - last > 0.5:
                        last = _time.perf_counter()
                        print(f"\r  t = {t:8.3f} / {t_end:g} s, mode {self.spec.modes[mode].name:8s}, "
                              f"{len(raw.switches)} switches", end="", file=sys.stderr, flush=True)
                if event is not None or polled is not None:
                    break
            if polled is not None:
                y_before, r = polled
                if r == SWITCHED:
                    raw.sample(t, y_before, mode)
                    raw.sample(t, st["y"].copy(), st["mode"])
                else:
                    st["y"] = y_before
                    raw.status = r
                continue
            if event is not None:
                t_ev, y_ev, k = event
                raw.sample(t_ev, y_ev.copy(), mode)
                r = self._event(st, t_ev, y_ev, k, raw)
                t = t_ev
                if r == SWITCHED:
                    raw.sample(t, st["y"].copy(), st["mode"])
                elif r == OK:
                    st["y"] = y_ev.copy()
                else:
                    st["y"] = y_ev.copy()
                    raw.status = r
                continue
            if t < t_end and t == jump:
                # a jump of the torques: the crossings with the new torques, at once
                v, k, _, _ = self._watch(mode, t, st["y"], st["armed"], None)
                if v <= 0 and k >= 0:
                    y_before = st["y"].copy()
                    r = self._event(st, t, y_before, k, raw)
                    if r == SWITCHED:
                        raw.sample(t, y_before, mode)
                        raw.sample(t, st["y"].copy(), st["mode"])
                    elif r != OK:
                        raw.status = r
            elif t < t_end and not (t > raw.t[-1] or t == raw.t[-1]):
                raise SimulationError(f"the integration stopped at t = {t:.9g} s before t_end = {t_end:g} s")
        if self.progress:
            print(f"\r  t = {t:8.3f} / {t_end:g} s done in {_time.perf_counter() - started:.2f} s, "
                  f"{len(raw.switches)} switches" + " " * 10, file=sys.stderr)
        if raw.t[-1] < t:
            raw.sample(t, st["y"].copy(), st["mode"])
        raw.stats["crossing_evaluations"] = self.evaluations
        raw.stats["final_state"] = np.array(st["y"][:self.nx], float)  # the integrator's own, unprojected
        self.hy.project_samples(raw.y, raw.mode, self.p, skip=raw.unprojected)
        return raw
