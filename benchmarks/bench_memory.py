#!/usr/bin/env python3
"""Memory over many runs in one process (issue 27 item 4: "no memory growth over 10,000 runs").

A benchmark script, not a test: it prints and never fails on its numbers.  N seeded random
scenarios of tests/soak.py (pure functions of the seed) are run through one reused
Simulator per route (and, with --rows one fresh, through a new Simulator per run as a second row),
each with its t_end cut to --t-end so that 10,000 runs fit in minutes.  After a warm-up
the process's resident set size (RSS, now, not the peak) is sampled every K runs, each
sample after gc.collect(); per route it prints the RSS at the end of the warm-up and at the
end, the growth per 1,000 runs (the least-squares slope over the samples), the peak RSS
of the samples, glibc's mallinfo2 (the bytes malloc handed out and did not get back, and the
bytes it holds: a growth of the first is a leak, of the second alone the heap's high-water mark),
and the live Python objects at both ends (a growth there is on the Python side; a growth of the
RSS alone is native: CasADi, the core, the allocator).  With
--tracemalloc the Python allocations are traced too and the lines that grew most printed
(slow: for finding a source, not for the figures).

Usage:
    python3 benchmarks/bench_memory.py                                     # c and cvodes, 10,000 runs each
    python3 benchmarks/bench_memory.py --routes c --runs 10000 --rows one fresh
    python3 benchmarks/bench_memory.py --routes cvodes --runs 2000 --t-end 0.2
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402

from tests.soak import scenario  # noqa: E402
from wmrgen import Options, Simulator  # noqa: E402
from wmrgen.base.errors import WmrgenError  # noqa: E402

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb() -> float:
    """The resident set size now [MB] (psutil if installed, else /proc/self/statm)."""
    try:
        import psutil
        return float(psutil.Process().memory_info().rss) / 2**20
    except ImportError:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * _PAGE / 2**20


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]


def _libc():
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = _Mallinfo2
        libc.malloc_trim.argtypes = [ctypes.c_size_t]
        return libc
    except (OSError, AttributeError):  # not glibc, or a glibc before 2.33
        return None


_LIBC = _libc()


def heap_mb() -> tuple[float, float]:
    """glibc's mallinfo2 [MB] (nan without it): the bytes malloc has handed out and not had back
    (uordblks + hblkhd: unlike the RSS, not the freed memory malloc keeps), and the bytes it
    holds from the system (arena + hblkhd: in use, free, and the holes between)."""
    if _LIBC is None:
        return float("nan"), float("nan")
    m = _LIBC.mallinfo2()
    return (m.uordblks + m.hblkhd) / 2**20, (m.arena + m.hblkhd) / 2**20


def sample(trim: bool) -> tuple[float, tuple[float, float], int]:
    gc.collect()
    if trim and _LIBC is not None:
        _LIBC.malloc_trim(0)
    return rss_mb(), heap_mb(), len(gc.get_objects())


def slope_per_1000(x: list[int], y: list[float]) -> float:
    return float(np.polyfit(np.array(x, float), np.array(y), 1)[0]) * 1000 if len(x) >= 2 else float("nan")


def soak(model: str, route: str, runs: int, warmup: int, every: int, t_end: float, fresh: bool,
         trace: bool, trim: bool, show: bool) -> list[str]:
    folder = ROOT / "generated" / model
    options = Options(integrator=route)
    sim = Simulator(folder, options)
    statuses: dict[str, int] = {}
    xs, rss, heap, held, objs = [], [], [], [], []
    snap0 = None
    started = time.perf_counter()
    for k in range(runs):
        if fresh:
            sim = Simulator(folder, options)
        sc = scenario(k, sim.model)
        r = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = sim.run(x0=sc.x0, torques=sc.torques, t_end=min(t_end, sc.t_end), **sc.params)
            r.data["power"]  # the fields are computed on first use: use them, as a user would
            statuses[r.status] = statuses.get(r.status, 0) + 1
        except WmrgenError as e:
            statuses[type(e).__name__] = statuses.get(type(e).__name__, 0) + 1
        del r
        done = k + 1
        if (done >= warmup and (done - warmup) % every == 0) or done == runs:
            m, hp, n = sample(trim)
            xs.append(done)
            rss.append(m)
            heap.append(hp[0])
            held.append(hp[1])
            objs.append(n)
            if show:
                print(f"    {route} run {done}: RSS {m:.1f} MB, malloc'd {hp[0]:.1f} MB, malloc holds {hp[1]:.1f} MB, "
                      f"{n:,} Python objects, {time.perf_counter() - started:.0f} s", flush=True)
            if trace and done == warmup:
                snap0 = tracemalloc.take_snapshot()
    wall = time.perf_counter() - started
    row = "fresh Simulator per run" if fresh else "one Simulator"
    out = [f"{model} / {route} / {row}: {runs} runs (seeds 0..{runs - 1}, t_end = min(scenario's, {t_end:g} s)) "
           f"in {wall:.0f} s ({wall / runs * 1e3:.1f} ms per run)",
           "  statuses: " + ", ".join(f"{k} {n}" for k, n in sorted(statuses.items())),
           f"  RSS after {xs[0]} runs (warm-up) {rss[0]:.1f} MB, at the end {rss[-1]:.1f} MB, "
           f"growth {slope_per_1000(xs, rss):+.2f} MB per 1,000 runs (least squares over {len(xs)} samples), "
           f"peak {max(rss):.1f} MB",
           f"  malloc'd and not freed {heap[0]:.1f} MB after the warm-up, {heap[-1]:.1f} MB at the end, growth "
           f"{slope_per_1000(xs, heap):+.2f} MB per 1,000 runs; malloc holds {held[0]:.1f} MB, then {held[-1]:.1f} MB "
           f"({slope_per_1000(xs, held):+.2f} MB per 1,000 runs)",
           f"  live Python objects {objs[0]:,} after the warm-up, {objs[-1]:,} at the end"]
    if trace and snap0 is not None:
        top = tracemalloc.take_snapshot().compare_to(snap0, "lineno")[:8]
        out.append("  Python allocations that grew most since the warm-up (tracemalloc):")
        out += [f"    {s}" for s in top]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="paper")
    ap.add_argument("--routes", nargs="+", default=["c", "cvodes"], choices=["c", "cvodes", "scipy"])
    ap.add_argument("--runs", type=int, default=10_000, help="runs per route (default 10,000)")
    ap.add_argument("--t-end", type=float, default=0.2, help="each run's t_end cut to this [s] (default 0.2)")
    ap.add_argument("--warmup", type=int, default=None, help="runs before the first sample (default runs / 10)")
    ap.add_argument("--every", type=int, default=None, help="runs between samples (default (runs - warm-up) / 50)")
    ap.add_argument("--rows", nargs="+", default=["one"], choices=["one", "fresh"],
                    help="one: one Simulator for every run (default); fresh: a new Simulator per run")
    ap.add_argument("--tracemalloc", action="store_true", help="trace Python allocations (slow)")
    ap.add_argument("--trim", action="store_true", help="malloc_trim(0) before each sample (glibc): the RSS "
                    "without the freed memory malloc keeps")
    ap.add_argument("--show-samples", action="store_true", help="print every sample as it is taken")
    args = ap.parse_args()
    warmup = args.warmup if args.warmup is not None else max(1, args.runs // 10)
    every = args.every if args.every is not None else max(1, (args.runs - warmup) // 50)
    for k, v in machine_info().items():
        print(f"{k}: {v}")
    print(f"command: {' '.join([os.path.basename(sys.argv[0]), *sys.argv[1:]])}; warm-up {warmup} runs, "
          f"a sample every {every} runs")
    if args.tracemalloc:
        tracemalloc.start(12)
    for route in args.routes:
        for fresh in (row == "fresh" for row in args.rows):
            print("\n".join(soak(args.model, route, args.runs, warmup, every, args.t_end, fresh, args.tracemalloc,
                             args.trim, args.show_samples)),
                  flush=True)
    print("load after: load average %.2f %.2f %.2f" % os.getloadavg())


if __name__ == "__main__":
    main()
