"""Writing files without ever losing a user's: atomic writes, locks, owned-file records.

Used by `wmrgen derive` (derive/tree.py) and `wmrgen reproduce`.  A writer owns only
the files it recorded (with their SHA-256) in a record file it wrote itself; it
replaces an owned file only if its bytes on disk are still the recorded ones (not
edited by hand) and never touches anything else.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import secrets
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from .errors import OwnershipError


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


LOCK_NAME = ".wmrgen.lock"


@contextlib.contextmanager
def locked(folder: Path, waiting: Callable[[], None] | None = None) -> Iterator[None]:
    """An exclusive lock on a folder for the duration of a write: an flock on the lock file
    ``<folder>/.wmrgen.lock`` (created if absent, never removed: removing it would let a
    second writer lock a new file while the first still holds the old one).  The lock lives
    with the folder, so every writer of the same folder meets the same lock whatever its
    TMPDIR.  waiting: called once if another process holds the lock, before waiting for it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no locking
        yield
        return
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_NAME, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if waiting is not None:
                waiting()
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


FAULT_ENV = "WMRGEN_TEST_FAULT"
_fault_counts: dict[str, int] = {}


def fault_point(name: str) -> None:
    """A named point at which a test kills this process with SIGKILL, to check what an
    interrupted write leaves: ``$WMRGEN_TEST_FAULT`` = ``<name>`` (the first time the point is
    reached) or ``<name>:<k>`` (the k-th time).  Without the variable it does nothing."""
    want = os.environ.get(FAULT_ENV)
    if not want:
        return
    point, _, nth = want.partition(":")
    if point != name:
        return
    _fault_counts[name] = _fault_counts.get(name, 0) + 1
    if _fault_counts[name] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


_RENAME_EXCHANGE = 2  # linux/fs.h


def exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2 with RENAME_EXCHANGE): at every
    instant each name refers to one of the two whole folders.  Returns False, changing
    nothing, where the system or the file system cannot do it (the caller then renames in
    two steps); raises OSError for any other failure."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))  # the system call's own error, as os.rename's


TMP_SUFFIX = ".wmrgen-tmp"


def _temporary_name(path: Path) -> Path:
    return path.parent / f".{path.name}.{secrets.token_hex(6)}{TMP_SUFFIX}"


