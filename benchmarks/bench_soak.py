#!/usr/bin/env python3
"""The seeded random soak at scale (issue 27): the scenarios of tests/soak.py (pure functions
of the seed), run as a user's Monte Carlo would run them, with the invariants checked on
every run and the figures the issue asks for.

A benchmark script, not a test: it prints and never fails on its numbers.  Per model and
route: statuses (and the errors raised, by type), runs that break an invariant (with their
seeds), the largest ground-force power and held-row drift on any sample, the wall time per
run (median, p90, p99, max) and the resident memory before and after.

Usage:
    python3 benchmarks/bench_soak.py                                  # paper 1000, others 100, compiled core
    python3 benchmarks/bench_soak.py --models paper --runs 6000
    python3 benchmarks/bench_soak.py --models paper --routes cvodes --runs 300
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402

from tests.soak import check, scenario  # noqa: E402
from wmrgen import Options, Simulator  # noqa: E402
from wmrgen.base.errors import WmrgenError  # noqa: E402

MODELS = ("paper", "castor", "payload", "slope", "combined", "coulomb_static", "dc_motor", "unequal_wheels",
          "magic", "smooth", "skid_steer")


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def soak(model: str, route: str, runs: int, first: int) -> list[str]:
    sim = Simulator(ROOT / "generated" / model, Options(integrator=route))
    statuses: Counter = Counter()
    broken, times, power, drift = [], [], [], []
    rss0 = rss_mb()
    for seed in range(first, first + runs):
        sc = scenario(seed, sim.model)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = sim.run(x0=sc.x0, torques=sc.torques, t_end=sc.t_end, **sc.params)
        except WmrgenError as e:
            times.append(time.perf_counter() - t0)
            statuses[type(e).__name__] += 1
            broken.append(f"seed {seed} ({sc.start}): {type(e).__name__}: {str(e)[:160]}")
            continue
        times.append(time.perf_counter() - t0)
        statuses[r.status] += 1
        v = check(r, sc, sim.model)
        power.append(v.power_max)
        drift.append(v.drift_max)
        if not v.ok:
            broken.append(f"seed {seed} ({sc.start}): {'; '.join(v.problems)}")
    ms = np.array(times) * 1e3
    out = [f"{model} / {route}: {runs} runs (seeds {first}..{first + runs - 1})",
           "  statuses: " + ", ".join(f"{k} {n}" for k, n in sorted(statuses.items())),
           f"  broken: {len(broken)}",
           f"  largest ground-force power on a sample {max(power, default=0.0):.3g} W, "
           f"held-row drift {max(drift, default=0.0):.3g} m/s",
           f"  wall time per run: median {np.median(ms):.2f} ms, p90 {np.percentile(ms, 90):.2f}, "
           f"p99 {np.percentile(ms, 99):.2f}, max {ms.max():.1f} ms "
           f"(p99 / median {np.percentile(ms, 99) / np.median(ms):.1f})",
           f"  max RSS {rss0:.0f} MB before, {rss_mb():.0f} MB after"]
    out += [f"    {b}" for b in broken[:20]]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    ap.add_argument("--routes", nargs="+", default=["c"], choices=["c", "cvodes", "scipy"])
    ap.add_argument("--runs", type=int, default=None, help="runs per model (default: paper 1000, others 100)")
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    for k, v in machine_info().items():
        print(f"{k}: {v}")
    for route in args.routes:
        for model in args.models:
            n = args.runs if args.runs is not None else (1000 if model == "paper" else 100)
            print("\n".join(soak(model, route, n, args.first_seed)), flush=True)
    print("load after: load average %.2f %.2f %.2f" % os.getloadavg())


if __name__ == "__main__":
    main()
