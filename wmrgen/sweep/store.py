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

Every file is checked by its SHA-256.  A part's is written beside it when the part is
written (parts/NAME.parquet.sha256, just before the part: a part on disk always has one); the
merged files' are recorded in sweep.json.  A part that fails its hash or cannot be read is
run again with a one-line note; a merged file that fails its hash is merged again from its
parts, or, where they are gone, its chunks are run again (a sweep is a function of its
specification), with a note.  A reader never takes a file that fails its hash for a result.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np

from .. import filecache
from ..base.errors import InputError, OwnershipError, SweepRepairWarning
from ..base.owned import write_atomic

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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _hash_file(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _write_checked(path: Path, data: bytes) -> None:
    """A part's SHA-256 beside it, then the part (each atomically): a part on disk always has its
    hash, so a kill between the two leaves only a hash without its part, and the chunk runs again."""
    _write(_hash_file(path), (hashlib.sha256(data).hexdigest() + "\n").encode())
    _write(path, data)


def part_fault(path: Path) -> str | None:
    """Why a part cannot be trusted (None: it matches the hash written beside it)."""
    try:
        want = _hash_file(path).read_text().strip()
    except OSError:
        return "has no recorded hash (its write did not finish)"
    try:
        got = _sha256(path)
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
    return None if got == want else "fails its recorded hash"


def merged_fault(path: Path, ident: dict | None) -> str | None:
    """Why a merged file cannot be trusted (None: it matches the hash sweep.json records)."""
    want = (ident or {}).get("sha256", {}).get(path.name)
    if not want:
        return "has no recorded hash (its merge did not finish)"
    try:
        got = filecache.digest(path)
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
    return None if got == want else "fails its recorded hash"


def read_identity(folder: Path) -> dict | None:
    """The sweep.json of a folder, or None if there is none; raises if it is not ours."""
    path = folder / "sweep.json"
    if not path.exists():
        return None
    damaged = (f": it cannot say which sweep {folder} holds, so nothing is written into that folder; move "
               f"the folder aside and run the sweep into a new one")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"{path}: cannot be read ({e.strerror or e})") from None
    except ValueError as e:  # (a UnicodeDecodeError is one too)
        raise OwnershipError(f"{path} is damaged (not JSON: {e}){damaged}") from None
    if not isinstance(data, dict) or data.get("writer") != WRITER:
        raise OwnershipError(f"{path} exists and was not written by {WRITER}: refusing to write into "
                             f"{folder}")
    missing = [k for k in ("sweep_hash", "spec", "runs", "chunk_size") if k not in data]
    if missing:
        raise OwnershipError(f"{path} is damaged (no {', '.join(missing)}){damaged}")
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
        self.identity = ident or {}
        self.notes: list[str] = []  # one line per file found faulty (and what is done about it)
        self.n_runs = sweep.n_runs
        self.n_chunks = -(-self.n_runs // self.chunk_size)
        self.version = wmrgen.__version__
        self.parts.mkdir(exist_ok=True)
        # a writer killed mid-write (SIGKILL: no cleanup) leaves its temporary file in parts/;
        # under the folder's lock no one else is writing, so any there is stale
        for stale in [*self.parts.glob(".*.wmrgen-tmp"), *self.folder.glob(".*.wmrgen-tmp")]:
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

    def _write_identity(self, complete: bool, sha256: dict | None = None):
        sw = self.sweep
        data = {"writer": WRITER, "format": 1, "wmrgen_version": self.version, "model": sw.model.name,
                "structure_hash": sw.structure_hash, "sweep_hash": sw.hash, "runs": self.n_runs,
                "chunk_size": self.chunk_size, "chunks": self.n_chunks, "created": self.created,
                "complete": complete, "spec": sw.to_dict()}
        if sha256:
            data["sha256"] = sha256  # the merged files' SHA-256, by name
        _write(self.folder / "sweep.json", (json.dumps(data, indent=1) + "\n").encode())
        self.identity = data

    def _note(self, line: str) -> None:
        """A faulty file and what is done about it: one line, as a SweepRepairWarning."""
        self.notes.append(line)
        warnings.warn(line, SweepRepairWarning, stacklevel=4)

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
        if self._merged_ok():
            return set(range(self.n_chunks))
        done = set()
        for path in sorted(self.parts.glob("summary-*.parquet")):
            try:
                chunk = int(path.stem.split("-")[1])
            except (IndexError, ValueError):
                continue
            if not 0 <= chunk < self.n_chunks:
                continue
            trajectories = self.part("trajectories", chunk)
            fault = next(((p, f) for p in (path, trajectories) if p.exists() and (f := part_fault(p))), None)
            if fault is not None:
                if fault[1] != "has no recorded hash (its write did not finish)":
                    self._note(f"sweep: {fault[0].relative_to(self.folder)} {fault[1]}: its chunk {chunk} is run again")
                continue
            try:
                meta = pq.read_metadata(path)
                lo, hi = self.bounds(chunk)
                ok = (meta.num_rows == hi - lo and meta.metadata
                      and meta.metadata.get(b"wmrgen.sweep_hash") == self.sweep.hash.encode())
            except Exception:  # unreadable or not ours to trust: redo it
                ok = False
            if ok:
                done.add(chunk)
        return done

    def _merged_ok(self) -> bool:
        """The merged summary (and trajectories, if merged) is there and matches its recorded
        hash; one that does not is removed (a note says so) and rebuilt: merged again from
        the parts where they are still there, else by running its chunks again."""
        merged = [self.folder / "summary.parquet", self.folder / "trajectories.parquet"]
        if not merged[0].exists():
            return False
        faults = [(p, f) for p in merged if p.exists() and (f := merged_fault(p, self.identity))]
        if not faults:
            return True
        for path, fault in faults:
            again = "merged again from its parts" if any(self.parts.glob("summary-*.parquet")) else \
                "its chunks are run again"
            if fault != "has no recorded hash (its merge did not finish)":
                self._note(f"sweep: {path.name} {fault}: {again}")
        for path in merged:  # both: the trajectories are merged with the summary
            with contextlib.suppress(OSError):
                path.unlink()
        self._write_identity(complete=False)
        return False

    def write_chunk(self, chunk: int, summary, trajectories=None):
        """A finished chunk: trajectories first, then the summary part (its presence marks the chunk done)."""
        if trajectories is not None:
            _write_checked(self.part("trajectories", chunk), _parquet_bytes(trajectories))
        _write_checked(self.part("summary", chunk), _parquet_bytes(summary))

    # ---- completion -------------------------------------------------------------------
    def finish(self) -> None:
        """Merge the parts into summary.parquet (and trajectories.parquet), check them, then
        remove the parts."""
        _, pq = _pa()
        summary = self.folder / "summary.parquet"
        traj = self.folder / "trajectories.parquet"
        if self._merged_ok():  # merged and recorded before: what a killed finish left of the parts goes
            self._remove_parts()
            return
        traj_parts = sorted(self.parts.glob("trajectories-*.parquet"))
        self._merge("summary", summary, range(self.n_chunks), required=True)
        if traj_parts:
            self._merge("trajectories", traj, sorted(int(p.stem.split("-")[1]) for p in traj_parts), required=False)
        # every run exactly once, in order, before a part is removed
        runs = pq.read_table(summary, columns=["run"]).column("run").to_numpy()
        if not np.array_equal(runs, np.arange(self.n_runs)):
            raise InputError(f"{summary}: the merged runs are not 0..{self.n_runs - 1} exactly once (a part changed "
                             f"while the sweep ran?): run the sweep again")
        if traj_parts:
            want = sum(pq.read_metadata(p).num_rows for p in traj_parts)
            if pq.read_metadata(traj).num_rows != want:
                raise InputError(f"{traj}: the merged trajectories lack rows (a part changed while the sweep ran?): "
                                 f"run the sweep again")
        # the merged files' hashes are recorded before a part is removed
        self._write_identity(complete=True, sha256={p.name: _sha256(p) for p in (summary, traj) if p.exists()})
        self._remove_parts()

    def _remove_parts(self) -> None:
        for p in sorted([*self.parts.glob("*.parquet"), *self.parts.glob("*.parquet.sha256")]):
            p.unlink()
        with contextlib.suppress(OSError):
            self.parts.rmdir()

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
                        raise InputError(f"{path} is missing: the sweep is not complete; run the sweep again")
                    continue
                fault = part_fault(path)
                if fault is not None:  # done_chunks checked it: changed since
                    raise InputError(f"{path} {fault} (changed while the sweep ran): run the sweep again")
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
        """The sweep finished and its merged files match their recorded hashes."""
        return (bool(self.identity.get("complete")) and self.summary_path.exists()
                and self._merged_fault(self.summary_path) is None
                and (not self.trajectories_path.exists() or self._merged_fault(self.trajectories_path) is None))

    def _merged_fault(self, path: Path) -> str | None:
        return merged_fault(path, self.identity)

    def _checked(self, path: Path, merged: bool) -> Path:
        """path, if it matches its recorded hash; else a one-line InputError."""
        fault = self._merged_fault(path) if merged else part_fault(path)
        if fault is not None:
            raise InputError(f"{path} {fault}: run the sweep again (wmrgen.sweep.run with the same folder) to "
                             f"rebuild it")
        return path

    @property
    def summary_path(self) -> Path:
        return self.folder / "summary.parquet"

    @property
    def trajectories_path(self) -> Path:
        return self.folder / "trajectories.parquet"

    def summary(self, columns=None):
        """All summary rows so far as a pyarrow Table (``.to_pandas()``, ``polars.from_arrow``)."""
        pa, pq = _pa()
        if self.identity.get("complete") and self.summary_path.exists():
            return pq.read_table(self._checked(self.summary_path, True), columns=columns)
        parts = [p for p in sorted((self.folder / "parts").glob("summary-*.parquet"))
                 if _hash_file(p).exists()]  # (a part without its hash is still being written)
        if not parts:
            raise InputError(f"{self.folder}: no finished chunk yet")
        return pa.concat_tables([pq.read_table(self._checked(p, False), columns=columns) for p in parts])

    def trajectories(self, runs=None):
        """The stored samples (long form: one row per run and sample), optionally of some runs."""
        pa, pq = _pa()
        if self.identity.get("complete") and self.summary_path.exists():
            if not self.trajectories_path.exists():
                raise InputError(f"{self.folder}: the sweep stored no trajectories (ask for some: trajectories = "
                                 f"...)")
            filters = None if runs is None else [("run", "in", [int(r) for r in np.atleast_1d(runs)])]
            return pq.read_table(self._checked(self.trajectories_path, True), filters=filters)
        parts = [p for p in sorted((self.folder / "parts").glob("trajectories-*.parquet")) if _hash_file(p).exists()]
        if not parts:
            raise InputError(f"{self.folder}: no trajectories stored yet")
        t = pa.concat_tables([pq.read_table(self._checked(p, False)) for p in parts])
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

