"""Running a sweep: chunks to an engine, results to the folder, nothing lost.

The runner owns the loop; engines only run chunk functions.  For each finished piece it
checks the output against the contract; when a chunk's pieces cover it, the chunk is
written (one atomic Parquet part).  A piece whose worker died is computed again, alone
(nothing else in flight, so that a death is its own); one that kills its worker alone is
split in halves until the run that does it is alone, and that run is recorded with status
"crashed".  Innocent pieces that were in flight with it are never blamed.  Any other
exception from a chunk function (the model missing on a worker, a worker of another
version, a bug) stops the sweep with one line: the finished chunks stay, and running the
same sweep again resumes.
"""

from __future__ import annotations

import math
import queue
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError, SweepError
from .chunk import CRASHED, FAILED, ChunkInput, concat_outputs, empty_output, to_table, trajectory_table
from .design import Sweep
from .engines import DaskEngine, InlineEngine, LocalEngine
from .progress import Progress
from .store import Store, SweepResult, check_folder

# A chunk should take about this long on one worker: long against the engine's cost per
# chunk (measured by benchmarks/bench_sweep.py: a few ms locally and on Dask, so <= 1 %),
# short enough that an interrupted sweep loses little and the last chunks balance.
TARGET_CHUNK_SECONDS = 1.0
MAX_CHUNK = 100_000
SUSPICION_LIMIT = 2  # local engine: a single run is "crashed" after its worker died this often with it alone


@dataclass
class _Task:
    chunk: int
    lo: int
    hi: int
    alone: bool = False  # runs with nothing else in flight (it was in flight when a worker died)
    deaths: int = 0      # deaths of its worker while it ran alone


def chunk_size_for(sweep: Sweep, slots: int, chunk_function) -> int:
    """Runs per chunk: TARGET_CHUNK_SECONDS of work at the chunk function's declared speed
    (``chunk_function.simulated_seconds_per_second``, simulated seconds per wall second on one
    worker), but at least 4 chunks per worker slot so that the work balances."""
    rate = float(getattr(chunk_function, "simulated_seconds_per_second", 2000.0))
    t_end = float(np.mean(sweep.inputs()["t_end"])) if "t_end" in sweep.axes else sweep.t_end
    per_run = max(t_end / rate, 1e-9)
    size = math.ceil(TARGET_CHUNK_SECONDS / per_run)
    balance = math.ceil(sweep.n_runs / (4 * max(1, slots)))
    return int(max(1, min(size, balance, MAX_CHUNK)))


def default_chunk_function(options: dict | None = None):
    """The chunk function a sweep with these options runs on by default: batch_chunk (the
    compiled core's batch route) where a C compiler exists and the integrator is the
    compiled core ("c" or "auto"), else simulate_chunk (wmrgen.Simulator, run by run)."""
    from ..sim import core
    from .worker import batch_chunk, batch_route, simulate_chunk
    return batch_chunk if core.available() and batch_route(dict(options or {})) else simulate_chunk


def run(sweep, out, *, client=None, dask: str | None = None, workers: int | None = None,
        chunk_size: int | None = None, progress: bool | None = None, chunk_function=None,
        engine: str | None = None, dask_timeout: float = 10.0, log=None) -> SweepResult:
    """Run (or resume) a sweep into the folder ``out``; returns its SweepResult.

    The arguments::

        sweep           a Sweep, or the path of a sweep TOML file
        out             the output folder: new, empty, or holding this same sweep (then only the
                        chunks not yet on disk run); a folder with anything else is refused
        client / dask   a dask.distributed Client, or a scheduler address ('tcp://host:8786', or
                        'local' for a LocalCluster of this machine's cores); default: local processes
        workers         local worker processes (default: every core)
        chunk_size      runs per chunk (default: chunk_size_for; a resumed sweep keeps its own)
        progress        a progress line on stderr (default: only when stderr is a terminal)
        chunk_function  f(ChunkInput) -> ChunkOutput, importable by the workers (default:
                        default_chunk_function(sweep.options): wmrgen.sweep.worker.batch_chunk where
                        a C compiler exists, else wmrgen.sweep.worker.simulate_chunk)
        engine          'inline' runs the chunks in this process (no workers)
        log             called with the start line (default: printed on stderr when progress is on)

    Everything is checked before the first run: the sweep, the folder, the scheduler."""
    started = time.perf_counter()
    if isinstance(sweep, (str, Path)):
        sweep = Sweep.from_toml(sweep)
    if not isinstance(sweep, Sweep):
        raise InputError(f"sweep must be a wmrgen.sweep.Sweep or a TOML file, got {type(sweep).__name__}")
    if client is not None and dask is not None:
        raise InputError("give a Dask client or a scheduler address, not both")
    if engine not in (None, "inline", "local", "dask"):
        raise InputError(f"engine must be 'inline', 'local' or 'dask', got {engine!r}")
    if engine in ("inline", "local") and (client is not None or dask is not None):
        raise InputError(f"engine {engine!r} runs on this machine: leave out the Dask client or address")
    if workers is not None and (client is not None or dask is not None or engine == "dask"):
        raise InputError("workers sets the local processes; a Dask cluster has its own workers")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, int)
                                   or chunk_size < 1):
        raise InputError(f"chunk size must be a positive whole number, got {chunk_size!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers must be a positive whole number, got {workers!r}")
    folder = Path(out)
    ident = check_folder(folder, sweep)  # refuse another sweep's folder before connecting anywhere
    requested = chunk_size if chunk_size is not None else sweep.chunk_size
    if ident is not None and requested is not None and requested != int(ident["chunk_size"]):
        raise InputError(f"--out {folder} was started with chunk size {ident['chunk_size']}: resume with the "
                         f"same one (or leave it out)")
    fn = chunk_function or default_chunk_function(sweep.options)
    if ident is not None and ident.get("complete") and SweepResult(folder).complete:  # (its hashes checked)
        return SweepResult(folder, elapsed=time.perf_counter() - started, ran=0)

    eng: DaskEngine | InlineEngine | LocalEngine
    if client is not None or dask is not None or engine == "dask":
        eng = DaskEngine(client=client, address=dask, timeout=dask_timeout)
    elif engine == "inline":
        eng = InlineEngine()
    else:
        eng = LocalEngine(workers)
    interrupted = True
    try:
        size = requested or (int(ident["chunk_size"]) if ident else chunk_size_for(sweep, eng.slots, fn))
        store = Store(folder, sweep, size)
        try:
            ran = _drive(sweep, store, eng, fn, progress, log)
        finally:
            store.close()
        interrupted = False
    finally:
        eng.close(cancel=interrupted)
    return SweepResult(folder, elapsed=time.perf_counter() - started, ran=ran)


