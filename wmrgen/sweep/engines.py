"""Where chunks run: in this process, in local worker processes, or on a Dask cluster.

An engine hands a chunk function and its ChunkInput to a worker and returns a future
(``concurrent.futures.Future`` or ``distributed.Future``: both have ``done``, ``result``,
``exception``, ``add_done_callback`` and ``cancel``).  ``lost`` names the exceptions that
mean "the worker died while it held this chunk" (the runner computes the chunk again,
splitting it if it keeps killing workers); any other exception from a chunk function
stops the sweep.

* InlineEngine: this process, one chunk at a time (debugging, tiny sweeps; a crashing run
  takes the caller down with it).
* LocalEngine: ``workers`` processes of this machine (spawned; each ignores Ctrl-C, which
  the parent handles, and exits when the parent dies); a process that dies breaks the pool,
  which is rebuilt.
* DaskEngine: a ``dask.distributed`` Client (given, or connected to an address, or
  ``"local"``: a LocalCluster of one single-threaded worker process per core); Dask itself
  reschedules the tasks of a lost worker (``distributed.scheduler.allowed-failures``) and
  reports KilledWorker past that.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import threading
import time
import uuid

from ..base.errors import InputError


class InlineEngine:
    name = "inline"
    lost: tuple = ()

    def __init__(self):
        self.slots = 1
        self.window = 1

    def submit(self, fn, inp):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(inp))
        except Exception as exc:
            fut.set_exception(exc)
        return fut

    def recover(self):
        pass

    def close(self, cancel: bool = False):
        pass

    def describe(self) -> str:
        return "in this process"


def _init_worker(parent: int) -> None:
    """In each local worker: leave Ctrl-C to the parent, and exit if the parent dies
    (a killed sweep must not leave its workers running)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="wmrgen-sweep-parent-watch", daemon=True).start()


class LocalEngine:
    name = "local"

    def __init__(self, workers: int | None = None):
        if workers is None:
            workers = os.cpu_count() or 1
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InputError(f"workers must be a positive whole number, got {workers!r}")
        from concurrent.futures.process import BrokenProcessPool
        self.lost = (BrokenProcessPool,)
        self.slots = workers
        self.window = workers
        self._pool = self._new_pool()

    def _new_pool(self):
        return cf.ProcessPoolExecutor(max_workers=self.slots, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_init_worker, initargs=(os.getpid(),))

    def submit(self, fn, inp):
        return self._pool.submit(fn, inp)

    def recover(self):
        """After a worker died: a new pool (the old one refuses work)."""
        self._stop(self._pool)
        self._pool = self._new_pool()

    @staticmethod
    def _stop(pool):
        procs = list((getattr(pool, "_processes", None) or {}).values())  # (no public handle on the workers)
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
        # The pool's manager thread ends once it sees its workers gone; joined here, so that
        # nothing of the pool is left for the interpreter's exit to wait for (concurrent.futures
        # joins it at exit, where a second Ctrl-C ends the process by the signal, not with 130).
        if manager is not None and manager is not threading.current_thread():
            manager.join(timeout=5)

    def close(self, cancel: bool = False):
        if cancel:
            self._stop(self._pool)
        else:
            self._pool.shutdown(wait=True)

    def describe(self) -> str:
        return f"{self.slots} local worker process{'es' if self.slots != 1 else ''}"


class DaskEngine:
    name = "dask"

    def __init__(self, client=None, address: str | None = None, timeout: float = 10.0):
        try:
            import distributed
        except ImportError:
            raise InputError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
        self._owned_client = self._cluster = None
        if client is None:
            if not address or not isinstance(address, str):
                raise InputError(f"--dask: give a scheduler address (tcp://HOST:PORT) or 'local', got {address!r}")
            if address == "local":
                self._cluster = distributed.LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1,
                                                         processes=True, dashboard_address=":0",
                                                         silence_logs=40)
                client = distributed.Client(self._cluster)
            else:
                try:
                    client = distributed.Client(address, timeout=timeout)
                except (OSError, TimeoutError, ValueError, TypeError) as exc:
                    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    raise InputError(f"--dask {address}: cannot reach the scheduler within {timeout:g} s ({text})") \
                        from None
            self._owned_client = client
        self.client = client
        self.address = address or getattr(client.scheduler, "address", "?")
        nthreads = client.nthreads()
        if not nthreads:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except (TimeoutError, OSError):
                self.close()
                raise InputError(f"--dask {self.address}: the scheduler has no workers (waited {timeout:g} s)") \
                    from None
            nthreads = client.nthreads()
        self.slots = int(sum(nthreads.values()))
        self.window = max(4, 2 * self.slots)
        lost = [distributed.KilledWorker]
        cancelled = getattr(__import__("distributed.client", fromlist=["FutureCancelledError"]),
                            "FutureCancelledError", None)
        if cancelled is not None:
            lost.append(cancelled)
        self.lost = tuple(lost)
        self._prefix = f"wmrgen-sweep-{uuid.uuid4().hex[:8]}"
        self._count = 0
        self._futures: set = set()
        self._lock = threading.Lock()  # the done callbacks run in another thread

    def submit(self, fn, inp):
        self._count += 1
        fut = self.client.submit(fn, inp, key=f"{self._prefix}-{self._count}", pure=False)
        with self._lock:
            self._futures.add(fut)
        fut.add_done_callback(self._forget)
        return fut

    def _forget(self, fut):
        with self._lock:
            self._futures.discard(fut)

    def recover(self):
        pass

    def close(self, cancel: bool = False):
        with self._lock:
            pending = list(self._futures)
        if cancel and pending:
            try:
                self.client.cancel(pending)
            except Exception:  # the scheduler may be gone: nothing left to cancel
                pass
        if self._owned_client is not None:
            self._owned_client.close()
            self._owned_client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def describe(self) -> str:
        return f"Dask at {self.address} ({self.slots} worker thread{'s' if self.slots != 1 else ''})"
