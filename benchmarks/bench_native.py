#!/usr/bin/env python3
"""Does -march=native still pay for the compiled core?  Against -O2 and -O3 without it, in the same run.

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

The paper model's core (wmrgen/sim/core.py compiles generated/paper/c) is built with each
flag set into a temporary cache, loaded, and timed on the same work: the stick-slip cycles
(T = 4 sin t, mu = 0.1, 10 s: six switches) and Case III (T = 3, 5 N m, mu = 0.7, 10 s),
one Simulator.run each, plus a batch of 200 Case II runs with mu ~ U(0.05, 0.3) (fixed seed,
summaries only, one thread).  Each figure is the best of --repeat rounds (default 7).  The
results of every flag set are compared with those of -O2 bit for bit (final states, switch
times): a flag that changes them must not be used, whatever it gains.

Usage:
    python3 benchmarks/bench_native.py [--repeat 7] [--model paper]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402

from wmrgen.model import Model  # noqa: E402
from wmrgen.sim import Options, Simulator, core  # noqa: E402
from wmrgen.torques import Constant, Sinusoid  # noqa: E402

FLAG_SETS = {
    "-O2": ("-O2",),
    "-O3 -fno-math-errno": ("-O3", "-fno-math-errno"),
    "-O2 -fno-math-errno": ("-O2", "-fno-math-errno"),
    "-O3 -fno-math-errno -march=native": ("-O3", "-fno-math-errno", "-march=native"),
    "-O2 -march=native": ("-O2", "-march=native"),
}


def work(sim: Simulator, P: np.ndarray):
    """The timed work and its results (for the bitwise comparison)."""
    a = sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=0.1)
    b = sim.run(torques=Constant(3.0, 5.0), t_end=10.0, mu=0.7)
    c = sim.run_batch(P, Sinusoid(4.0), 10.0, threads=1)
    return (a.x[-1].copy(), [s.time for s in a.switches], b.x[-1].copy(), np.asarray(c["x"]).copy(),
            np.asarray(c["n_switches"]).copy())


def timed(fn, repeat: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--model", default="paper")
    args = ap.parse_args()
    info = machine_info()
    for k, v in info.items():
        print(f"{k:6s} {v}")
    model = Model(args.model)
    print(f"model  {model.name}; compiler {core.host_compiler()}; best of {args.repeat}")
    rng = np.random.default_rng(0)
    P = np.array([model.parameters(mu=m) for m in rng.uniform(0.05, 0.3, 200)])
    sims, builds = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WMRGEN_CACHE"] = tmp
        for name, flags in FLAG_SETS.items():
            t0 = time.perf_counter()
            path = core.build(model, flags=flags)
            builds[name] = time.perf_counter() - t0
            sim = Simulator(model.name, Options(integrator="c"))
            sim._core = core.Core(path, sim.model)
            sims[name] = sim
        ref = work(sims["-O2"], P)
        best = {}
        # interleaved rounds: each flag set sees the same machine load
        rounds = {name: [] for name in FLAG_SETS}
        for _ in range(args.repeat):
            for name, sim in sims.items():
                rounds[name].append(timed(lambda sim=sim: work(sim, P), 1)[0])
        for name in FLAG_SETS:
            best[name] = min(rounds[name])
        print(f"\n{'flags':38s} {'build [s]':>9s} {'best [ms]':>10s} {'vs -O2':>7s} {'vs -O3':>7s}  "
              "same results as -O2")
        o3 = best["-O3 -fno-math-errno"]
        for name in FLAG_SETS:
            got = work(sims[name], P)
            same = (np.array_equal(got[0], ref[0]) and got[1] == ref[1] and np.array_equal(got[2], ref[2])
                    and np.array_equal(got[3], ref[3]) and np.array_equal(got[4], ref[4]))
            diff = max(float(np.max(np.abs(got[0] - ref[0]))), float(np.max(np.abs(got[3] - ref[3]))))
            print(f"{name:38s} {builds[name]:9.1f} {1e3 * best[name]:10.1f} {best[name] / best['-O2']:7.3f} "
                  f"{best[name] / o3:7.3f}  {'yes' if same else f'no (max |dx| {diff:.3g})'}")
        print("\n(ratios are time / time of the baseline: below 1 is faster)")
        print("rounds [ms]: " + "; ".join(f"{n}: " + ", ".join(f"{1e3 * t:.0f}" for t in rounds[n]) for n in FLAG_SETS))


if __name__ == "__main__":
    main()