def _write_temporary(tmp: Path, data: bytes) -> None:
    """Create tmp with data, the permissions of a new file (0666 less the umask), synced to disk
    before it is renamed or linked into place.  FileExistsError if the name is taken (then it is
    not ours and stays); on any other failure the temporary is removed."""
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # taken: FileExistsError, nothing created
    try:
        with os.fdopen(fd, "wb") as fh:
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fh.fileno(), 0o666 & ~umask)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:  # (a full disk, Ctrl-C): the half-written temporary is ours to remove
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_atomic(path: Path, data: bytes) -> None:
    """Write bytes to a temporary file beside `path`, then rename it over `path`.  The file
    gets the permissions a plain open() would give it (0666 less the umask).

    The temporary's name (``.<name>.<random>.wmrgen-tmp``) is chosen before it is created,
    so an interruption at any point (Ctrl-C between creating and renaming it) removes it in
    the ``finally``; one a killed process left behind is removed by the next writer
    (remove_stale_temporaries)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_name(path)
    done = False
    try:
        try:
            _write_temporary(tmp, data)
        except FileExistsError:  # not ours (a name clash): leave it
            done = True
            raise
        fault_point("temporary-written")
        os.replace(tmp, path)
        done = True
        fault_point("file-written")
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def write_new(path: Path, data: bytes) -> None:
    """Write a file that must not exist yet, atomically and without replacing one that appears
    meanwhile: a temporary beside it (named as write_atomic names its), hard-linked to the name,
    which fails if the name exists.  FileExistsError if it does (also on a file system without
    hard links, where the check and the rename are two steps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_name(path)
    _write_temporary(tmp, data)  # (a name clash raises before anything of ours exists)
    try:
        try:
            os.link(tmp, path)
        except FileExistsError:
            raise
        except OSError:  # a file system without hard links: the check, then the rename
            if path.exists():
                raise FileExistsError(str(path)) from None  # write_new's contract, as os.link's: callers catch it
            os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def check_writable(folder: Path, what: str) -> None:
    """Refuse, in one line, an output folder that cannot be written: the folder, or the
    nearest existing folder above it when it does not exist yet.  Tried by creating (and
    removing) a temporary file there, so a read-only file system or a folder without write
    permission is found before any work is done."""
    folder = Path(folder)
    probe_in = folder
    while not probe_in.exists():
        if probe_in.parent == probe_in:
            break
        probe_in = probe_in.parent
    if probe_in.exists() and not probe_in.is_dir():
        raise OwnershipError(f"{what} {folder}: {probe_in} is not a folder")
    tmp = _temporary_name(probe_in / "write-probe")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise OwnershipError(f"{what} {folder}: cannot write into {probe_in} "
                             f"({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def is_temporary(path: Path) -> bool:
    """Whether a file name is one of write_atomic's temporaries: ``.<name>.<12 hex>.wmrgen-tmp``
    (also mkstemp's 8-character form of earlier versions)."""
    name = path.name
    if not (name.startswith(".") and name.endswith(TMP_SUFFIX)):
        return False
    stem = name[1:-len(TMP_SUFFIX)]
    base, dot, tag = stem.rpartition(".")
    return bool(base) and bool(dot) and len(tag) in (8, 12) and all(c.isalnum() or c == "_" for c in tag)


def remove_stale_temporaries(folder: Path, recursive: bool = True) -> list[Path]:
    """Remove the temporaries of interrupted writes under `folder` (call it holding the
    folder's lock: a live writer's temporary is then not there).  Only files whose name is a
    write_atomic temporary are touched; returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = folder.rglob(f".*{TMP_SUFFIX}") if recursive else folder.glob(f".*{TMP_SUFFIX}")
    removed = []
    for path in sorted(found):
        if is_temporary(path) and path.is_file() and not path.is_symlink():
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
    return removed


def write_owned(folder: Path, files: dict[str, bytes], record: str, writer: str, force: bool = False) -> int:
    """Write `files` ({path relative to folder: bytes}) into `folder`, owning them through the
    JSON record file `record` (in the folder): a file is replaced only if it is absent, or was
    recorded by an earlier run and is unchanged since; recorded files no longer written are
    removed.  Returns the number of files changed; raises OwnershipError before writing
    anything if a file is not ours to replace."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rec_path = folder / record
    with locked(folder):
        remove_stale_temporaries(folder, recursive=True)
        old: dict[str, str] = {}
        if rec_path.exists():
            try:
                data = json.loads(rec_path.read_text(encoding="utf-8"))
                if data.get("writer") != writer:
                    raise ValueError  # not ours: the except just below refuses (OwnershipError)
                old = {str(k): str(v) for k, v in data["files"].items()}
            except (OSError, ValueError, KeyError, AttributeError):
                if not force:
                    raise OwnershipError(f"{rec_path} exists and was not written by {writer}: refusing to "
                                         f"write into {folder}") from None
        problems = []
        for rel, data in files.items():
            path = folder / rel
            if path.exists() and path.read_bytes() != data and not force:
                if rel not in old:
                    problems.append(f"{path} exists and was not written by {writer}")
                elif sha256(path.read_bytes()) != old[rel]:
                    problems.append(f"{path} was edited since {writer} wrote it")
        if problems:
            raise OwnershipError(f"refusing to overwrite: {problems[0]}"
                                 + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
                                 + "; choose another folder, move the file away, or pass --force")
        changed = 0
        for rel, data in sorted(files.items()):
            path = folder / rel
            if path.exists() and path.read_bytes() == data:
                continue
            write_atomic(path, data)
            changed += 1
        for rel in sorted(set(old) - set(files)):
            path = folder / rel
            if path.exists() and (force or sha256(path.read_bytes()) == old[rel]):
                path.unlink()
                changed += 1
        record_data = {"writer": writer, "files": {rel: sha256(d) for rel, d in sorted(files.items())}}
        write_atomic(rec_path, (json.dumps(record_data, indent=1) + "\n").encode())
    return changed
