"""The output folder of a sweep: what is done, what is stored, and refusing anyone else's.

    DIR/sweep.json                  who wrote the folder and which sweep it holds (identity,
                                    chunk layout, state); written first, rewritten atomically
    DIR/parts/summary-NNNNNN.parquet     one file per finished chunk (written atomically:
    DIR/parts/trajectories-NNNNNN.parquet  its presence means the chunk is done)
    DIR/summary.parquet             all runs, one row each, in run order (after the last chunk)
    DIR/trajectories.parquet        the samples of the requested runs, long form (if any)

Each Parquet file's schema metadata holds wmrgen.version, wmrgen.model, wmrgen.structure_hash,
wmrgen.sweep_hash and wmrgen.sweep (the normalized specification, JSON); each column has a
unit and a description.  pandas (pyarrow engine) and polars read the files as they are.

A folder is taken only if it is new, empty, or holds this very sweep (same identity and
wmrgen version); a second process working on the same folder is refused while the first
holds its lock.  On completion the parts are merged into the two files, which are read back
and checked (every run exactly once) before the parts are removed.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
from pathlib import Path

import numpy as np

from ..errors import InputError, OwnershipError
from ..owned import write_atomic

WRITER = "wmrgen sweep"
ROW_GROUP = 65536


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("sweeps store their results with pyarrow: pip install pyarrow") from None
    return pa, pq


def _parquet_bytes(table) -> bytes:
    pa, pq = _pa()
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def _write(path: Path, data: bytes) -> None:
    """write_atomic, then the permissions an ordinary file gets (mkstemp makes it private)."""
    write_atomic(path, data)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def read_identity(folder: Path) -> dict | None:
    """The sweep.json of a folder, or None if there is none; raises if it is not ours."""
    path = folder / "sweep.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("writer") != WRITER:
            raise ValueError
        data["sweep_hash"], data["spec"], data["runs"], data["chunk_size"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise OwnershipError(f"{path} exists and was not written by {WRITER}: refusing to write into "
                             f"{folder}") from None
    return data


def check_folder(folder: Path, sweep) -> dict | None:
    """Refuse a folder that holds anything but this sweep (before any work); returns its
    identity when it holds this sweep (a resume), None when it is new or empty."""
    import wmrgen
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {folder}: exists and is not a folder")
    if not folder.exists():
        parent = folder.parent if str(folder.parent) else Path(".")
        if not parent.is_dir():
            raise InputError(f"--out {folder}: the folder {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise InputError(f"--out {folder}: the folder {parent} is not writable")
        return None
    ident = read_identity(folder)
    if ident is None:
        if any(p.name != ".lock" for p in folder.iterdir()):
            raise OwnershipError(f"--out {folder}: the folder holds files that are not a wmrgen sweep: refusing to "
                                 f"write into it; choose a new or empty folder")
        return None
    if ident["sweep_hash"] != sweep.hash:
        raise OwnershipError(f"--out {folder} holds another sweep ({ident['runs']} runs of model "
                             f"{ident.get('model', '?')}, sweep {ident['sweep_hash']}, started "
                             f"{ident.get('created', '?')}; this one is {sweep.hash}): refusing to mix them; "
                             f"choose another folder")
    if ident.get("wmrgen_version") != wmrgen.__version__:
        raise OwnershipError(f"--out {folder}: this sweep was started with wmrgen {ident.get('wmrgen_version')}, "
                             f"this is {wmrgen.__version__}: finish it with that version or choose another folder")
    if not os.access(folder, os.W_OK):
        raise InputError(f"--out {folder}: the folder is not writable")
    return ident


class Store:
    """An open sweep folder (locked for this process)."""

    def __init__(self, folder: Path, sweep, chunk_size: int):
        import wmrgen
        self.folder = Path(folder)
        self.sweep = sweep
        self.parts = self.folder / "parts"
        ident = check_folder(self.folder, sweep)
        self.folder.mkdir(exist_ok=True)
        self._lock = _lock(self.folder)
        ident = check_folder(self.folder, sweep)  # again, under the lock
        if ident is not None:
            self.chunk_size = int(ident["chunk_size"])
            self.created = ident.get("created", "")
            self.resumed = True
        else:
            self.chunk_size = int(chunk_size)
            self.created = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
            self.resumed = False
        self.n_runs = sweep.n_runs
        self.n_chunks = -(-self.n_runs // self.chunk_size)
        self.version = wmrgen.__version__
        self.parts.mkdir(exist_ok=True)
        # a writer killed mid-write (SIGKILL: no cleanup) leaves its temporary file in parts/;
        # under the folder's lock no one else is writing, so any there is stale
        for stale in self.parts.glob(".*.wmrgen-tmp"):
            with contextlib.suppress(OSError):
                stale.unlink()
        if ident is None:
            self._write_identity(complete=False)
        self.metadata = {b"wmrgen.version": self.version.encode(), b"wmrgen.model": sweep.model.name.encode(),
                         b"wmrgen.structure_hash": sweep.structure_hash.encode(),
                         b"wmrgen.sweep_hash": sweep.hash.encode(), b"wmrgen.runs": str(self.n_runs).encode(),
                         b"wmrgen.sweep": json.dumps(sweep.to_dict(), separators=(",", ":")).encode()}

    def close(self):
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _write_identity(self, complete: bool):
        sw = self.sweep
        data = {"writer": WRITER, "format": 1, "wmrgen_version": self.version, "model": sw.model.name,
                "structure_hash": sw.structure_hash, "sweep_hash": sw.hash, "runs": self.n_runs,
                "chunk_size": self.chunk_size, "chunks": self.n_chunks, "created": self.created,
                "complete": complete, "spec": sw.to_dict()}
        _write(self.folder / "sweep.json", (json.dumps(data, indent=1) + "\n").encode())

    # ---- chunks ---------------------------------------------------------------------
    def bounds(self, chunk: int) -> tuple[int, int]:
        lo = chunk * self.chunk_size
        return lo, min(self.n_runs, lo + self.chunk_size)

    def part(self, kind: str, chunk: int) -> Path:
        return self.parts / f"{kind}-{chunk:06d}.parquet"

    def done_chunks(self) -> set[int]:
        """Chunks whose summary part is on disk and holds the rows it should (a part that
        does not is ours to redo)."""
        _, pq = _pa()
        if (self.folder / "summary.parquet").exists():
            merged = pq.read_metadata(self.folder / "summary.parquet")
            if merged.num_rows == self.n_runs:
                return set(range(self.n_chunks))
        done = set()
        for path in self.parts.glob("summary-*.parquet"):
            try:
                chunk = int(path.stem.split("-")[1])
                meta = pq.read_metadata(path)
                lo, hi = self.bounds(chunk)
                ok = (meta.num_rows == hi - lo and meta.metadata
                      and meta.metadata.get(b"wmrgen.sweep_hash") == self.sweep.hash.encode())
            except Exception:  # unreadable or not ours to trust: redo it
                ok = False
            if ok and 0 <= chunk < self.n_chunks:
                done.add(chunk)
        return done

    def write_chunk(self, chunk: int, summary, trajectories=None):
        """A finished chunk: trajectories first, then the summary part (its presence marks the chunk done)."""
        if trajectories is not None:
            _write(self.part("trajectories", chunk), _parquet_bytes(trajectories))
        _write(self.part("summary", chunk), _parquet_bytes(summary))

    # ---- completion -------------------------------------------------------------------
    def finish(self) -> None:
        """Merge the parts into summary.parquet (and trajectories.parquet), check them, then
        remove the parts."""
        _, pq = _pa()
        summary = self.folder / "summary.parquet"
        if not (summary.exists() and pq.read_metadata(summary).num_rows == self.n_runs):
            self._merge("summary", summary, range(self.n_chunks), required=True)
        traj_parts = sorted(self.parts.glob("trajectories-*.parquet"))
        traj = self.folder / "trajectories.parquet"
        if traj_parts and not traj.exists():
            self._merge("trajectories", traj, sorted(int(p.stem.split("-")[1]) for p in traj_parts), required=False)
        # every run exactly once, in order, before a part is removed
        runs = pq.read_table(summary, columns=["run"]).column("run").to_numpy()
        if not np.array_equal(runs, np.arange(self.n_runs)):
            raise RuntimeError(f"{summary}: the merged runs are not 0..{self.n_runs - 1} exactly once")
        if traj_parts:
            want = sum(pq.read_metadata(p).num_rows for p in traj_parts)
            if pq.read_metadata(traj).num_rows != want:
                raise RuntimeError(f"{traj}: the merged trajectories lack rows")
        for p in sorted(self.parts.glob("*.parquet")):
            p.unlink()
        with contextlib.suppress(OSError):
            self.parts.rmdir()
        self._write_identity(complete=True)

    def _merge(self, kind: str, target: Path, chunks, required: bool):
        pa, pq = _pa()
        tmp = target.with_name(f".{target.name}.wmrgen-tmp")
        writer = None
        buffered, rows = [], 0
        try:
            for chunk in chunks:
                path = self.part(kind, chunk)
                if not path.exists():
                    if required:
                        raise RuntimeError(f"{path} is missing: the sweep is not complete")
                    continue
                t = pq.read_table(path)
                if writer is None:
                    writer = pq.ParquetWriter(tmp, t.schema.with_metadata(self.metadata), compression="zstd")
                buffered.append(t)
                rows += t.num_rows
                if rows >= ROW_GROUP:
                    writer.write_table(pa.concat_tables(buffered).replace_schema_metadata(self.metadata),
                                       row_group_size=max(rows, 1))
                    buffered, rows = [], 0
            if writer is None:
                return
            if buffered:
                writer.write_table(pa.concat_tables(buffered).replace_schema_metadata(self.metadata),
                                   row_group_size=max(rows, 1))
            writer.close()
            writer = None
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        finally:
            if writer is not None:
                writer.close()
            with contextlib.suppress(OSError):
                tmp.unlink()


def _lock(folder: Path):
    """An exclusive, non-blocking lock on the folder (DIR/.lock), held while the process runs."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    fh = open(folder / ".lock", "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        who = fh.read().strip()
        fh.close()
        raise OwnershipError(f"--out {folder}: another process ({who or 'unknown'}) is running this sweep now; "
                             f"wait for it, or stop it first") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()}")
    fh.flush()
    return fh


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------
class SweepResult:
    """A sweep folder, complete or not: its tables and what it holds."""

    def __init__(self, folder: str | Path, elapsed: float | None = None, ran: int = 0):
        self.folder = Path(folder)
        ident = read_identity(self.folder)
        if ident is None:
            raise InputError(f"{self.folder}: not a wmrgen sweep folder (no sweep.json)")
        self.identity = ident
        self.n_runs = int(ident["runs"])
        self.elapsed = elapsed   # wall time of the run() that returned this [s]
        self.ran = ran           # runs simulated by that run() (not counting resumed ones)

    @property
    def complete(self) -> bool:
        return bool(self.identity.get("complete")) and (self.folder / "summary.parquet").exists()

    @property
    def summary_path(self) -> Path:
        return self.folder / "summary.parquet"

    @property
    def trajectories_path(self) -> Path:
        return self.folder / "trajectories.parquet"

    def summary(self, columns=None):
        """All summary rows so far as a pyarrow Table (``.to_pandas()``, ``polars.from_arrow``)."""
        pa, pq = _pa()
        if self.complete:
            return pq.read_table(self.summary_path, columns=columns)
        parts = sorted((self.folder / "parts").glob("summary-*.parquet"))
        if not parts:
            raise InputError(f"{self.folder}: no finished chunk yet")
        return pa.concat_tables([pq.read_table(p, columns=columns) for p in parts])

    def trajectories(self, runs=None):
        """The stored samples (long form: one row per run and sample), optionally of some runs."""
        pa, pq = _pa()
        if self.complete:
            if not self.trajectories_path.exists():
                raise InputError(f"{self.folder}: the sweep stored no trajectories (ask for some: trajectories = "
                                 f"...)")
            filters = None if runs is None else [("run", "in", [int(r) for r in np.atleast_1d(runs)])]
            return pq.read_table(self.trajectories_path, filters=filters)
        parts = sorted((self.folder / "parts").glob("trajectories-*.parquet"))
        if not parts:
            raise InputError(f"{self.folder}: no trajectories stored yet")
        t = pa.concat_tables([pq.read_table(p) for p in parts])
        if runs is not None:
            import pyarrow.compute as pc
            t = t.filter(pc.is_in(t.column("run"), pa.array([int(r) for r in np.atleast_1d(runs)], pa.int64())))
        return t

    @property
    def metadata(self) -> dict[str, str]:
        _, pq = _pa()
        parts = sorted((self.folder / "parts").glob("summary-*.parquet"))
        path = self.summary_path if self.complete else (parts[0] if parts else None)
        if path is None:
            return {}
        return {k.decode(): v.decode() for k, v in (pq.read_schema(path).metadata or {}).items()
                if k.startswith(b"wmrgen.")}

    def counts(self) -> dict[str, int]:
        """Runs per status, and how many slipped."""
        t = self.summary(columns=["status", "slipped"])
        status = t.column("status").to_pylist()
        out = {s: status.count(s) for s in sorted(set(status))}
        out["slipped"] = int(sum(t.column("slipped").to_pylist()))
        return out

    def __repr__(self):
        return f"SweepResult({str(self.folder)!r}, {self.n_runs} runs, {'complete' if self.complete else 'partial'})"


def read(folder: str | Path) -> SweepResult:
    """Open a sweep folder written by wmrgen.sweep.run (complete or interrupted)."""
    return SweepResult(folder)

