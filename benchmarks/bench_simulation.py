#!/usr/bin/env python3
"""Wall time of whole hybrid simulations: wmrgen.Simulator vs. a hand-written solve_ivp baseline.

A benchmark script, not a test: it prints numbers and never fails on them.

Part 1, Case III (T_R = 3, T_L = 5 N m, mu = 0.7, from rest, 10 s), rtol 1e-8, atol 1e-12:

  ours      wmrgen.cases.run_case("III", simulator=sim) with one Simulator built
            with Options(rtol=1e-8) (atol default 1e-12) and reused.  The first
            call (Simulator construction, loading the generated functions,
            building the CVODES integrators) is reported separately from the
            steady state.  Extra row: run_case("III", options=...) without a
            simulator, i.e. a new Simulator on every call.
  baseline  what a user writes by hand: scipy.integrate.solve_ivp on numpy code
            from sympy.lambdify of the same no-slip (and slip) programs, built by
            derive.pipeline.derive_model and derive.program.lambdify_program, with
            terminal events on the no-slip friction margins (guard outputs
            margin_lon_r, margin_lon_l, margin_lateral), the same tolerances and
            the same 0.01 s output grid (t_eval).  Methods RK45 (solve_ivp's
            default), DOP853 and LSODA; extra rows use lambdify's `math` module.
            If a margin crosses zero the baseline switches once to the slip
            program and integrates to the end (a naive hand-written hybrid; in
            Case III no margin crosses zero, and the script says so).

  Timing: ours and every baseline are timed in turn, in several rounds (the
  order rotated each round, the garbage collector off while timing), so foreign
  load on a shared machine hits all of them alike; best and median are reported
  and the ratio is taken against the fastest baseline.  Both final states (and
  the whole trajectory on the output grid) are compared with each other and with
  a tight-tolerance reference (DOP853, rtol 1e-13) so the comparison is honest.

  Diagnostics: CVODES statistics of ours (steps, error-test failures, Jacobian
  evaluations, failed integrator calls), taken on a separate, instrumented
  Simulator.  What-if (experiment, not wmrgen code): a subclass of Simulator in
  this script that integrates the two work integrals as CVODES quadratures
  excluded from error control and caps max_num_steps per integrator call at 500,
  to quantify the suggestions in benchmarks/README.md.

Part 2, a batch of Case II runs (T = 4 sin t on both wheels, 10 s) with mu drawn
uniformly from [0.05, 0.3] (fixed seed): runs per second with one reused
Simulator, and with a process pool of 2 workers (one Simulator per worker); how
many runs slipped, mean number of switches, status counts; the pool's results are
checked against the serial ones.  What-if on a subset, interleaved run by run.

Usage:
    python3 benchmarks/bench_simulation.py            # full run: 1000 batch runs (about 8 minutes on a shared 2-core VM)
    python3 benchmarks/bench_simulation.py --quick    # smoke run: 100 batch runs, 3 rounds (about 1.5 minutes)
    python3 benchmarks/bench_simulation.py --profile  # also print cProfile summaries of ours
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import math
import multiprocessing
import os
import platform
import pstats
import subprocess
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
import sympy as sp  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import wmrgen  # noqa: E402
from wmrgen.model_file import load_model  # noqa: E402
from derive.pipeline import derive_model  # noqa: E402
from derive.program import lambdify_program  # noqa: E402
from wmrgen.cases import CASES, run_case  # noqa: E402
from wmrgen.hybrid import Options, Simulator  # noqa: E402
from wmrgen.torques import Constant, Sinusoid  # noqa: E402
from machine import machine_info as base_machine_info  # noqa: E402

MODEL = "paper"
RTOL, ATOL = 1e-8, 1e-12
OPTIONS = Options(rtol=RTOL, atol=ATOL)  # atol is the default; written out for clarity
DT_OUTPUT = OPTIONS.dt_output
TARGET, AIM = 20.0, 50.0  # the issue's target ratio (baseline / ours) for Case III, and the aim
MARGINS = ("margin_lon_r", "margin_lon_l", "margin_lateral")  # the no-slip guard outputs the baseline stops on
BATCH_MU = (0.05, 0.3)
K_C = "ours, c route: run_case, reused Simulator(integrator='c')"
STATE = ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta",
         "xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")


# --- the baseline: solve_ivp on lambdified programs -----------------------------------

def numpy_torque(law):
    """The torque law as plain Python (what a user would write), for the laws the cases use."""
    if isinstance(law, Constant):
        u = (float(law.T_r), float(law.T_l))
        return lambda t: u
    if isinstance(law, Sinusoid):
        a, ph, o = (law._pair(v) for v in (law.amplitude, law.phase, law.offset))
        w = float(law.omega)
        return lambda t: (o[0] + a[0] * math.sin(w * t + ph[0]), o[1] + a[1] * math.sin(w * t + ph[1]))
    raise TypeError(f"no hand-written version of {law!r}")


class HandWritten:
    """(baseline) solve_ivp on sympy.lambdify code of the derived no-slip and slip programs."""

    def __init__(self, derivation, module: str):
        noslip, slip = derivation.programs["noslip"], derivation.programs["slip"]
        self.module = module
        self.xdot_noslip = lambdify_program(noslip, ["xdot"], module=module)
        self.guard_noslip = lambdify_program(noslip, ["guard"], module=module)
        self.xdot_slip = lambdify_program(slip, ["xdot"], module=module)
        # for the like-for-like row: every other output, as wmrgen's Results holds them per sample
        self.out_names = [o for o in noslip.outputs if o not in ("xdot", "constraint_force")]
        self.outputs_noslip = lambdify_program(noslip, self.out_names, module=module)
        self.outputs_slip = lambdify_program(slip, self.out_names, module=module)
        labels = noslip.output_labels["guard"]
        self.margin_index = [labels.index(g) for g in MARGINS]

    def run(self, torque, p, t_end: float, method: str, rtol=RTOL, atol=ATOL, grid=None, outputs=False):
        """From rest in no-slip; returns (t, X (13, n), [(t_event, margin)]) and, with
        outputs=True, also the other program outputs at every sample."""
        p = [float(v) for v in p]
        f_ns, g_ns, f_sl = self.xdot_noslip, self.guard_noslip, self.xdot_slip

        def rhs_noslip(t, x):
            return f_ns(*x, *torque(t), *p)[0]

        def rhs_slip(t, x):
            return f_sl(*x, *torque(t), *p)[0]

        memo = [None, None, None]  # the three events are evaluated at the same (t, x): one guard call

        def guards(t, x):
            if memo[0] != t or not np.array_equal(memo[1], x):
                memo[0], memo[1], memo[2] = t, x.copy(), g_ns(*x, *torque(t), *p)[0]
            return memo[2]

        events = []
        for k in self.margin_index:
            ev = (lambda t, x, k=k: guards(t, x)[k])
            ev.terminal, ev.direction = True, -1
            events.append(ev)
        grid = np.arange(0.0, t_end + 0.5 * DT_OUTPUT, DT_OUTPUT) if grid is None else grid
        sol = solve_ivp(rhs_noslip, (0.0, t_end), np.zeros(13), method=method, rtol=rtol, atol=atol,
                        t_eval=grid, events=events)
        if sol.status < 0:
            raise RuntimeError(f"solve_ivp ({method}) failed: {sol.message}")
        ts, xs, fired = [sol.t], [sol.y], []
        if sol.status == 1:  # a friction margin crossed zero: switch to the slip program, once
            j = next(j for j, te in enumerate(sol.t_events) if len(te))
            t_ev, x_ev = float(sol.t_events[j][0]), sol.y_events[j][0]
            fired.append((t_ev, MARGINS[j]))
            rest = grid[grid > t_ev]
            sol2 = solve_ivp(rhs_slip, (t_ev, t_end), x_ev, method=method, rtol=rtol, atol=atol, t_eval=rest)
            if sol2.status < 0:
                raise RuntimeError(f"solve_ivp ({method}, slip) failed: {sol2.message}")
            ts.append(sol2.t)
            xs.append(sol2.y)
        t_all, x_all = np.concatenate(ts), np.hstack(xs)
        if not outputs:
            return t_all, x_all, fired
        t_sw = fired[0][0] if fired else math.inf
        samples = [(self.outputs_noslip if t < t_sw else self.outputs_slip)(*x_all[:, k], *torque(t), *p)
                   for k, t in enumerate(t_all)]
        return t_all, x_all, fired, samples


# --- diagnostics: CVODES statistics of ours ---------------------------------------------

class Instrumented:
    """Wraps the _integrate method of one (separate) Simulator instance and sums the
    CVODES statistics of every integrator call, successful or not."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.orig = sim._integrate
        sim._integrate = self._wrapped  # instance attribute: the class is untouched
        self.reset()

    def reset(self):
        self.s = {"calls": 0, "failed": 0, "wall": 0.0, "wall_failed": 0.0, "steps": 0, "etf": 0,
                  "ncf": 0, "jac": 0, "fevals": 0}

    def _wrapped(self, mode, law, t0, xs0, H, n_out, p, **kw):
        t = time.perf_counter()
        ok = False
        try:
            out = self.orig(mode, law, t0, xs0, H, n_out, p, **kw)
            ok = True
            return out
        finally:
            dt = time.perf_counter() - t
            s = self.s
            s["calls"] += 1
            s["wall"] += dt
            if not ok:
                s["failed"] += 1
                s["wall_failed"] += dt
            try:
                st = self.sim._integrator(mode, law, n_out).stats()
                s["steps"] += int(st["nsteps"])
                s["etf"] += int(st["netfails"])
                s["ncf"] += int(st["nncfails"])
                s["jac"] += int(st["n_call_jacF"])
                s["fevals"] += int(st["nfevals"])
            except Exception:  # noqa: BLE001 - statistics are optional
                pass