def _drive(sweep: Sweep, store: Store, eng, fn, progress, log) -> int:
    import wmrgen
    done = store.done_chunks()
    todo = deque(_Task(c, *store.bounds(c)) for c in range(store.n_chunks) if c not in done)
    already = sweep.n_runs - sum(t.hi - t.lo for t in todo)
    if progress is None:
        progress = sys.stderr.isatty()
    bar = Progress(sweep.n_runs, already, enabled=bool(progress))
    say = log or (lambda text: print(text, file=sys.stderr) if progress else None)
    say(f"sweep {sweep.hash}: {sweep.describe()}; {store.n_chunks} chunks of {store.chunk_size} runs on "
        f"{eng.describe()}" + (f"; resuming: {len(done)} of {store.n_chunks} chunks done" if done else ""))
    modes = tuple(sweep.model.modes)
    base = {"model": sweep.model_ref, "structure_hash": sweep.structure_hash, "version": wmrgen.__version__,
            "options": dict(sweep.options), "modes": modes, "torque_law": sweep.law}
    pieces: dict[int, list] = {}
    missing: dict[int, int] = {t.chunk: t.hi - t.lo for t in todo}
    inflight: dict = {}
    suspects: deque = deque()
    finished: queue.Queue = queue.Queue()
    generation = [0]
    ran = 0

    def make_input(task: _Task) -> ChunkInput:
        s = sweep.scenarios(task.lo, task.hi)
        return ChunkInput(run=s["run"], p=s["p"], x0=s["x0"], torque=s["torque"], t_end=s["t_end"],
                          trajectory=s["trajectory"], **base)

    def add_piece(task: _Task, out) -> None:
        nonlocal ran
        pieces.setdefault(task.chunk, []).append((task.lo, out))
        missing[task.chunk] -= task.hi - task.lo
        ran += task.hi - task.lo
        bar.add(task.hi - task.lo, int(np.sum((out.status == FAILED) | (out.status == CRASHED))))
        if missing[task.chunk] == 0:
            parts = [o for _, o in sorted(pieces.pop(task.chunk), key=lambda p: p[0])]
            whole = concat_outputs(parts)
            lo, hi = store.bounds(task.chunk)
            table = to_table(whole, sweep.inputs(lo, hi), modes, store.metadata)
            traj = trajectory_table(whole.trajectories, modes, store.metadata) if whole.trajectories else None
            store.write_chunk(task.chunk, table, traj)

    def submit(task: _Task) -> None:
        inp = make_input(task)
        try:
            fut = eng.submit(fn, inp)
        except eng.lost:  # the pool broke since the last completion: a new one, then submit
            eng.recover()
            generation[0] += 1
            fut = eng.submit(fn, inp)
        inflight[fut] = (task, inp, generation[0])
        fut.add_done_callback(finished.put)

    while todo or suspects or inflight:
        if suspects:  # a piece that was in flight when a worker died runs alone: a death then is its own
            if not inflight:
                submit(suspects.popleft())
        else:
            while todo and len(inflight) < eng.window:
                submit(todo.popleft())
        try:
            fut = finished.get(timeout=0.25)
        except queue.Empty:
            bar.update()
            continue
        if fut not in inflight:
            continue
        task, inp, gen = inflight.pop(fut)
        exc = fut.exception()
        if exc is None:
            out = fut.result()
            out.check(inp)
            add_piece(task, out)
            continue
        if not isinstance(exc, eng.lost):
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise SweepError(f"chunk {task.chunk} (runs {task.lo}..{task.hi - 1}) failed on {eng.describe()}: "
                             f"{type(exc).__name__}{': ' + text if text else ''}; the finished chunks are kept: "
                             f"run the same sweep again to resume")
        # a worker died while it held this piece
        if isinstance(eng, LocalEngine) and gen == generation[0]:
            eng.recover()
            generation[0] += 1
        if not task.alone:
            suspects.append(_Task(task.chunk, task.lo, task.hi, alone=True))
        elif task.hi - task.lo > 1:  # it kills workers by itself: halve it until the run that does is found
            mid = (task.lo + task.hi) // 2
            suspects.appendleft(_Task(task.chunk, mid, task.hi, alone=True))
            suspects.appendleft(_Task(task.chunk, task.lo, mid, alone=True))
        else:
            task.deaths += 1
            # Dask already retried it (allowed-failures); locally one more try, alone, to be sure
            if isinstance(eng, LocalEngine) and task.deaths < SUSPICION_LIMIT:
                suspects.appendleft(task)
                continue
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            msg = (f"the worker process died running this run, alone ({type(exc).__name__}"
                   f"{': ' + text if text else ''})")
            add_piece(task, empty_output(inp, CRASHED, [msg]))
    bar.close()
    store.finish()
    return ran
