"""Hybrid slip / no-slip simulation driven by the generated functions.

Modes (the contact rows a mode holds at zero slip velocity):
  noslip  both wheels roll:           rows right-longitudinal, left-longitudinal, lateral
  slip_r  right wheel slides:         rows left-longitudinal, lateral
  slip_l  left wheel slides:          rows right-longitudinal, lateral
  slip    both wheels slide (eq. 18): no rows

Switching, as the paper describes it (Sec. III), made per wheel:
  * a rolling contact starts to slide when the friction it needs exceeds mu N
    (its friction margin crosses zero);
  * a sliding wheel sticks when its slip speed vanishes (falls below v_stick) *and*
    the constraint forces of the stick mode at that state lie inside the friction
    limit; otherwise it keeps sliding (the slip reverses).
Every switching instant is located by root finding on the switching functions
(Illinois method on integrator restarts, to `event_tol` seconds).  On entering a
mode the velocities are reset in the mass metric (generated `velocity_reset`):
rolling rows are projected to zero slip (never increases kinetic energy); a
contact that starts to slide gets a seed slip velocity `v_seed` along the friction
force it would need to stick, so the Coulomb direction is defined.

Two integration routes share this logic: "cvodes" (CasADi's CVODES over an output
grid, guards sampled on the grid and then refined) and "scipy" (solve_ivp with
terminal events on the same guards), so switching times can be cross-checked.  A
third, "c", runs each segment in compiled C (wmrgen.cbackend: DOP853 with dense
output, samples and event location in C) for the Constant and Sinusoid torque laws;
segments with any other law take the CVODES route.
"""

from __future__ import annotations

import math
import sys
import time as _time
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import InputError, SimulationError, SwitchLimitWarning, TippingWarning
from .model import Model
from .results import SAMPLE_FIELDS, Results, Switch
from .torques import TorqueLaw, as_torque_law
from .validate import scalar, vector

ROW_NAMES = ("right longitudinal", "left longitudinal", "lateral")
WHEEL_ROW = {"r": 0, "l": 1}
LATERAL = 2