# --- helpers -------------------------------------------------------------------------

def machine_info() -> dict[str, str]:
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    info = base_machine_info()
    load = info.pop("load")
    return {**info,
            "python": f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
                      f"sympy {sp.__version__}, casadi {ca.__version__}, wmrgen {getattr(wmrgen, '__version__', '?')}",
            "checkout": commit, "load": load}


def timed(fn):
    """Seconds of one call of fn() with the garbage collector off (as timeit does), and its result."""
    was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
    finally:
        if was:
            gc.enable()
    return dt, out


def ms(v: float) -> str:
    v *= 1e3
    return f"{v:,.0f}" if v >= 100 else (f"{v:.1f}" if v >= 10 else f"{v:.2f}")


def ratio_text(r: float) -> str:
    return f"{r:.1f}x faster" if r >= 1 else f"{1 / r:.1f}x SLOWER"


def quiet_run(sim, case, **kw):
    """run_case with the simulator's warnings (switch limit, tipping) recorded, not printed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_case(case, simulator=sim, **kw)


def profile_summary(fn, n_top=12) -> str:
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    out = io.StringIO()
    st = pstats.Stats(pr, stream=out)
    st.sort_stats("tottime").print_stats(n_top)
    st.sort_stats("cumtime").print_callers("casadi.py.*__call__|casadi.py.*\\(call\\)")
    text = out.getvalue()
    return "\n".join(line for line in text.splitlines() if line.strip() and not line.startswith("   Ordered by"))


# --- part 1: Case III -------------------------------------------------------------------

def part1(args, derivation, t_setup) -> dict:
    case = CASES["III"]
    rounds = args.rounds or (3 if args.quick else 10)
    model = wmrgen.Model(MODEL)
    p = model.parameters(mu=case.mu)
    torque = numpy_torque(case.torques)
    grid = np.arange(0.0, case.t_end + 0.5 * DT_OUTPUT, DT_OUTPUT)

    # ours, first call: everything a fresh Simulator has to do (the functions are loaded
    # from generated/ and the integrators built on first use).
    t_ctor, sim = timed(lambda: Simulator(MODEL, OPTIONS))
    t_first, r_first = timed(lambda: run_case("III", simulator=sim))
    n_integrators = sum(1 for k in sim._cache if k[0] == "cvodes")
    t_second, _ = timed(lambda: run_case("III", simulator=sim))

    # baselines
    modules = ["numpy"] + ([] if args.no_extra else ["math"])
    t0 = time.perf_counter()
    hand = {m: HandWritten(derivation, m) for m in modules}
    t_lambdify = time.perf_counter() - t0
    methods = ["RK45", "DOP853", "LSODA"]
    impls = {"ours: run_case, reused Simulator": lambda: run_case("III", simulator=sim)}
    sim_c = Simulator(MODEL, replace(OPTIONS, integrator="c"))  # compiled segments (wmrgen.cbackend)
    run_case("III", simulator=sim_c)  # builds / loads the C library
    impls[K_C] = lambda: run_case("III", simulator=sim_c)
    if not args.no_extra:
        impls["ours: run_case(options=...), new Simulator per call"] = lambda: run_case("III", options=OPTIONS)
    baselines = []
    for m in modules:
        for meth in methods:
            label = f"baseline: solve_ivp {meth}, lambdify {m}"
            impls[label] = (lambda h=hand[m], meth=meth: h.run(torque, p, case.t_end, meth, grid=grid))
            baselines.append(label)
    like = "baseline + outputs: DOP853, lambdify numpy, all outputs at every sample (not in the ratio)"
    if not args.no_extra:
        impls[like] = lambda h=hand["numpy"]: h.run(torque, p, case.t_end, "DOP853", grid=grid, outputs=True)

    results = {k: f() for k, f in impls.items()}  # warm-up; also the results compared below
    times = {k: [] for k in impls}
    names = list(impls)
    for rnd in range(rounds):
        print(f"timing Case III (round {rnd + 1} of {rounds}) ...", flush=True)
        order = names[rnd % len(names):] + names[:rnd % len(names)]
        for k in order:
            times[k].append(timed(impls[k])[0])
    best = {k: min(v) for k, v in times.items()}
    med = {k: float(np.median(v)) for k, v in times.items()}

    # honesty: same final state, same trajectory
    ours = results["ours: run_case, reused Simulator"]
    ref_t, ref_x, ref_ev = hand["numpy"].run(torque, p, case.t_end, "DOP853", rtol=1e-13, atol=1e-14, grid=grid)
    same_grid = len(ours.t) == len(grid) and np.allclose(ours.t, grid, atol=1e-12)
    ours_on_grid = ours.x.T if same_grid else np.vstack([np.interp(grid, ours.t, ours.x[:, k]) for k in range(13)])
    ours_x = ours.x[-1]

    def errs(t, X):
        xf = X[:, -1]
        traj = np.max(np.abs(X - ref_x)) if X.shape == ref_x.shape else float("nan")
        return xf, np.max(np.abs(xf - ref_x[:, -1])), traj

    # report
    print()
    print("Case III: T_R = 3, T_L = 5 N m, mu = 0.7, from rest, 10 s; rtol 1e-8, atol 1e-12; "
          f"output grid {DT_OUTPUT} s ({len(grid)} samples)")
    print(f"  ours, first call:  Simulator() {ms(t_ctor)} ms + first run_case {ms(t_first)} ms "
          f"(loads the generated functions, builds {n_integrators} CVODES integrator(s)) = "
          f"{ms(t_ctor + t_first)} ms; second call {ms(t_second)} ms")
    print(f"  baseline set-up (not timed below): derive_model {t_setup:.1f} s, lambdify_program of noslip xdot, "
          f"noslip guard and slip xdot for {len(modules)} module(s) {t_lambdify:.1f} s")
    print(f"  ours: {len(ours.switches)} switches, status {ours.status}, modes {sorted(set(map(str, ours.mode)))}")
    for m in modules:
        fired = results[f"baseline: solve_ivp RK45, lambdify {m}"][2]
        print(f"  baseline ({m}): margin events fired: {fired or 'none'}")
    print()
    hdr = ["implementation", "best [ms]", "median [ms]", "fastest baseline / this (best)",
           "(median)", "|x_end - ref|max", "|x(t) - ref|max"]
    lines = ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    fastest = min(baselines, key=lambda k: best[k])
    for k in names:
        if k.startswith("baseline"):
            t_, X_ = results[k][:2]
            xf, e_end, e_traj = errs(t_, X_)
        else:
            r = results[k]
            on_grid = r.x.T if len(r.t) == len(grid) else np.vstack([np.interp(grid, r.t, r.x[:, j])
                                                                        for j in range(13)])
            xf, e_end, e_traj = errs(grid, on_grid)
        lines.append(f"| {k} | {ms(best[k])} | {ms(med[k])} | {best[fastest] / best[k]:.2f} | "
                     f"{med[fastest] / med[k]:.2f} | {e_end:.1e} | {e_traj:.1e} |")
    print("\n".join(lines))
    print()
    k_ours = "ours: run_case, reused Simulator"
    r_best = best[fastest] / best[k_ours]
    r_med = med[fastest] / med[k_ours]
    print(f"RATIO (steady state): ours is {ratio_text(r_best)} than the fastest baseline ({fastest}) "
          f"[best {ms(best[fastest])} ms / {ms(best[k_ours])} ms; medians: {ratio_text(r_med)}]")
    for k in baselines:
        print(f"  vs {k}: {ratio_text(best[k] / best[k_ours])} (medians {ratio_text(med[k] / med[k_ours])})")
    print(f"  target >= {TARGET:g}x: {'met' if r_best >= TARGET else 'NOT MET'}; aim {AIM:g}x: "
          f"{'met' if r_best >= AIM else 'not met'}")
    print(f"RATIO (c route): {K_C} is {ratio_text(best[fastest] / best[K_C])} than the fastest baseline "
          f"[best {ms(best[fastest])} ms / {ms(best[K_C])} ms; medians: {ratio_text(med[fastest] / med[K_C])}]; "
          f"{best[k_ours] / best[K_C]:.1f}x faster than the cvodes route; target >= {TARGET:g}x: "
          f"{'met' if best[fastest] / best[K_C] >= TARGET else 'NOT MET'}")
    if like in best:
        print(f"  like for like (the baseline also evaluating forces, loads, slip velocities, guards and power at "
              f"the {len(grid)} samples, as ours does for Results): ours is {ratio_text(best[like] / best[k_ours])}")
    print()
    bx = results[fastest][1][:, -1]
    print(f"Final state: ours vs fastest baseline ({fastest}) vs reference (DOP853, rtol 1e-13, atol 1e-14)")
    print(f"  {'state':11s} {'ours':>16s} {'baseline':>16s} {'reference':>16s} {'ours - baseline':>16s}")
    for j, name in enumerate(STATE):
        print(f"  {name:11s} {ours_x[j]:16.9g} {bx[j]:16.9g} {ref_x[j, -1]:16.9g} {ours_x[j] - bx[j]:16.3g}")
    d = np.abs(ours_x - bx)
    print(f"  max |ours - baseline| = {d.max():.2g} ({STATE[int(d.argmax())]}); relative to max(|x|, 1): "
          f"{np.max(d / np.maximum(np.abs(bx), 1.0)):.2g}; over the whole trajectory: "
          f"{np.max(np.abs(ours_on_grid - results[fastest][1])) if results[fastest][1].shape == ours_on_grid.shape else float('nan'):.2g}")
    if ref_ev:
        print(f"  (the reference run met a margin event: {ref_ev})")
    return {"best": best, "median": med, "fastest": fastest, "ratio": r_best, "first": t_ctor + t_first}


def diagnostics(args) -> None:
    """CVODES statistics of ours for Case III and for slipping Case II runs."""
    sim = Simulator(MODEL, OPTIONS)
    sims = [("ours", sim, Instrumented(sim))]
    print()
    print("Diagnostics (separate, instrumented Simulators; totals over one run, after a warm-up run):")
    hdr = ["run", "simulator", "wall [ms]", "in CVODES [ms]", "CVODES calls", "failed calls (their ms)",
           "steps", "error-test fails", "conv. fails", "Jacobians"]
    lines = ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for case, kw in [("III", {}), ("II", {"mu": 0.1}), ("II", {"mu": 0.125}), ("II", {"mu": 0.2})]:
        for label, s, i in sims:
            quiet_run(s, case, **kw)
            i.reset()
            wall, r = timed(lambda: quiet_run(s, case, **kw))
            st = i.s
            desc = f"Case {case}" + (f", mu = {kw['mu']}" if kw else "") + f" ({len(r.switches)} switches)"
            lines.append(f"| {desc} | {label} | {ms(wall)} | {ms(st['wall'])} | {st['calls']} | "
                         f"{st['failed']} ({ms(st['wall_failed'])}) | {st['steps']} | {st['etf']} | {st['ncf']} | "
                         f"{st['jac']} |")
    print("\n".join(lines))
    print("  (steps etc. count the integrator calls that succeeded or failed; for failed calls CVODES reports the "
          "statistics up to its failure, 5000 steps for CV_TOO_MUCH_WORK)")
    if args.profile:
        print()
        print("cProfile of ours, Case III, 5 runs (reused Simulator):")
        p_sim = Simulator(MODEL, OPTIONS)
        run_case("III", simulator=p_sim)
        print(profile_summary(lambda: [run_case("III", simulator=p_sim) for _ in range(5)]))
        print()
        print("cProfile of ours, Case II with mu = 0.125, 1 run (reused Simulator):")
        quiet_run(p_sim, "II", mu=0.125)
        print(profile_summary(lambda: quiet_run(p_sim, "II", mu=0.125)))


# --- part 2: batch of Case II runs ---------------------------------------------------------

def one_run(sim, mu):
    t0 = time.perf_counter()
    r = quiet_run(sim, "II", mu=float(mu))
    return {"time": time.perf_counter() - t0, "status": r.status, "slipped": r.slipped(),
            "switches": len(r.switches), "x_end": r.x[-1].copy(), "t_switch": [s.time for s in r.switches]}


_WORKER_SIM = None


def _worker_init():
    global _WORKER_SIM
    _WORKER_SIM = Simulator(MODEL, OPTIONS)


def _worker_run(mu):
    return one_run(_WORKER_SIM, mu)


def summarize(label, wall, runs) -> list[str]:
    n = len(runs)
    slipped = [r for r in runs if r["slipped"]]
    sw = np.array([r["switches"] for r in runs])
    statuses = {}
    for r in runs:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return [label, f"{wall:.1f}", f"{n / wall:.1f}", f"{len(slipped)} / {n}", f"{sw.mean():.2f}",
            f"{np.mean([r['switches'] for r in slipped]) if slipped else 0:.2f}",
            ", ".join(f"{k} {v}" for k, v in sorted(statuses.items()))]


def part2(args) -> None:
    n = args.runs or (100 if args.quick else 1000)
    rng = np.random.default_rng(args.seed)
    mus = rng.uniform(*BATCH_MU, n)
    print()
    print(f"Case II batch: {n} runs, T = 4 sin t on both wheels, 10 s, mu ~ U{BATCH_MU} (seed {args.seed}); "
          f"rtol 1e-8, atol 1e-12")
    print("  serial, one reused Simulator (its construction and every integrator build included) ...", flush=True)
    t0 = time.perf_counter()
    sim = Simulator(MODEL, OPTIONS)
    serial = []
    for k, mu in enumerate(mus):
        serial.append(one_run(sim, mu))
        if (k + 1) % max(1, n // 10) == 0:
            print(f"    {k + 1} / {n} runs, {time.perf_counter() - t0:.1f} s", flush=True)
    wall_serial = time.perf_counter() - t0
    n_integrators = sum(1 for key in sim._cache if key[0] == "cvodes")
    rows = [summarize("serial, 1 reused Simulator", wall_serial, serial)]
    print("  serial, one reused Simulator, c route (integrator='c') ...", flush=True)
    t0 = time.perf_counter()
    sim_c = Simulator(MODEL, replace(OPTIONS, integrator="c"))
    serial_c = [one_run(sim_c, mu) for mu in mus]
    rows.append(summarize("serial, 1 reused Simulator, c route", time.perf_counter() - t0, serial_c))

    pool_runs = None
    if not args.no_pool and args.workers > 1:
        print(f"  process pool, {args.workers} workers (fork; one Simulator per worker; pool start-up included) ...",
              flush=True)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=multiprocessing.get_context("fork"),
                                 initializer=_worker_init) as pool:
            pool_runs = list(pool.map(_worker_run, mus, chunksize=1))
        wall_pool = time.perf_counter() - t0
        rows.append(summarize(f"process pool, {args.workers} workers", wall_pool, pool_runs))

    hdr = ["batch", "wall [s]", "runs / s", "slipped", "mean switches", "mean switches (slipped runs)", "status"]
    lines = ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)] + ["| " + " | ".join(r) + " |" for r in rows]
    print()
    print("\n".join(lines))
    if pool_runs is not None:
        print(f"  pool speed-up over serial: {wall_serial / wall_pool:.2f}x")
        same = all(a["status"] == b["status"] and a["switches"] == b["switches"] for a, b in zip(serial, pool_runs))
        dx = max(float(np.max(np.abs(a["x_end"] - b["x_end"]))) for a, b in zip(serial, pool_runs))
        print(f"  pool vs serial: same statuses and switch counts: {same}; max |x_end difference| {dx:.2g}")
    t = np.array([r["time"] for r in serial])
    sl = np.array([r["slipped"] for r in serial])
    print(f"  serial per-run time [ms]: median {np.median(t) * 1e3:.1f}, 90th percentile {np.percentile(t, 90) * 1e3:.0f}, "
          f"max {t.max() * 1e3:.0f}; runs that slipped: mean {t[sl].mean() * 1e3 if sl.any() else 0:.0f} "
          f"(sum {t[sl].sum():.1f} s), runs that did not: mean {t[~sl].mean() * 1e3 if (~sl).any() else 0:.1f} ms "
          f"(sum {t[~sl].sum():.1f} s); {n_integrators} CVODES integrators built (one per mode and chunk length)")
    edges = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (mus >= a) & (mus < b)
        if m.any():
            parts.append(f"[{a:.2f}, {b:.2f}): {m.sum()} runs, {sl[m].mean() * 100:.0f} % slipped, "
                         f"{np.mean([serial[i]['switches'] for i in np.nonzero(m)[0]]):.1f} switches, "
                         f"{t[m].mean() * 1e3:.0f} ms")
    print("  by mu: " + "; ".join(parts))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 100 batch runs, 3 timing rounds")
    ap.add_argument("--rounds", type=int, help="timing rounds for Case III (default 10, quick 3)")
    ap.add_argument("--runs", type=int, help="Case II batch size (default 1000, quick 100)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the batch's mu values (default 1)")
    ap.add_argument("--workers", type=int, default=2, help="process pool size (default 2)")
    ap.add_argument("--no-pool", action="store_true", help="skip the process pool")
    ap.add_argument("--no-extra", action="store_true", help="skip the lambdify-math baselines and the "
                    "new-Simulator-per-call row")
    ap.add_argument("--profile", action="store_true", help="print cProfile summaries of ours")
    ap.add_argument("--skip-batch", action="store_true", help="Case III only")
    args = ap.parse_args(argv)

    started = time.perf_counter()
    info = machine_info()
    print(f"wmrgen simulation benchmark, model {MODEL!r} ({'quick' if args.quick else 'full'} run)")
    for k, v in info.items():
        print(f"  {k:9s} {v}")
    manifest = wmrgen.Model(MODEL).manifest
    print(f"  generated generated/{MODEL}: structure {manifest['model']['structure_hash']}")
    print()

    print("deriving the programs with derive/ (SymPy) and lambdifying (baseline set-up) ...", flush=True)
    t0 = time.perf_counter()
    derivation = derive_model(load_model(ROOT / manifest["model"]["file"]), with_check=False)
    t_setup = time.perf_counter() - t0
    # The baseline must integrate the same equations as generated/: compare at random states.
    model = wmrgen.Model(MODEL)
    f_ca = model.function("noslip_rhs")
    g_ca = model.function("noslip_outputs")
    h = HandWritten(derivation, "numpy")
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(8):
        x, u, p = rng.normal(size=13), rng.normal(size=2), model.parameters(mu=0.7)
        a = np.concatenate([h.xdot_noslip(*x, *u, *p)[0], h.guard_noslip(*x, *u, *p)[0]])
        b = np.concatenate([np.array(f_ca(x, u, p)).ravel(), np.array(g_ca.call({"x": x, "u": u, "p": p})["guard"]).ravel()])
        worst = max(worst, float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12)))
    print(f"  cross-check: lambdified noslip xdot and guards vs generated CasADi at 8 random states: relative "
          f"difference {worst:.1g}" + ("" if worst < 1e-9 else "  WARNING: generated/ is stale w.r.t. derive/?"))
    print()

    part1(args, derivation, t_setup)
    diagnostics(args)
    if not args.skip_batch:
        part2(args)
    print()
    print(f"done in {time.perf_counter() - started:.0f} s; {'load average %.2f %.2f %.2f' % os.getloadavg()} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
