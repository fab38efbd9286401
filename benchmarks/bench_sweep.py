#!/usr/bin/env python3
"""Throughput of wmrgen.sweep: the local engine on the batch route (and a Dask LocalCluster)
against a serial Simulator loop, measured in the same run.

A benchmark script, not a test: it prints numbers and never fails on them.

The scenario (issue 14's): Case II, T = 4 sin t on both wheels, 10 s, mu ~ U(0.05, 0.3)
(fixed seed), summaries only.  Rows:

  serial    (baseline) one wmrgen.Simulator in this process, the same runs one by one
            with Simulator.run (what a user's loop does; simulate_chunk's cost per run)
  simulate_chunk, one process
            the previous default chunk function (Simulator.run per run plus its summary:
            friction use, critical mu, ...) called in this process on chunks of the same runs
  batch_chunk, one process
            the default chunk function (wmrgen.sweep.worker.batch_chunk: the compiled
            core's batch route) called in this process on chunks of the sweep: one core,
            no engine, no storage
  local     wmrgen.sweep.run(..., workers=W) with the default chunk function: W spawned
            worker processes, chunks written to Parquet as they finish, merged at the end;
            the time includes starting the processes and their first Simulator (what a
            user waits for); "steady" subtracts the measured start-up
  dask      the same sweep on a distributed.LocalCluster of W single-threaded worker
            processes started beforehand (a cluster one connects to); timed the same way

The serial and chunk-function rows alternate with the engine rounds, so that foreign
load hits them alike; ratios are between medians.  The CPU time of every process involved
is printed as well (foreign load on a shared machine moves it much less than wall time).
Then the cost of the engines themselves per chunk: the same machinery with a chunk function
that simulates nothing (wmrgen.sweep.worker.null_chunk), K chunks of c runs, wall time / K,
for c = 1 and c = 1000 (a + b c: a per chunk, b per stored row); the chunk size that keeps
that cost under 1 % of a chunk's work follows from it and the measured cost of a run.

Usage:
    python3 benchmarks/bench_sweep.py            # about 4 minutes on the 2-core machine
    python3 benchmarks/bench_sweep.py --quick    # about 1.5 minutes, noisier
    python3 benchmarks/bench_sweep.py --no-dask  # the local engine only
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
from wmrgen.sweep import ChunkInput, Sweep, Uniform, chunk_size_for, run  # noqa: E402
from wmrgen.sweep.design import law_from_row  # noqa: E402
from wmrgen.sweep.runner import default_chunk_function  # noqa: E402
from wmrgen.sweep.worker import batch_chunk, null_chunk, simulate_chunk  # noqa: E402

MU = (0.05, 0.3)
TARGET = 5000.0  # issue 14: the local engine on the 2-core machine, 10 s Case II runs, summaries only
DASK_TARGET = 0.8  # issue 14: Dask LocalCluster with 2 workers at >= 80 % of the local engine


def design(n: int, seed: int = 2024) -> Sweep:
    return Sweep("paper", torque={"law": "sinusoid", "amplitude": 4.0, "omega": 1.0}, t_end=10.0,
                 random={"mu": Uniform(*MU)}, samples=n, seed=seed)


def serial(sw: Sweep, n: int, sim) -> tuple[float, float, int]:
    """Runs per second (wall, CPU) of one reused Simulator in this process over the first n
    runs of the sweep, and how many slipped."""
    s = sw.scenarios(0, n)
    laws = [law_from_row(sw.law, row) for row in s["torque"]]
    slipped = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wmrgen.WmrgenWarning)
        c0, t0 = time.process_time(), time.perf_counter()
        for i in range(n):
            slipped += sim.run(x0=s["x0"][i], torques=laws[i], t_end=float(s["t_end"][i]), p=s["p"][i]).slipped()
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return n / dt, n / dc, slipped


def chunk_input(sw: Sweep, lo: int, hi: int) -> ChunkInput:
    s = sw.scenarios(lo, hi)
    return ChunkInput(model=sw.model_ref, structure_hash=sw.structure_hash, version=wmrgen.__version__,
                      options=dict(sw.options), modes=tuple(sw.model.modes), torque_law=sw.law, run=s["run"],
                      p=s["p"], x0=s["x0"], torque=s["torque"], t_end=s["t_end"], trajectory=s["trajectory"])


def in_process(sw: Sweep, size: int, n: int, fn=batch_chunk) -> tuple[float, float, int]:
    """Runs per second (wall, CPU) of a chunk function in this process on the first n runs,
    in chunks of `size` (inputs built beforehand), and how many slipped."""
    inputs = [chunk_input(sw, lo, min(n, lo + size)) for lo in range(0, n, size)]
    c0, t0 = time.process_time(), time.perf_counter()
    outs = [fn(inp) for inp in inputs]
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return n / dt, n / dc, int(sum(np.isfinite(o.slip_onset).sum() for o in outs))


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
    table = res.summary(columns=["run", "status", "slipped", "n_switches", "critical_mu"])
    assert table.num_rows == sw.n_runs
    shutil.rmtree(out)
    return dt, table, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--runs", type=int, help="runs per sweep (default 20000, quick 8000)")
    ap.add_argument("--rounds", type=int, help="alternating rounds (default 3, quick 2)")
    ap.add_argument("--no-dask", action="store_true", help="leave out the Dask rows")
    args = ap.parse_args()
    import pyarrow
    n_serial, n_sweep, rounds = (200, 8000, 2) if args.quick else (400, 20000, 3)
    n_sweep = args.runs or n_sweep
    rounds = args.rounds or rounds
    W = args.workers
    use_dask = not args.no_dask
    if use_dask:
        import dask
        import distributed
    info = machine_info()
    print("# wmrgen sweep benchmark")
    for k, v in info.items():
        print(f"{k}: {v}")
    print(f"software: python {sys.version.split()[0]}, wmrgen {wmrgen.__version__}, numpy {np.__version__}, "
          f"pyarrow {pyarrow.__version__}"
          + (f", dask {dask.__version__}, distributed {distributed.__version__}" if use_dask else ""))
    print(f"scenario: Case II, T = 4 sin t both wheels, 10 s, mu ~ U{MU}, summaries only; {n_sweep} runs per "
          f"sweep; {W} workers")

    tmp = Path(tempfile.mkdtemp(prefix="wmrgen-bench-sweep-"))
    try:
        sw = design(n_sweep)
        fn = default_chunk_function(sw.options)
        print(f"default chunk function: {fn.__module__}.{fn.__name__} (declared "
              f"{fn.simulated_seconds_per_second:g} simulated s per s)")
        size = chunk_size_for(sw, W, fn)
        print(f"chunk size chosen by the runner for this sweep: {size} runs\n")
        sim = wmrgen.Simulator(sw.model, wmrgen.Options(**sw.options))
        sim.run(torques=wmrgen.Sinusoid(4.0, 1.0), t_end=10.0)  # build everything once
        batch_chunk(chunk_input(sw, 0, 4))

        cluster = client = None
        if use_dask:
            cluster = distributed.LocalCluster(n_workers=W, threads_per_worker=1, processes=True,
                                               dashboard_address=":0", silence_logs=50)
            client = distributed.Client(cluster)
            client.run(lambda: None)
        rows: dict[str, list] = {k: [] for k in ("serial", "serial_cpu", "simulate", "simulate_cpu", "chunk",
                                                 "chunk_cpu", "local", "local_cpu", "dask", "dask_cpu")}
        ref = None
        n_chunk = min(n_sweep, 4 * size)
        for r in range(rounds):
            order = ["serial", "simulate", "chunk", "local", "dask"]
            order = order if r % 2 == 0 else order[::-1]
            for name in order:
                if name == "serial":
                    w, c, slipped = serial(sw, n_serial, sim)
                    rows["serial"].append(w)
                    rows["serial_cpu"].append(c)
                    print(f"  round {r + 1} serial     : {w:8.1f} runs/s ({1e3 / c:.2f} ms CPU per run; "
                          f"{slipped}/{n_serial} slipped; load {os.getloadavg()[0]:.2f})")
                elif name == "simulate":
                    w, c, slipped = in_process(sw, n_serial // 2, n_serial, simulate_chunk)
                    rows["simulate"].append(w)
                    rows["simulate_cpu"].append(c)
                    print(f"  round {r + 1} simulate_chunk: {w:5.1f} runs/s on one core ({1e3 / c:.3f} ms CPU per "
                          f"run; {slipped}/{n_serial} slipped; load {os.getloadavg()[0]:.2f})")
                elif name == "chunk":
                    w, c, slipped = in_process(sw, size, n_chunk)
                    rows["chunk"].append(w)
                    rows["chunk_cpu"].append(c)
                    print(f"  round {r + 1} batch_chunk: {w:8.1f} runs/s on one core ({1e3 / c:.3f} ms CPU per run; "
                          f"{slipped}/{n_chunk} slipped; load {os.getloadavg()[0]:.2f})")
                elif name == "local" or client is not None:
                    kw = {"workers": W} if name == "local" else {"client": client}
                    dt, table, cpu = timed_run(sw, tmp, **kw)
                    rows[name].append(sw.n_runs / dt)
                    rows[f"{name}_cpu"].append(sw.n_runs / cpu)
                    ref = table if ref is None else ref
                    assert table.equals(ref), "the engines disagree"
                    print(f"  round {r + 1} {name:11s}: {sw.n_runs / dt:8.1f} runs/s ({dt:.2f} s; "
                          f"{1e3 * cpu / sw.n_runs:.3f} ms CPU per run, all processes; load {os.getloadavg()[0]:.2f})")
        med = {k: statistics.median(v) for k, v in rows.items() if v}
        t_start = _pool_start(W)
        steady = sw.n_runs / max(sw.n_runs / med["local"] - t_start, 1e-9)
        print(f"\nserial baseline (Simulator.run loop, one core): {med['serial']:8.1f} runs/s median; "
              f"{1e3 / med['serial_cpu']:.2f} ms CPU per run")
        print(f"simulate_chunk in one process (one core)      : {med['simulate']:8.1f} runs/s median; "
              f"{med['simulate'] / med['serial']:.2f} x serial; {1e3 / med['simulate_cpu']:.3f} ms CPU per run")
        print(f"batch_chunk in one process (one core)         : {med['chunk']:8.1f} runs/s median; "
              f"{med['chunk'] / med['serial']:.1f} x serial, {med['chunk'] / med['simulate']:.1f} x simulate_chunk; "
              f"{1e3 / med['chunk_cpu']:.3f} ms CPU per run")
        print(f"local engine ({W} processes, batch route)      : {med['local']:8.1f} runs/s median, best "
              f"{max(rows['local']):.1f}; {med['local'] / med['serial']:.1f} x serial")
        print(f"  without its start-up ({t_start:.2f} s for {W} processes and their first Simulator): about "
              f"{steady:.0f} runs/s")
        print(f"  CPU per run, all processes: {1e3 / med['local_cpu']:.3f} ms; on {W} idle cores that is about "
              f"{W * med['local_cpu']:.0f} runs/s")
        if rows["dask"]:
            print(f"dask LocalCluster ({W} workers)                : {med['dask']:8.1f} runs/s median, best "
                  f"{max(rows['dask']):.1f}; {med['dask'] / med['local']:.1%} of local (target >= "
                  f"{DASK_TARGET:.0%}); CPU {1e3 / med['dask_cpu']:.3f} ms per run")
        print(f"issue target: local >= {TARGET:.0f} runs/s: {'met' if med['local'] >= TARGET else 'not met'} "
              f"({med['local'] / TARGET:.0%} of it as measured; {steady / TARGET:.0%} without start-up; "
              f"{W * med['local_cpu'] / TARGET:.0%} from the CPU time on idle cores)")

        # -- cost per chunk -----------------------------------------------------------------
        print("\ncost of the engine per chunk (null chunk function: no simulation), wall time / chunk:")
        cost = {}
        engines = [("local", {"workers": W})] + ([("dask", {"client": client})] if client is not None else [])
        for c, k in ((1, 200 if args.quick else 400), (1000, 40 if args.quick else 80)):
            nsw = design(c * k, seed=7)
            for name, kw in engines:
                dt, _, _ = timed_run(nsw, tmp, chunk_size=c, chunk_function=null_chunk, **kw)
                cost[(name, c)] = dt / k
                print(f"  {name:5s} c = {c:4d}: {1e3 * dt / k:7.2f} ms per chunk ({k} chunks, {dt:.2f} s)")
        print(f"  (local engine: starting {W} processes and their first Simulator: {t_start:.2f} s, in the "
              f"local rows above)")
        per_run = 1.0 / med["chunk"]
        for name, _ in engines:
            b = (cost[(name, 1000)] - cost[(name, 1)]) / 999
            a = cost[(name, 1)] - b
            need = a / (0.01 * per_run * W - b) if 0.01 * per_run * W > b else math.inf
            print(f"  {name:5s}: a = {1e3 * a:.2f} ms per chunk + b = {1e6 * b:.1f} us per row; chunks "
                  f">= {need:.0f} runs keep it under 1 % at {1e3 * per_run:.3f} ms per run on {W} workers"
                  if math.isfinite(need) else
                  f"  {name:5s}: a = {1e3 * a:.2f} ms per chunk + b = {1e6 * b:.1f} us per row: the per-row cost "
                  f"alone is more than 1 % of a run")
        if client is not None:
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
    dt = time.perf_counter() - t0 - WARM_SLEEP
    eng.close()
    return dt


WARM_SLEEP = 0.2


def _warm(_):
    time.sleep(WARM_SLEEP)  # keep each worker busy so that every process takes one (subtracted above)
    wmrgen.Simulator("paper", wmrgen.Options(**design(1).options)).run(torques=wmrgen.Sinusoid(4.0, 1.0), t_end=0.1)
    return os.getpid()


if __name__ == "__main__":
    sys.exit(main())