@dataclass(frozen=True)
class Options:
    rtol: float = 1e-8
    atol: float = 1e-12
    dt_output: float = 0.01      # output grid [s]; guards are sampled on it, then refined
    chunk: int = 100             # output points of the first integrator call after a switch (cvodes route)
    max_chunk: int = 1000        # ... growing to this many while no switching function crosses zero
    jit: bool = False            # compile the integrator's functions with the system C compiler
    event_tol: float = 1e-10     # width of the bracket left by event location [s]
    v_stick: float = 1e-6        # slip speed below which a sliding wheel may stick [m/s]
    v_seed: float = 1e-5         # seed slip speed of a contact that starts to slide [m/s]
    max_switches: int = 200      # more switches than this stops the run with a warning
    stabilization: float = 50.0  # rate [1/s] pulling integration drift back onto the rolling constraints
    integrator: str = "cvodes"   # "cvodes", "scipy" or "c" (compiled DOP853 segments, wmrgen.cbackend)
    scipy_method: str = "DOP853"
    progress: bool = False

    def checked(self) -> "Options":
        for name in ("rtol", "atol", "dt_output", "event_tol", "v_stick", "v_seed"):
            scalar(getattr(self, name), f"option {name}", minimum=0, exclusive=True)
        scalar(self.stabilization, "option stabilization", minimum=0)
        for name in ("chunk", "max_chunk"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise InputError(f"option {name} must be a positive integer, got {getattr(self, name)!r}")
        if not (isinstance(self.max_switches, int) and self.max_switches >= 0):
            raise InputError(f"option max_switches must be a non-negative integer, got {self.max_switches!r}")
        if self.integrator not in ("cvodes", "scipy", "c"):
            raise InputError(f"option integrator must be 'cvodes', 'scipy' or 'c', got {self.integrator!r}")
        if self.v_seed <= self.v_stick:
            raise InputError(f"option v_seed ({self.v_seed}) must exceed v_stick ({self.v_stick})")
        return self


# --------------------------------------------------------------------------------------
# Per-mode structure read from the manifest and the guard labels
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModeInfo:
    name: str
    stuck_rows: tuple       # contact rows held at zero slip
    sliding: tuple          # sliding wheels
    lateral_slides: bool
    guard_labels: tuple
    exit_guards: tuple      # indices of guards whose zero crossing ends the mode
    tip_guards: tuple       # indices of the normal-load guards


def mode_infos(model: Model) -> dict[str, ModeInfo]:
    infos = {}
    for name, spec in model.manifest["modes"].items():
        rows = tuple(sorted(spec["held_rows"]))
        labels = tuple(model.labels(f"{name}_outputs", "guard"))
        # The paper's whole-vehicle test (margin_vehicle) is reported, not used to switch:
        # the per-wheel margins are necessary and sufficient for a stick mode to hold.
        exits = tuple(k for k, l in enumerate(labels) if (l.startswith("margin_") and l != "margin_vehicle")
                      or l.startswith("speed_"))
        tips = tuple(k for k, l in enumerate(labels) if l.startswith("N_"))
        infos[name] = ModeInfo(name, rows, tuple(spec["sliding"]), bool(spec["lateral_slides"]), labels, exits, tips)
    return infos


# --------------------------------------------------------------------------------------
# Simulator
# --------------------------------------------------------------------------------------
class Simulator:
    """Hybrid simulation of one model.  Integrators are built once per mode and
    torque law and reused across runs (parameters are run-time inputs)."""

    def __init__(self, model: Model | str = "paper", options: Options | None = None):
        self.model = model if isinstance(model, Model) else Model(model)
        self.options = (options or Options()).checked()
        self.modes = mode_infos(self.model)
        self.np = len(self.model.parameter_names)
        self._cache: dict = {}
        self._method_options = {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "newton"}
        self._reset = self.model.function("velocity_reset")
        self._slip = self.model.function("slip_velocities")
        self._energy = self.model.function("energy")

    # ---- symbolic building blocks ----------------------------------------------------
    def _symbolic(self, mode: str, law: TorqueLaw):
        """(t, x13, p) -> u, xdot, guard, and the sample outputs, as SX."""
        t, x, p = ca.SX.sym("t"), ca.SX.sym("x", 13), ca.SX.sym("p", self.np)
        u = law.expression(t, x)
        xdot = self._xdot(mode, x, u, p)
        outs = self.model.function(f"{mode}_outputs").call({"x": x, "u": u, "p": p})
        return t, x, p, u, xdot, outs

    def _xdot(self, mode, x, u, p):
        """The mode's ODE plus a drift correction gamma (P(x) - x), where P is the
        mass-metric projection onto the mode's rolling constraints: zero on the
        constraint manifold (exact solutions are unchanged), it makes integration
        errors in the slip velocities of rolling rows decay at the rate gamma."""
        xdot = self.model.function(f"{mode}_rhs")(x, u, p)
        rows = self.modes[mode].stuck_rows
        gamma = self.options.stabilization
        if rows and gamma > 0:
            select = [1.0 if k in rows else 0.0 for k in range(3)]
            x_proj = self._reset(x, ca.DM(select), ca.DM.zeros(3), p)[0]
            xdot = xdot + gamma * (x_proj - x)
        return xdot

    def _sample_function(self, mode: str, law: TorqueLaw) -> ca.Function:
        key = ("sample", mode, law.key())
        if key[-1] is None or key not in self._cache:
            t, x, p, u, xdot, o = self._symbolic(mode, law)
            xs = ca.SX.sym("xs", 15)  # state + the two work quadratures
            sub = lambda e: ca.substitute(e, x, xs[:13])
            f = ca.Function(f"sample_{mode}", [t, xs, p],
                            [sub(u), sub(o["slip_velocity"]), sub(o["normal_load"]), sub(o["traction"]),
                             sub(o["contact_force"]), sub(o["friction"]), sub(o["power"]), sub(o["guard"]),
                             self._energy(xs[:13], p), sub(xdot)],
                            ["t", "x", "p"], ["u", "slip_velocity", "normal_load", "traction", "contact_force",
                                              "friction", "power", "guard", "kinetic_energy", "xdot"])
            if key[-1] is None:
                return f
            self._cache[key] = f
        return self._cache[key]

    def _integrator(self, mode: str, law: TorqueLaw, n_out: int, max_steps: int = 3000):
        """CVODES over a scaled time tau in [0, 1]: t = t0 + tau H, parameters (p, t0, H),
        outputs at tau = k / n_out.  The work of the torques and of the ground forces are
        quadratures outside the error test: in rolling modes the ground-force power is
        rounding noise (force x ~1e-10 m/s drift) that would otherwise reject most steps."""
        key = ("cvodes", mode, law.key(), n_out, max_steps)
        if key[2] is not None and key in self._cache:
            return self._cache[key]
        tau, x = ca.SX.sym("tau"), ca.SX.sym("x", 13)
        pp = ca.SX.sym("pp", self.np + 2)
        p, t0, H = pp[:self.np], pp[self.np], pp[self.np + 1]
        t = t0 + tau * H
        u = law.expression(t, x)
        xdot = self._xdot(mode, x, u, p)
        power = self.model.function(f"{mode}_power")(x, u, p)
        grid = [k / n_out for k in range(1, n_out + 1)]
        opts = {"abstol": self.options.atol, "reltol": self.options.rtol, "max_num_steps": max_steps,
                **self._method_options, "quad_err_con": False,
                "print_stats": False, "show_eval_warnings": False, "disable_internal_warnings": True}
        if self.options.jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
        intg = ca.integrator(f"I_{mode}", "cvodes", {"x": x, "p": pp, "t": tau, "ode": H * xdot, "quad": H * power},
                             0.0, grid, opts)
        if key[2] is not None:
            self._cache[key] = intg
        return intg

    # ---- state checks and resets -----------------------------------------------------
    def slip_of(self, x13, p) -> np.ndarray:
        return np.array(self._slip(x13, p)).ravel()

    def reset(self, x13, select, target, p) -> np.ndarray:
        r = self._reset(x13, np.asarray(select, float), np.asarray(target, float), p)
        return np.array(r[0]).ravel()

    def _wheel_speed(self, s, wheel, lateral_slides):
        k = WHEEL_ROW[wheel]
        return math.hypot(s[k], s[LATERAL]) if lateral_slides else abs(s[k])

    _PROBE = ("guard", "xdot", "power", "traction")

    def _outputs(self, mode, law, t, xs, p):
        """guard, xdot, power and traction at one (t, xs): one call, one conversion."""
        key = ("probe", mode, law.key())
        f = self._cache.get(key) if key[2] is not None else None
        if f is None:
            g = self._sample_function(mode, law)
            t_, x_, p_ = ca.SX.sym("t"), ca.SX.sym("x", 15), ca.SX.sym("p", self.np)
            o = g.call({"t": t_, "x": x_, "p": p_})
            f = ca.Function("probe", [t_, x_, p_], [ca.vertcat(*[o[k] for k in self._PROBE])])
            sizes = [o[k].numel() for k in self._PROBE]
            f = (f, np.cumsum([0] + sizes))
            if key[2] is not None:
                self._cache[key] = f
        fn, edges = f
        v = np.array(fn(t, xs, p)).ravel()
        return {k: v[edges[i]:edges[i + 1]] for i, k in enumerate(self._PROBE)}

    def _candidate(self, mode: str, from_mode: str, law, t, xs, p, look_ahead=True):
        """Try to enter `mode` at (t, xs).  Returns (xs_new, min_margin) or None."""
        o = self.options
        info = self.modes[mode]
        x13 = xs[:13]
        s = self.slip_of(x13, p)
        # The rows this mode holds must already be (nearly) at rest (a seeded slip counts).
        if any(abs(s[k]) > 3 * o.v_seed for k in info.stuck_rows):
            return None
        select, target = np.zeros(3), np.zeros(3)
        for k in info.stuck_rows:
            select[k] = 1.0
        # Wheels that slide in this mode but are (nearly) at rest get a seed slip along
        # the friction force they would need to stick (from the mode that holds them).
        new = [w for w in info.sliding if self._wheel_speed(s, w, info.lateral_slides) < 2 * o.v_seed]
        if new:
            held = set(info.stuck_rows) | {WHEEL_ROW[w] for w in new} | ({LATERAL} if info.lateral_slides else set())
            parent = next((m for m, i in self.modes.items() if set(i.stuck_rows) == held), None)
            if parent is None:
                parent = "noslip"
            x_held = self.reset(x13, [1.0 if k in held else 0.0 for k in range(3)], np.zeros(3), p)
            tr = self._outputs(parent, law, t, np.r_[x_held, xs[13:]], p)["traction"]
            force = {"r": (tr[0], tr[1]), "l": (tr[2], tr[3])}
            lat_total = tr[1] + tr[3]
            for w in new:
                flo, fla = force[w]
                if info.lateral_slides:
                    norm = math.hypot(flo, lat_total) or 1.0
                    target[WHEEL_ROW[w]] = o.v_seed * flo / norm  # F_Lo = +mu N delta_dot / |w|
                    target[LATERAL] = -o.v_seed * lat_total / norm  # F_La = -mu N zeta_dot / |w|
                    select[LATERAL] = 1.0
                else:
                    target[WHEEL_ROW[w]] = o.v_seed * (1.0 if flo >= 0 else -1.0)
                select[WHEEL_ROW[w]] = 1.0
        x_new = self.reset(x13, select, target, p) if select.any() else x13.copy()
        xs_new = np.r_[x_new, xs[13:]]
        out = self._outputs(mode, law, t, xs_new, p)
        g = out["guard"]
        labels = info.guard_labels
        # (min(exits) breaks ties between modes holding as many contacts; it mixes margins [N]
        # and slip speeds [m/s], so a seeded speed usually decides -- kept as the C stepper has it)
        exits = [g[k] for k in info.exit_guards]
        # Margins are forces [N] and speeds are in m/s: the speed guards are offset by v_stick.
        values = [g[k] - (o.v_stick if labels[k].startswith("speed_") else 0.0) for k in info.exit_guards]
        if any(v < 0 for v in values):
            return None
        if not look_ahead:
            return xs_new, (min(exits) if exits else math.inf)
        # Look ahead: a guard at (or very near) zero must not be heading out of the mode.
        h = 1e-6
        ahead = self._outputs(mode, law, t + h, xs_new + h * np.r_[out["xdot"], out["power"]], p)["guard"]
        for k, v in zip(info.exit_guards, values):
            scale = 2 * o.v_seed if labels[k].startswith("speed_") else 1e-6 * max(1.0, abs(g[k]))
            if v < scale and ahead[k] < g[k]:
                return None
        return xs_new, (min(exits) if exits else math.inf)

    def select_mode(self, from_mode: str, law, t, xs, p):
        """The mode to continue in at a switching point: the one holding the most
        contacts whose stick is consistent (constraint forces inside the friction limit)."""
        order = sorted(self.modes, key=lambda m: -len(self.modes[m].stuck_rows))
        best = None
        for m in order:
            if best is not None and len(self.modes[m].stuck_rows) < len(self.modes[best[0]].stuck_rows):
                break  # a mode holding more contacts is consistent
            c = self._candidate(m, from_mode, law, t, xs, p)
            if c is not None and (best is None or c[1] > best[2]):  # ties: the larger friction margin
                best = (m, *c)
        if best is None:
            # Degenerate instants (two wheels reaching their limits together, as in straight
            # motion) can leave every candidate with a guard heading out: take the candidate
            # whose guards are all still non-negative and let the next event decide.
            for m in order:
                c = self._candidate(m, from_mode, law, t, xs, p, look_ahead=False)
                if c is not None:
                    best = (m, *c)
                    break
        if best is None:
            raise SimulationError(f"no consistent contact mode at t = {t:.9g} s (from {from_mode}); "
                                  f"slip velocities {self.slip_of(xs[:13], p).tolist()}")
        return best[0], best[1]

    # ---- running ---------------------------------------------------------------------
    def run(self, x0=None, torques=(0.0, 0.0), t_end: float = 10.0, p=None, mode: str | None = None,
            description: str = "", **param_overrides) -> Results:
        """Simulate from x0 (default: at rest at the origin) for t_end seconds.

        mode: the initial mode; default: chosen from x0 like any switch (at rest this
        is no-slip whenever the friction limit allows it)."""
        t_end = scalar(t_end, "t_end", minimum=0, exclusive=True)
        law = as_torque_law(torques)
        if p is None:
            p = self.model.parameters(**param_overrides)
        else:
            if param_overrides:
                p = self.model.parameters(p, **param_overrides)
            p = self.model.check_parameters(p)
        x0 = np.zeros(13) if x0 is None else vector(x0, "x0", self.model.state_labels).copy()
        law(0.0, x0)  # fails early on a law that is non-finite at the start
        if mode is not None and mode not in self.modes:
            raise InputError(f"unknown mode {mode!r}; modes: {', '.join(self.modes)}")
        o = self.options
        xs = np.r_[x0, 0.0, 0.0]
        if mode is None:
            mode, xs = self.select_mode("start", law, 0.0, xs, p)
        else:
            c = self._candidate(mode, "start", law, 0.0, xs, p)
            if c is None:
                raise InputError(f"initial mode {mode!r} is not consistent with x0 (its slip velocities or "
                                 f"friction limits); omit mode to choose it automatically")
            xs = c[0]
        rec = _Recorder(self, law, p)
        rec.add(mode, 0.0, xs)
        t, switches, status, message = 0.0, [], "completed", ""
        started, last_report = _time.perf_counter(), 0.0
        while t < t_end * (1 - 1e-14):
            seg = {"cvodes": self._segment_cvodes, "scipy": self._segment_scipy, "c": self._segment_c}[o.integrator]
            t_new, xs_new, event = seg(mode, law, t, xs, t_end, p, rec)
            t, xs = t_new, xs_new
            if o.progress and _time.perf_counter() - last_report > 0.5:
                last_report = _time.perf_counter()
                print(f"\r  t = {t:8.3f} / {t_end:g} s, mode {mode:6s}, {len(switches)} switches", end="",
                      file=sys.stderr, flush=True)
            kind, label = event
            if kind == "none":
                continue
            if kind == "tip":
                status = "tipped"
                message = (f"the {label[-1] == 'r' and 'right' or 'left'} wheel's normal load reached zero at "
                           f"t = {t:.9g} s: the robot tips and the planar model is no longer valid; "
                           f"results up to there are returned")
                warnings.warn(message, TippingWarning, stacklevel=2)
                break
            if len(switches) >= o.max_switches:
                status = "switch_limit"
                message = (f"more than max_switches = {o.max_switches} switches by t = {t:.9g} s "
                           f"(chattering between {switches[-1].from_mode} and {switches[-1].to_mode}?); "
                           f"run stopped, results up to there are returned")
                warnings.warn(message, SwitchLimitWarning, stacklevel=2)
                break
            new_mode, xs_next = self.select_mode(mode, law, t, xs, p)
            e0 = float(self._energy(xs[:13], p))
            e1 = float(self._energy(xs_next[:13], p))
            switches.append(Switch(t, mode, new_mode, label, e1 - e0))
            rec.add(new_mode, t, xs_next)
            mode, xs = new_mode, xs_next
        if o.progress:
            print(f"\r  t = {t:8.3f} / {t_end:g} s done in {_time.perf_counter() - started:.2f} s, "
                  f"{len(switches)} switches" + " " * 10, file=sys.stderr)
        return rec.results(switches, status, message, self.model.parameter_dict(p),
                           description or law.description)

    # ---- one segment, CVODES route ---------------------------------------------------
    def _guard_values(self, mode, g):
        info, o = self.modes[mode], self.options
        labels = info.guard_labels
        vals = [(g[k] - (o.v_stick if labels[k].startswith("speed_") else 0.0), labels[k]) for k in info.exit_guards]
        vals += [(g[k], labels[k]) for k in info.tip_guards]
        return vals

    def _first_crossing(self, mode, guards: np.ndarray):
        """Index of the first sample where an exit or tip guard is below zero."""
        info, o = self.modes[mode], self.options
        idx = list(info.exit_guards) + list(info.tip_guards)
        offset = np.array([o.v_stick if info.guard_labels[k].startswith("speed_") else 0.0 for k in idx])
        vals = guards[:, idx] - offset
        bad = np.nonzero(np.any(vals < 0, axis=1))[0]
        return int(bad[0]) if len(bad) else None

    def _integrate(self, mode, law, t0, xs0, H, n_out, p, max_steps=3000):
        """States (x, W_torque, W_friction) at the n_out output times, shape (15, n_out)."""
        intg = self._integrator(mode, law, n_out, max_steps)
        try:
            r = intg(x0=xs0[:13], p=np.r_[p, t0, H])
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed in mode {mode} on [{t0:.9g}, {t0 + H:.9g}] s: "
                                  f"{str(exc).strip().splitlines()[-1]}") from None
        X = np.vstack([np.array(r["xf"]), np.array(r["qf"]) + np.reshape(xs0[13:], (2, 1))])
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"non-finite state in mode {mode} on [{t0:.9g}, {t0 + H:.9g}] s")
        return X

    def _segment_cvodes(self, mode, law, t, xs, t_end, p, rec, n_chunk=None):
        o = self.options
        # Chunks grow (x4) while nothing happens, up to max_chunk points: every CVODES call
        # restarts its step-size history, so long quiet stretches want few calls.
        n = n_chunk or min(o.max_chunk, o.chunk * 4 ** min(rec.quiet_chunks, 8))
        if self.modes[mode].sliding:
            n = min(n, 20)  # CVODES stalls where a slip passes zero: keep failed calls short
        H = min(n * o.dt_output, t_end - t, self._time_to_stick(mode, law, t, xs, p))
        n_out = max(1, min(n, int(round(H / o.dt_output))))
        try:
            X = self._integrate(mode, law, t, xs, H, n_out, p)  # (15, n_out)
        except SimulationError:
            # CVODES gives up where a sliding contact passes zero slip (the Coulomb law
            # switches direction there); that happens only after the slip-speed guard
            # has crossed.  Shorter chunks bring the crossing onto the output grid.
            if n_out > 1:
                return self._segment_cvodes(mode, law, t, xs, t_end, p, rec, max(1, n_out // 8))
            X = None
        if X is None:
            # a torque law that turns non-finite is the likeliest cause: say so
            probe = np.linspace(t, t + H, 201)
            self._check_torques(law, probe, np.array([np.array(law.function()(tt, xs[:13])).ravel()
                                                      for tt in probe]))
            t_ev, x_ev, label, kind = self._locate(mode, law, t, xs, t + H, p)
            rec.add(mode, t_ev, x_ev)
            return t_ev, x_ev, (kind, label)
        times = t + H * np.arange(1, n_out + 1) / n_out
        values = rec.evaluate(mode, times, X)
        guards, u = rec.split(mode, values)
        self._check_torques(law, times, u)
        k = self._first_crossing(mode, guards)
        if k is None:
            rec.extend(mode, times, X, values)
            rec.quiet_chunks += 1
            return times[-1], X[:, -1], ("none", "")
        rec.quiet_chunks = 0
        # keep the samples before the crossing, then locate it in (t_a, t_b]
        rec.extend(mode, times[:k], X[:, :k], values[:, :k])
        t_a, x_a = (t, xs) if k == 0 else (times[k - 1], X[:, k - 1])
        t_ev, x_ev, label, kind = self._locate(mode, law, t_a, x_a, times[k], p)
        rec.add(mode, t_ev, x_ev)
        return t_ev, x_ev, (kind, label)

    @staticmethod
    def _check_torques(law, times, u):
        bad = ~np.all(np.isfinite(u), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(f"the torque law ({law.description}) returned non-finite torques "
                             f"{u[k].tolist()} at t = {times[k]:.9g} s")

    def _time_to_stick(self, mode, law, t, xs, p):
        """Half the linear estimate of the time until a decelerating slip speed reaches
        v_stick.  Chunks end before it, so CVODES never meets the Coulomb law's switch of
        direction at zero slip (past the guard) where it stalls; the estimate shrinks
        geometrically as the crossing nears, and grid sampling then catches it."""
        info, o = self.modes[mode], self.options
        speeds = [k for k in info.exit_guards if info.guard_labels[k].startswith("speed_")]
        if not speeds:
            return math.inf
        out = self._outputs(mode, law, t, xs, p)
        h = 1e-6
        ahead = self._outputs(mode, law, t + h, xs + h * np.r_[out["xdot"], out["power"]], p)["guard"]
        best = math.inf
        for k in speeds:
            rate = (ahead[k] - out["guard"][k]) / h
            if rate < 0:
                best = min(best, 0.5 * max(out["guard"][k] - o.v_stick, 0.0) / -rate)
        return max(best, 10 * o.event_tol)

    def _phi(self, mode, law, t_a, x_a, t, p):
        """min over exit/tip guards at time t, integrating from (t_a, x_a); None for the
        state if the integrator cannot reach t (treated as past the crossing)."""
        if t > t_a:
            try:
                # (short refinement intervals need few steps: fail fast past a zero slip)
                x = self._integrate(mode, law, t_a, x_a, t - t_a, 1, p, max_steps=400)[:, 0]
            except SimulationError:
                return -math.inf, None, "integrator failure"
        else:
            x = x_a
        g = self._outputs(mode, law, t, x, p)["guard"]
        v, label = min(self._guard_values(mode, g), key=lambda z: z[0])
        return v, x, label

    def _locate(self, mode, law, t_a, x_a, t_b, p):
        """Illinois (modified regula falsi) on the smallest guard; returns the state just
        past the crossing (guard <= 0)."""
        o = self.options
        fa = self._phi(mode, law, t_a, x_a, t_a, p)[0]
        fb, xb, label = self._phi(mode, law, t_a, x_a, t_b, p)
        lo, hi, side = t_a, t_b, 0
        for _ in range(300):
            if hi - lo <= o.event_tol and xb is not None:
                break
            if hi - lo <= 1e-3 * o.event_tol:
                break
            if fa > 0 and fb < 0 and math.isfinite(fb):
                tm = (lo * fb - hi * fa) / (fb - fa)
                tm = min(max(tm, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
            else:
                tm = 0.5 * (lo + hi)
            fm, xm, lm = self._phi(mode, law, t_a, x_a, tm, p)
            if fm <= 0:
                hi, fb, xb, label = tm, fm, xm, lm
                if side == -1:
                    fa *= 0.5
                side = -1
            else:
                lo, fa = tm, fm
                if side == 1:
                    fb *= 0.5
                side = 1
        if xb is None:
            raise SimulationError(f"CVODES cannot integrate mode {mode} past t = {lo:.9g} s although no "
                                  f"switching function has crossed zero")
        g = self._outputs(mode, law, hi, xb, p)["guard"]
        info = self.modes[mode]
        tipped = [info.guard_labels[k] for k in info.tip_guards if g[k] <= 0]
        if tipped:
            return hi, xb, tipped[0], "tip"
        return hi, xb, label, "switch"

    # ---- one segment, scipy route ----------------------------------------------------
    def _segment_scipy(self, mode, law, t, xs, t_end, p, rec):
        from scipy.integrate import solve_ivp  # optional dependency of this route only

        o = self.options
        f = self._sample_function(mode, law)
        xdot_f = f  # outputs 'xdot' and 'power' and 'guard'
        info = self.modes[mode]
        idx = list(info.exit_guards) + list(info.tip_guards)
        offset = [o.v_stick if info.guard_labels[k].startswith("speed_") else 0.0 for k in idx]

        def rhs(tt, y):
            r = xdot_f.call({"t": tt, "x": y, "p": p})
            return np.r_[np.array(r["xdot"]).ravel(), np.array(r["power"]).ravel()]

        def make_event(j):
            def ev(tt, y):
                g = np.array(xdot_f.call({"t": tt, "x": y, "p": p})["guard"]).ravel()
                return g[idx[j]] - offset[j]
            ev.terminal, ev.direction = True, -1
            return ev

        events = [make_event(j) for j in range(len(idx))]
        n_left = max(1, int(math.ceil((t_end - t) / o.dt_output - 1e-9)))
        t_eval = np.minimum(t + o.dt_output * np.arange(1, n_left + 1), t_end)
        sol = solve_ivp(rhs, (t, t_end), xs, method=o.scipy_method, rtol=o.rtol, atol=o.atol,
                        events=events, dense_output=True, max_step=o.dt_output)
        if sol.status < 0:
            raise SimulationError(f"solve_ivp failed in mode {mode} from t = {t:.9g} s: {sol.message}")
        t_stop = sol.t[-1]
        keep = t_eval[t_eval < t_stop - 1e-12] if sol.status == 1 else t_eval
        if len(keep):
            rec.extend(mode, keep, sol.sol(keep))
        if sol.status == 1:
            j = next(j for j, te in enumerate(sol.t_events) if len(te))
            label = info.guard_labels[idx[j]]
            x_ev = sol.y_events[j][0]
            rec.add(mode, t_stop, x_ev)
            kind = "tip" if idx[j] in info.tip_guards else "switch"
            return t_stop, x_ev, (kind, label)
        return t_stop, sol.y[:, -1], ("none", "")

    # ---- one segment, compiled route (wmrgen.cbackend) -------------------------------
    def _segment_c(self, mode, law, t, xs, t_end, p, rec):
        """The whole segment in C: DOP853 with dense output on the scipy route's output
        grid, the recorded outputs at the samples, and the first guard crossing located
        on the dense output (Illinois, to event_tol).  Torque laws other than Constant
        and Sinusoid have no C form: those segments take the CVODES route."""
        from . import cbackend  # builds the library on first use (needs a C compiler)

        o = self.options
        c_law = _c_torque_law(law)
        if c_law is None:
            return self._segment_cvodes(mode, law, t, xs, t_end, p, rec)
        if ("c", "backend") not in self._cache:
            self._cache[("c", "backend")] = cbackend.load(self.model)
        key = ("c", mode)
        if key not in self._cache:
            m = self.modes[mode]
            idx = list(m.exit_guards) + list(m.tip_guards)
            self._cache[key] = (
                np.array([1.0 if k in m.stuck_rows else 0.0 for k in range(3)]),
                np.array(idx, dtype=np.intc),
                np.array([o.v_stick if m.guard_labels[k].startswith("speed_") else 0.0 for k in idx]),
                np.array([1 if k in m.tip_guards else 0 for k in idx], dtype=np.intc), idx)
        backend = self._cache[("c", "backend")]
        select, checks, offsets, tips, idx = self._cache[key]
        n_left = max(1, int(math.ceil((t_end - t) / o.dt_output - 1e-9)))
        grid = np.minimum(t + o.dt_output * np.arange(1, n_left + 1), t_end)
        status, seg = backend.segment(mode, np.ascontiguousarray(p, dtype=float), c_law, select, checks, offsets,
                                      tips, t, xs, grid, o.rtol, o.atol, o.stabilization, o.event_tol)
        rec.extend(mode, seg.t.tolist(), seg.X, seg.values)  # (a list: the recorder keeps Python floats)
        if status < 0:
            raise SimulationError(f"the C integrator failed in mode {mode} after t = "
                                  f"{seg.t[-1] if len(seg.t) else t:.9g} s: "
                                  f"{cbackend.STATUS.get(status, status)}")
        if seg.kind == "none":
            return seg.t_end, seg.x_end, ("none", "")
        rec.extend(mode, [seg.t_end], seg.x_end.reshape(-1, 1), seg.v_end.reshape(-1, 1))
        return seg.t_end, seg.x_end, (seg.kind, self.modes[mode].guard_labels[idx[seg.guard]])


def _c_torque_law(law):
    """(offset_r, offset_l, amplitude_r, amplitude_l, omega, phase_r, phase_l) of a law
    whose profile is a constant plus a sinusoid on each wheel (one shared omega), None
    for any other law."""
    prof = law.profile()
    if prof is None or any(len(w.times) != 1 for w in prof):
        return None
    r, l = prof
    omegas = {w.omega for w in prof if w.amplitude != 0.0}
    if len(omegas) > 1:
        return None
    omega = omegas.pop() if omegas else 0.0
    return np.array([r.values[0], l.values[0], r.amplitude, l.amplitude, omega, r.phase, l.phase], dtype=float)


RECORD_FIELDS = [k for k in SAMPLE_FIELDS if k != "work"]


class _Recorder:
    """Collects the samples of a run: one mapped call per chunk evaluates the switching
    functions together with the forces, loads and powers that the results report."""

    def __init__(self, sim: Simulator, law, p):
        self.sim, self.law, self.p = sim, law, p
        self.t, self.X, self.mode, self.values = [], [], [], []
        self.quiet_chunks = 0
        self.rows = [len(SAMPLE_FIELDS[k]) for k in RECORD_FIELDS]

    def _mapped(self, mode, n):
        sim, law = self.sim, self.law
        key = ("record", mode, law.key(), n)
        f = sim._cache.get(key) if key[2] is not None else None
        if f is None:
            t, x, p, u, xdot, o = sim._symbolic(mode, law)
            fields = [u if k == "u" else sim._energy(x, p) if k == "kinetic_energy" else o[k] for k in RECORD_FIELDS]
            base = ca.Function("record", [t, x, p], [ca.vertcat(o["guard"], *fields)])
            f = base.map(n) if n > 1 else base
            if key[2] is not None:
                sim._cache[key] = f
        return f

    def evaluate(self, mode, times, X):
        """All recorded values at the samples, shape (k, n); the guards are the first rows."""
        f = self._mapped(mode, len(times))
        return np.array(f(np.reshape(times, (1, -1)), X[:13], self.p)).reshape(-1, len(times))

    def split(self, mode, values):
        """(guards (n, k), torques (n, 2)) from evaluate's values."""
        ng = len(self.sim.modes[mode].guard_labels)
        return values[:ng].T, values[ng:ng + 2].T

    def extend(self, mode, times, X, values=None):
        if len(times):
            X = np.asarray(X)
            if values is None:
                values = self.evaluate(mode, times, X)
            ng = len(self.sim.modes[mode].guard_labels)
            self.t.extend(times)
            self.X.append(X)
            self.values.append(values[ng:])
            self.mode.extend([mode] * len(times))

    def add(self, mode, t, xs):
        self.extend(mode, [t], np.asarray(xs).reshape(-1, 1))

    def results(self, switches, status, message, params, description) -> Results:
        t, X, V = np.array(self.t), np.hstack(self.X), np.hstack(self.values)
        data, r0 = {"work": X[13:15].T.copy()}, 0
        for k, n in zip(RECORD_FIELDS, self.rows):
            data[k] = V[r0:r0 + n].T.copy()
            r0 += n
        data = {k: data[k] for k in SAMPLE_FIELDS}
        return Results(t, X[:13].T.copy(), np.array(self.mode), data, switches, status, message, params,
                       description)


def simulate(model: Model | str = "paper", x0=None, torques=(0.0, 0.0), t_end: float = 10.0, p=None,
             options: Options | None = None, **kw) -> Results:
    """One-call hybrid simulation; see Simulator.run."""
    return Simulator(model, options).run(x0, torques, t_end, p, **kw)
