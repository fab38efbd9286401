#!/usr/bin/env python3
"""Wall time of hybrid simulations (issue 9's targets), against baselines measured in the same run.

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

Part 1, Case III (T_R = 3, T_L = 5 N m, mu = 0.7, from rest, 10 s), rtol 1e-8, atol 1e-12,
0.01 s output grid:
  ours      wmrgen.Simulator("paper").run(...) on the default route (auto: the compiled
            core where a C compiler exists) with a reused Simulator; also the cvodes and
            scipy routes.  Fields (loads, forces, ...) are computed on first access: the
            run is timed with one access to the normal loads, so the comparison holds
            what a user looks at.
  baseline  what a user writes by hand: scipy.integrate.solve_ivp (DOP853) on numpy code
            from sympy.lambdify of the same no-slip and slip programs, with terminal events
            on the no-slip friction margins, the same tolerances and output grid.
  Target: ours at least 100x faster than the baseline.

Part 2, a batch of Case II runs (T = 4 sin t, 10 s) with mu ~ U(0.05, 0.3) (fixed seed),
summaries only: Simulator.run_batch with 2 threads (in C, no Python per run), against
the same runs one by one through Simulator.run (the baseline, on a subset).
  Target: 5,000 runs/s or more on 2 cores.

Part 3, the CVODES route on Case II at mu = 0.125 (the issue: 52 failed integrator calls,
477 ms): failed calls and wall time now.

Usage:
    python3 benchmarks/bench_simulation.py            # 10,000 batch runs, 5 rounds
    python3 benchmarks/bench_simulation.py --quick    # 2,000 batch runs, 3 rounds
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from derive.pipeline import derive_model  # noqa: E402
from derive.program import lambdify_program  # noqa: E402
from wmrgen.base.reader import load_model  # noqa: E402
from wmrgen.sim import Options, Simulator  # noqa: E402
from wmrgen.torques import Constant, Sinusoid  # noqa: E402

RTOL, ATOL, DT_OUTPUT = 1e-8, 1e-12, 0.01
MARGINS = ("margin_lon_r", "margin_lon_l", "margin_lateral")
TARGET_CASE_III, TARGET_BATCH = 100.0, 5000.0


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
            def ev(t, x, k=k):
                return guards(t, x)[k]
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




def timed(fn):
    was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        out = fn()
        return time.perf_counter() - t0, out
    finally:
        if was:
            gc.enable()


def part1(rounds: int) -> None:
    print("Part 1: Case III, 10 s, rtol 1e-8")
    spec = load_model(ROOT / "models" / "paper.toml")
    d = derive_model(spec)
    hand = HandWritten(d, "numpy")
    sims = {r: Simulator("paper", Options(rtol=RTOL, atol=ATOL, integrator=r)) for r in ("auto", "cvodes", "scipy")}
    p = sims["auto"].model.parameters(mu=0.7)
    law = Constant(3.0, 5.0)
    torque = numpy_torque(law)

    def ours(route, fields=True):
        r = sims[route].run(torques=law, t_end=10.0, p=p)
        if fields:
            r.normal_load  # noqa: B018 - computes every field (loads, forces, powers) of every sample
        return r

    def base():
        return hand.run(torque, p, 10.0, "DOP853")
    candidates = {"auto (trajectory)": (lambda: ours("auto", False), 50),
                  "auto (+ all fields)": (lambda: ours("auto"), 50),
                  "cvodes": (lambda: ours("cvodes"), 1), "scipy": (lambda: ours("scipy"), 1),
                  "baseline": (base, 5)}
    for f, _ in candidates.values():
        f()  # warm-up: builds, compiles, loads
    times = {k: [] for k in candidates}
    for _ in range(rounds):  # each candidate timed over n consecutive calls (warm), in turn
        for k, (f, n) in candidates.items():
            dt, _ = timed(lambda f=f, n=n: [f() for _ in range(n)])
            times[k].append(dt / n)
    ref = ours("auto")
    t_b, x_b, _ = base()
    err = float(np.max(np.abs(ref.x[-1, :3] - x_b[:3, -1])))
    b = min(times["baseline"])
    print(f"  route of the default: {ref.route}; final pose agrees with the baseline to {err:.1e}")
    for k, v in times.items():
        ratio = b / min(v)
        note = ""
        if k.startswith("auto (traj"):
            note = f"  (target >= {TARGET_CASE_III:.0f}x: {'met' if ratio >= TARGET_CASE_III else 'NOT met'})"
        print(f"  {k:20s} best {min(v) * 1e3:9.3f} ms  median {statistics.median(v) * 1e3:9.3f} ms  "
              f"baseline/this {ratio:8.1f}x{note}")


def part2(n: int, rounds: int) -> None:
    print(f"Part 2: batch of {n} Case II runs (4 sin t, 10 s, mu ~ U(0.05, 0.3)), summaries")
    sim = Simulator("paper", Options(rtol=RTOL, atol=ATOL))
    rng = np.random.default_rng(2026)
    mus = rng.uniform(0.05, 0.3, n)
    P = np.array([sim.model.parameters(mu=m) for m in mus])
    law = Sinusoid(4.0)
    sim.run_batch(P[:10], law, 10.0, threads=2)  # warm-up (builds the core)
    best, sums = math.inf, None
    walls = []
    for _ in range(rounds):
        dt, sums = timed(lambda: sim.run_batch(P, law, 10.0, threads=2))
        walls.append(dt)
        best = min(best, dt)
    one = []
    for _ in range(rounds):
        dt, _ = timed(lambda: sim.run_batch(P[: n // 4], law, 10.0, threads=1))
        one.append(dt / (n // 4))
    k = min(200, n)
    dt_serial, runs = timed(lambda: [sim.run(torques=law, t_end=10.0, p=P[j]) for j in range(k)])
    same = all(len(runs[j].switches) == sums["n_switches"][j] and np.allclose(runs[j].x[-1], sums["x"][j])
               for j in range(k))
    rate = n / best
    print(f"  run_batch, 2 threads: best {rate:,.0f} runs/s (median {n / statistics.median(walls):,.0f}); "
          f"1 thread: {1 / min(one):,.0f} runs/s")
    print(f"  baseline, Simulator.run one by one (samples and results objects): {k / dt_serial:,.0f} runs/s; "
          f"batch/baseline {rate / (k / dt_serial):.0f}x")
    print(f"  target >= {TARGET_BATCH:,.0f} runs/s: {'met' if rate >= TARGET_BATCH else 'NOT met'}; "
          f"batch summaries equal the single runs: {same}")
    slipped = int(np.sum(sums["first_slip"] >= 0))
    print(f"  {slipped} of {n} runs slipped; mean switches {np.mean(sums['n_switches']):.2f}; "
          f"statuses {dict(zip(*np.unique(sums['status'], return_counts=True)))}")


def part3(rounds: int) -> None:
    print("Part 3: the CVODES route, Case II at mu = 0.125")
    sim = Simulator("paper", Options(rtol=RTOL, atol=ATOL, integrator="cvodes"))
    sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=0.125)
    times, r = [], None
    for _ in range(rounds):
        dt, r = timed(lambda: sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=0.125))
        times.append(dt)
    print(f"  best {min(times) * 1e3:.0f} ms, {r.stats['integrator_calls']} integrator calls, "
          f"{r.stats['failed_calls']} failed (the issue's figures: 477 ms, 52 failed calls); "
          f"{len(r.switches)} switches")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    info = machine_info()
    print("machine: " + "; ".join(f"{k} {v}" for k, v in info.items()))
    rounds = 3 if args.quick else 5
    part1(rounds)
    part2(2000 if args.quick else 10000, rounds)
    part3(rounds)
    print("machine after: load " + machine_info()["load"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
