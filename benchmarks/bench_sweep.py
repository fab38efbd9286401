#!/usr/bin/env python3
"""Throughput of wmrgen.sweep: the local engine and a Dask LocalCluster against a serial loop.

A benchmark script, not a test: it prints numbers and never fails on them.

The scenario (the issue's): Case II, T = 4 sin t on both wheels, 10 s, mu ~ U(0.05, 0.3)
(fixed seed), summaries only.  Rows:

  serial    (baseline) one wmrgen.Simulator in this process, the same runs one by one
            (the chunk function's loop without any engine, storage or process)
  local     wmrgen.sweep.run(..., workers=W): W spawned worker processes, chunks written
            to Parquet as they finish, merged at the end; the time includes starting the
            processes and their first Simulator (what a user waits for)
  dask      the same sweep on a distributed.LocalCluster of W single-threaded worker
            processes started beforehand (a cluster one connects to); timed the same way

Local and Dask are timed in alternating rounds so that foreign load hits both alike; the
ratio dask / local is taken on the medians.  Then the cost of the engines themselves, per
chunk: the same machinery with a chunk function that simulates nothing
(wmrgen.sweep.worker.null_chunk), K chunks of c runs, wall time / K, for c = 1 and
c = 1000 (a + b c: a per chunk, b per stored row); the chunk size that keeps that cost
under 1 % of a chunk's work follows from it and the measured cost of a run.

Usage:
    python3 benchmarks/bench_sweep.py            # about 3 minutes on the 2-core machine
    python3 benchmarks/bench_sweep.py --quick    # about 1 minute, noisier
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402

import wmrgen  # noqa: E402
from wmrgen.sweep import Sweep, Uniform, chunk_size_for, run  # noqa: E402
from wmrgen.sweep.design import law_from_row  # noqa: E402
from wmrgen.sweep.worker import null_chunk, simulate_chunk  # noqa: E402

MU = (0.05, 0.3)


def design(n: int, seed: int = 2024) -> Sweep:
    return Sweep("paper", torque={"law": "sinusoid", "amplitude": 4.0, "omega": 1.0}, t_end=10.0,
                 random={"mu": Uniform(*MU)}, samples=n, seed=seed)


def serial(sw: Sweep, n: int) -> tuple[float, int]:
    """Runs per second of one reused Simulator in this process over the first n runs of the
    sweep, and how many slipped."""
    sim = wmrgen.Simulator(sw.model, wmrgen.Options(**sw.options))
    s = sw.scenarios(0, n)
    laws = [law_from_row(sw.law, row) for row in s["torque"]]
    sim.run(x0=s["x0"][0], torques=laws[0], t_end=10.0, p=s["p"][0])  # build everything once
    slipped = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wmrgen.WmrgenWarning)
        t0 = time.perf_counter()
        for i in range(n):
            slipped += sim.run(x0=s["x0"][i], torques=laws[i], t_end=float(s["t_end"][i]), p=s["p"][i]).slipped()
        dt = time.perf_counter() - t0
    return n / dt, slipped


def cpu_now(client=None) -> float:
    """CPU seconds used so far by this process (client, and for a LocalCluster the scheduler
    and nannies), its reaped children (the local engine's workers, after shutdown) and, with
    a client, the Dask worker processes."""
    import psutil
    t = time.process_time() + sum(resource.getrusage(resource.RUSAGE_CHILDREN)[:2])
    if client is not None:
        for pid in client.run(os.getpid).values():
            c = psutil.Process(pid).cpu_times()
            t += c.user + c.system
    return t


def timed_run(sw, tmp: Path, **kw) -> tuple[float, object, float]:
    """Wall time, the summary table and the CPU seconds of the whole sweep."""
    out = tmp / f"out-{time.monotonic_ns()}"
    c0 = cpu_now(kw.get("client"))
    t0 = time.perf_counter()
    res = run(sw, out, progress=False, **kw)
    dt = time.perf_counter() - t0
    cpu = cpu_now(kw.get("client")) - c0
    table = res.summary(columns=["run", "status", "slipped"])
    assert table.num_rows == sw.n_runs
    shutil.rmtree(out)
    return dt, table, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rounds", type=int, help="alternating local/dask rounds (default 3, quick 2)")
    args = ap.parse_args()
    import dask
    import distributed
    import pyarrow
    n_serial, n_sweep, rounds = (300, 1000, 2) if args.quick else (800, 3000, 3)
    rounds = args.rounds or rounds
    W = args.workers
    info = machine_info()
    print("# wmrgen sweep benchmark")
    for k, v in info.items():
        print(f"{k}: {v}")
    print(f"software: python {sys.version.split()[0]}, wmrgen {wmrgen.__version__}, numpy {np.__version__}, "
          f"dask {dask.__version__}, distributed {distributed.__version__}, pyarrow {pyarrow.__version__}")
    print(f"scenario: Case II, T = 4 sin t both wheels, 10 s, mu ~ U{MU}, summaries only; {W} workers\n")

    tmp = Path(tempfile.mkdtemp(prefix="wmrgen-bench-sweep-"))
    try:
        sw = design(n_sweep)
        # -- baseline ------------------------------------------------------------------
        c0 = time.process_time()
        rate_serial, slipped = serial(sw, n_serial)  # the first runs of the same sweep
        per_run = 1.0 / rate_serial
        per_run_cpu = (time.process_time() - c0) / (n_serial + 1)
        print(f"serial (baseline): {rate_serial:7.1f} runs/s on one core ({slipped}/{n_serial} slipped); "
              f"{1e3 * per_run:.2f} ms per run")
        size = chunk_size_for(sw, W, simulate_chunk)
        print(f"chunk size chosen by the runner for this sweep: {size} runs\n")

        # -- engines, alternating ---------------------------------------------------------
        cluster = distributed.LocalCluster(n_workers=W, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=50)
        client = distributed.Client(cluster)
        client.run(lambda: None)
        local_t, dask_t, local_c, dask_c = [], [], [], []
        ref = None
        for r in range(rounds):
            for name in (("local", "dask") if r % 2 == 0 else ("dask", "local")):
                if name == "local":
                    dt, table, cpu = timed_run(sw, tmp, workers=W)
                    local_t.append(dt)
                    local_c.append(cpu)
                else:
                    dt, table, cpu = timed_run(sw, tmp, client=client)
                    dask_t.append(dt)
                    dask_c.append(cpu)
                ref = table if ref is None else ref
                assert table.equals(ref), "the engines disagree"
                print(f"  round {r + 1} {name:5s}: {sw.n_runs / dt:7.1f} runs/s ({dt:.2f} s; "
                      f"{1e3 * cpu / sw.n_runs:.2f} ms CPU per run; load average {os.getloadavg()[0]:.2f})")
        t_local, t_dask = statistics.median(local_t), statistics.median(dask_t)
        r_local, r_dask = sw.n_runs / t_local, sw.n_runs / t_dask
        print(f"\nlocal engine ({W} processes): {r_local:7.1f} runs/s median, best {sw.n_runs / min(local_t):.1f}; "
              f"{r_local / rate_serial:.2f} x serial")
        print(f"dask LocalCluster ({W} workers): {r_dask:7.1f} runs/s median, best {sw.n_runs / min(dask_t):.1f}; "
              f"{r_dask / r_local:.1%} of local (target >= 80 %)")
        c_local, c_dask = statistics.median(local_c) / sw.n_runs, statistics.median(dask_c) / sw.n_runs
        print(f"CPU per run, all processes (robust to foreign load): serial {1e3 * per_run_cpu:.2f} ms, "
              f"local {1e3 * c_local:.2f} ms, dask {1e3 * c_dask:.2f} ms; on {W} idle cores that is "
              f"{W / c_local:.0f} (local) and {W / c_dask:.0f} (dask) runs/s, dask/local {c_local / c_dask:.1%}")
        print(f"issue target: local >= 5000 runs/s: {'met' if r_local >= 5000 else 'not met'} "
              f"({r_local / 5000:.1%} of it; needs the batch core)")

        # -- cost per chunk -----------------------------------------------------------------
        print("\ncost of the engine per chunk (null chunk function: no simulation), wall time / chunk:")
        rows = {}
        for c, k in ((1, 200 if args.quick else 400), (1000, 40 if args.quick else 80)):
            nsw = design(c * k, seed=7)
            for name, kw in (("local", {"workers": W}), ("dask", {"client": client})):
                dt, _, _ = timed_run(nsw, tmp, chunk_size=c, chunk_function=null_chunk, **kw)
                # the local engine's process start is a one-off, not a per-chunk cost
                rows[(name, c)] = dt / k
                print(f"  {name:5s} c = {c:4d}: {1e3 * dt / k:7.2f} ms per chunk ({k} chunks, {dt:.2f} s)")
        t_start = _pool_start(W)
        print(f"  (local engine: starting {W} processes and their first Simulator: {t_start:.2f} s, in the "
              f"local rows above)")
        for name in ("local", "dask"):
            b = (rows[(name, 1000)] - rows[(name, 1)]) / 999
            a = rows[(name, 1)] - b
            need = a / (0.01 * per_run * W - b) if 0.01 * per_run * W > b else math.inf
            print(f"  {name:5s}: a = {1e3 * a:.2f} ms per chunk + b = {1e6 * b:.1f} us per row; chunks "
                  f">= {math.ceil(need)} runs keep it under 1 % at {1e3 * per_run:.2f} ms per run on {W} workers")
        client.close()
        cluster.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _pool_start(W: int) -> float:
    """Wall time until W fresh worker processes have each built a Simulator."""
    from wmrgen.sweep.engines import LocalEngine
    t0 = time.perf_counter()
    eng = LocalEngine(W)
    futs = [eng.submit(_warm, None) for _ in range(W)]
    for f in futs:
        f.result()
    dt = time.perf_counter() - t0
    eng.close()
    return dt


def _warm(_):
    time.sleep(0.2)  # keep each worker busy so that every process takes one
    wmrgen.Simulator("paper", wmrgen.Options(**design(1).options)).run(torques=wmrgen.Sinusoid(4.0, 1.0), t_end=0.1)
    return os.getpid()


if __name__ == "__main__":
    sys.exit(main())
