#!/usr/bin/env python3
"""What a call costs a user (issue 26, item 1 "cheap calls"), against the baseline of
bench_simulation.py measured in the same run.

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

Case III of the paper (T_R = 3, T_L = 5 N m, mu = 0.7, from rest, 10 s), rtol 1e-8,
atol 1e-12, 0.01 s output grid (the defaults of wmrgen.Options):

  run_case     ``wmrgen.run_case("III")`` called again and again: each call makes its own
               Model and Simulator (what a script or a notebook cell does), and runs on
               the default route (the compiled core where a C compiler exists)
  Simulator()  ``wmrgen.Simulator("paper")`` alone (no run)
  reused run   ``sim.run(torques=Constant(3, 5), t_end=10, p=p)`` on one Simulator
  baseline     solve_ivp (DOP853) on numpy code from sympy.lambdify of the derived no-slip
               and slip programs (the no-slip one solves the KKT system of the constraint
               forces), with terminal events on the friction margins: bench_simulation's
               ``HandWritten``

Each row is timed over n consecutive calls (after a warm-up that compiles and loads), in
turn with the others, ``--rounds`` times; the best round counts.  Targets (issue 26):
run_case >= 100x the baseline, a reused run >= 200x.

Usage:
    python3 benchmarks/bench_calls.py                       # this checkout, 7 rounds
    python3 benchmarks/bench_calls.py --root /tmp/before    # the wmrgen of another checkout (a git
                                                            # worktree or `git archive` of an older commit)
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(fn, n: int) -> float:
    """Seconds per call of fn over n consecutive calls, the garbage collector off."""
    was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - t0) / n
    finally:
        if was:
            gc.enable()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=HERE.parent,
                    help="the checkout whose wmrgen and derive are measured (default: this one)")
    ap.add_argument("--rounds", type=int, default=7, help="rounds (best counts; at least 5 for the issue)")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    sys.path.insert(0, str(root))
    sys.path.insert(1, str(HERE))
    warnings.simplefilter("ignore")

    import importlib

    import numpy as np

    import wmrgen  # first: importing bench_simulation puts this checkout on the path
    from derive.pipeline import derive_model
    from wmrgen.base.reader import load_model
    from wmrgen.torques import Constant

    bench_simulation = importlib.import_module("bench_simulation")
    HandWritten, numpy_torque = bench_simulation.HandWritten, bench_simulation.numpy_torque
    machine_info = importlib.import_module("machine").machine_info

    if Path(wmrgen.__file__).resolve().parent.parent != root:
        raise SystemExit(f"wmrgen was imported from {wmrgen.__file__}, not from {root} (PYTHONPATH?)")
    info = machine_info()
    print("machine: " + "; ".join(f"{k} {v}" for k, v in info.items()))
    print(f"checkout: {root}")
    print("Case III, 10 s, rtol 1e-8, per call")

    hand = HandWritten(derive_model(load_model(root / "models" / "paper.toml")), "numpy")
    sim = wmrgen.Simulator("paper")
    p = sim.model.parameters(mu=0.7)
    law = Constant(3.0, 5.0)
    torque = numpy_torque(law)

    rows = {
        "run_case('III')": (lambda: wmrgen.run_case("III"), 50),
        "Simulator('paper')": (lambda: wmrgen.Simulator("paper"), 50),
        "reused Simulator.run": (lambda: sim.run(torques=law, t_end=10.0, p=p), 50),
        "baseline (DOP853 + numpy)": (lambda: hand.run(torque, p, 10.0, "DOP853"), 3),
    }
    for fn, _ in rows.values():
        fn()  # warm-up: compiles (once per machine) and loads
    times: dict[str, list[float]] = {k: [] for k in rows}
    for _ in range(args.rounds):
        for k, (fn, n) in rows.items():
            times[k].append(timed(fn, n))

    res = wmrgen.run_case("III")
    _, x_b, _ = hand.run(torque, p, 10.0, "DOP853")
    err = float(np.max(np.abs(res.x[-1, :3] - x_b[:3, -1])))
    print(f"  route: {res.route}; final pose agrees with the baseline to {err:.1e} m")
    base = min(times["baseline (DOP853 + numpy)"])
    targets = {"run_case('III')": 100.0, "reused Simulator.run": 200.0}
    for k, v in times.items():
        ratio = base / min(v)
        note = ""
        if k in targets:
            note = f"  (target >= {targets[k]:.0f}x: {'met' if ratio >= targets[k] else 'NOT met'})"
        print(f"  {k:26s} best {min(v) * 1e3:8.3f} ms  median {statistics.median(v) * 1e3:8.3f} ms  "
              f"baseline/this {ratio:7.1f}x{note}")
    print(f"  ({args.rounds} rounds; machine after: {machine_info()['load']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
