"""Verified renders: skip re-deriving a model whose output is already known.

Deriving is deterministic (tests/test_generated.py renders every model twice, under
different hash seeds and job counts, and compares the bytes), so a model's files are a
function of its inputs: the model file, where its folder goes (the manifest refers to the
model file by a relative path), the source of the pipeline (everything under derive/ and
wmrgen/) and the versions of Python, SymPy, CasADi and NumPy.  After every full render
the SHA-256 of each file is recorded under that key in the user's cache
($WMRGEN_CACHE, else ~/.cache/wmrgen, folder verified-renders/).  When the key is known
and every file in the model's folder still has its recorded hash, the files on disk *are*
the render, and `wmrgen derive` / `--check` reuse them instead of deriving again.  Any
change to an input changes the key; any edit to a generated file breaks a hash; either
way the model is derived in full.  `wmrgen derive --full` never reuses.
"""

from __future__ import annotations

import functools
import hashlib
import json
import sys
from pathlib import Path

from wmrgen.base.owned import sha256, write_atomic
from wmrgen.base.spec import ModelSpec

ROOT = Path(__file__).resolve().parent.parent
SOURCE_DIRS = ("derive", "wmrgen")
SOURCE_SUFFIXES = (".py", ".in", ".md", ".c", ".h")


@functools.cache
def source_digest() -> str:
    """SHA-256 over the pipeline's source files (derive/, wmrgen/) and the library versions."""
    import casadi
    import numpy
    import sympy
    h = hashlib.sha256()
    h.update(f"python {sys.version}; sympy {sympy.__version__}; casadi {casadi.__version__}; "  # type: ignore[attr-defined]  # not in casadi's stubs
             f"numpy {numpy.__version__}".encode())
    for folder in SOURCE_DIRS:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in SOURCE_SUFFIXES and "__pycache__" not in path.parts:
                h.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def render_key(spec: ModelSpec, out_root: Path | None) -> str:
    where = str(Path(out_root).resolve()) if out_root is not None else ""
    text = f"{source_digest()}\n{spec.text_sha256}\n{Path(spec.path).resolve()}\n{where}\n{spec.name}"
    return hashlib.sha256(text.encode()).hexdigest()


def _record_path(key: str) -> Path:
    from wmrgen.base.cache import cache_dir
    return cache_dir() / "verified-renders" / f"{key}.json"


def reuse(spec: ModelSpec, out_root: Path | None) -> dict[str, bytes] | None:
    """The model's files from its folder, if they are a verified render of these inputs."""
    if out_root is None:
        return None
    try:
        record = json.loads(_record_path(render_key(spec, out_root)).read_text())
    except (OSError, ValueError):
        return None
    folder = Path(out_root) / spec.name
    files = {}
    for rel, digest in record.get("files", {}).items():
        try:
            data = (folder / rel).read_bytes()
        except OSError:
            return None
        if sha256(data) != digest:
            return None
        files[rel] = data
    return files or None


def remember(spec: ModelSpec, out_root: Path | None, files: dict[str, bytes]) -> None:
    """Record a full render's file hashes (best effort: a cache that cannot be written only
    means the next run derives again)."""
    if out_root is None:
        return
    path = _record_path(render_key(spec, out_root))
    record = {"model": spec.name, "files": {rel: sha256(data) for rel, data in sorted(files.items())}}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(record).encode())
    except OSError:
        pass
