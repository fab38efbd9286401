"""Content hashes of files, computed once per process and trusted while a stat of the
file is unchanged.

Every generated file the runtime uses is checked against the SHA-256 its manifest
records.  Hashing on every call costs more than the call (issue 26: re-reading the
manifest and re-hashing the C sources took 2 of the 3 ms of ``run_case``), so the
hash of a file is kept beside the file's stamp: device, inode, size, and the
modification and change times in nanoseconds.  The next call stats the file (a
microsecond) and reuses the hash while the stamp is the same; any write changes it
(in place: size or the times, the change time even when the modification time is put
back with ``os.utime``; by rename, as ``wmrgen derive`` writes: the inode), and the file
is hashed again.

A file changed within the last ``RACY_SECONDS`` is hashed again on every call: a file
system stores times with a granularity (a clock tick, up to seconds on some), so a
second write within the same tick as the stat could leave an equal stamp.
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

RACY_SECONDS = 2.0  # a file changed more recently than this is never trusted by its stamp
_MAX_ENTRIES = 4096

_ENTRIES: dict[str, tuple[tuple, str]] = {}  # absolute path -> (stamp, sha256 hex)


def stamp(path: str | Path) -> tuple:
    """(device, inode, size, mtime_ns, ctime_ns) of a file; OSError if it cannot be stat'ed."""
    st = os.stat(path)
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _key(path: str | Path) -> str:
    text = os.fspath(path)
    return text if os.path.isabs(text) else os.path.abspath(text)


def _trusted(st: tuple) -> bool:
    return time.time_ns() - max(st[3], st[4]) > RACY_SECONDS * 1e9


def read(path: str | Path) -> tuple[str, bytes]:
    """The SHA-256 (hex) and the bytes of a file, read now (OSError if it cannot be read);
    the hash is kept for digest() when the file did not change while it was read."""
    key = _key(path)
    before = stamp(key)
    with open(key, "rb") as fh:
        data = fh.read()
    digest = hashlib.sha256(data).hexdigest()
    if stamp(key) == before and _trusted(before):
        if len(_ENTRIES) >= _MAX_ENTRIES:
            _ENTRIES.clear()
        _ENTRIES[key] = (before, digest)
    else:
        _ENTRIES.pop(key, None)
    return digest, data


def known(path: str | Path) -> str | None:
    """The kept SHA-256 of a file while its stamp is unchanged, else None (OSError if it
    cannot be stat'ed)."""
    key = _key(path)
    hit = _ENTRIES.get(key)
    return hit[1] if hit is not None and hit[0] == stamp(key) else None


def digest(path: str | Path) -> str:
    """The SHA-256 (hex) of a file's bytes: the kept one while the file's stamp is unchanged,
    else read and hashed now.  OSError if the file cannot be read."""
    hit = known(path)
    return hit if hit is not None else read(path)[0]


def forget() -> None:
    """Drop every kept hash (the next digest() of each file reads it again)."""
    _ENTRIES.clear()
