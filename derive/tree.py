"""The output tree of `wmrgen derive`: which files the pipeline owns, and writing them safely.

Rules (a user's files are never lost):

* The pipeline owns exactly the files listed in the ``files`` table of a model
  folder's ``manifest.json`` (with their SHA-256), the manifest itself, and the
  tree-level files (the index ``README.md``, the model-file reference) when their
  first line carries ``OWNED_MARK``.  Nothing
  else under the output folder is ever overwritten or deleted: a ``main.c`` a user
  put into ``generated/<model>/c/`` stays, and ``--out .`` leaves the user's own
  ``README.md`` alone (the index is then not written, and the run says so).
* An owned file whose bytes on disk differ from its recorded SHA-256 was edited by
  hand: it is neither overwritten nor deleted unless ``force`` is given.
* Every file is written to a temporary file in its own folder and renamed over the
  old one (atomic on POSIX); temporaries an interrupted run left are removed by the next
  one (by name).  The index is written last.  The whole write phase holds an exclusive lock on the
  output folder, so two regenerations at once cannot interleave their files.
* The index lists every model folder present (not only the ones just derived), so
  deriving one model keeps the others listed.
"""

from __future__ import annotations

import contextlib
import difflib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from wmrgen.errors import OwnershipError
from wmrgen.owned import locked, remove_stale_temporaries, sha256, write_atomic

MANIFEST = "manifest.json"
INDEX = "README.md"
INDEX_MARK = "<!-- written by `wmrgen derive`: the index of this folder; do not edit -->"


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a model folder, or None if there is none (or it is unreadable)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def owned_files(folder: Path) -> dict[str, str | None]:
    """{path relative to the model folder: recorded sha256} of the files a model folder's
    manifest says the pipeline wrote (the manifest itself not included).  A manifest of
    wmrgen 0.1 has no file table: its functions, C files and reports are owned, with no
    recorded hash (None: taken as unedited)."""
    man = read_manifest(folder)
    if not man or man.get("generator") != "wmrgen derive":
        return {}
    files = man.get("files")
    if isinstance(files, dict):
        out: dict[str, str | None] = {str(k): str(v) for k, v in files.items() if isinstance(k, str)}
    else:
        listed = [f.get("file") for f in man.get("functions", {}).values() if isinstance(f, dict)]
        listed += list(man.get("c_files", [])) + ["equations.md", "paper_check.md", "paper_check.json"]
        out = {str(k): None for k in listed if isinstance(k, str)}
    return {k: v for k, v in out.items() if ".." not in Path(k).parts and not Path(k).is_absolute()}


OWNED_MARK = "<!-- written by `wmrgen derive`"
TopFiles = dict[str, Callable[[Path, dict[str, bytes]], str]]


def _top(index) -> TopFiles:
    """The tree-level files: {name: renderer}; a bare renderer is the index README."""
    if index is None:
        return {}
    return dict(index) if isinstance(index, dict) else {INDEX: index}


def index_is_owned(out_root: Path, name: str = INDEX) -> bool:
    """A tree-level file is ours if it is absent or its first line carries our mark."""
    path = out_root / name
    if not path.exists():
        return True
    try:
        with path.open(encoding="utf-8") as fh:
            return fh.readline().startswith(OWNED_MARK)
    except (OSError, UnicodeDecodeError):
        return False


@dataclass
class Plan:
    """What writing a rendered tree would do."""

    write: dict[str, bytes] = field(default_factory=dict)  # rel path (from out_root) -> new bytes
    delete: list[str] = field(default_factory=list)  # owned files no longer generated
    unchanged: int = 0
    refused: list[str] = field(default_factory=list)  # lines explaining what is not ours to touch
    notes: list[str] = field(default_factory=list)


def _model_folders(files: dict[str, bytes]) -> list[str]:
    return sorted({rel.split("/", 1)[0] for rel in files if "/" in rel})


def plan(files: dict[str, bytes], out_root: Path, index=None, force: bool = False) -> Plan:
    """Compare the rendered files of some model folders ({'<model>/<rel>': bytes}) with the
    tree on disk and decide what to write and delete, refusing what is not ours.

    index: the tree-level files, {name: render(out_root, files) -> text} (a bare callable: the
    index README), rendered for the tree as it will be."""
    pl = Plan()
    for model in _model_folders(files):
        folder = out_root / model
        owned = owned_files(folder)
        has_manifest = (folder / MANIFEST).exists()
        new = {rel.split("/", 1)[1]: data for rel, data in files.items() if rel.startswith(model + "/")}
        if has_manifest and read_manifest(folder) is None and not force:
            pl.refused.append(f"{folder / MANIFEST} is not a wmrgen manifest: refusing to overwrite it "
                              f"(move it away, or pass --force)")
            continue
        if not has_manifest and folder.exists() and any(folder.iterdir()) and not force:
            clash = sorted(r for r in new if (folder / r).exists())
            if clash:
                pl.refused.append(f"{folder} holds files that wmrgen did not write ({', '.join(clash[:3])}"
                                  f"{', ...' if len(clash) > 3 else ''}): refusing to overwrite them "
                                  f"(choose another --out, or pass --force)")
                continue
        for rel, data in sorted(new.items()):
            path = folder / rel
            key = f"{model}/{rel}"
            if not path.exists():
                pl.write[key] = data
                continue
            old = path.read_bytes()
            if old == data:
                pl.unchanged += 1
                continue
            recorded = owned.get(rel, "")
            if rel == MANIFEST and has_manifest:
                pl.write[key] = data
            elif rel not in owned and not force:
                pl.refused.append(f"{path} exists and was not written by wmrgen derive: refusing to overwrite it")
            elif recorded is not None and recorded != sha256(old) and not force:
                pl.refused.append(f"{path} was edited by hand since it was generated: refusing to overwrite it "
                                  f"(move it away, or pass --force)")
            else:
                pl.write[key] = data
        for rel in sorted(set(owned) - set(new)):
            path = folder / rel
            if not path.exists():
                continue
            if owned[rel] is not None and sha256(path.read_bytes()) != owned[rel] and not force:
                pl.refused.append(f"{path} is no longer generated but was edited by hand: leaving it "
                                  f"(remove it yourself, or pass --force)")
                continue
            pl.delete.append(f"{model}/{rel}")
    for name, render in _top(index).items():
        if index_is_owned(out_root, name) or force:
            text = render(out_root, files).encode()
            path = out_root / name
            if path.exists() and path.read_bytes() == text:
                pl.unchanged += 1
            else:
                pl.write[name] = text
        else:
            pl.notes.append(f"{out_root / name} is not wmrgen's {'index' if name == INDEX else 'file'}: left as it is "
                            f"(not written)")
    return pl


def apply(pl: Plan, out_root: Path) -> int:
    """Carry out a plan (which must have no refusals); returns the number of files changed.

    Order: each model folder's files, then the owned files no longer generated are removed,
    then the model manifests (a manifest never lists a file not yet written, and an
    interrupted run still owns what it did not remove), and the tree-level files (the index)
    last, so that the index never lists a model whose files are not all written."""
    if pl.refused:
        raise OwnershipError(pl.refused[0] + (f" (and {len(pl.refused) - 1} more)" if len(pl.refused) > 1 else ""))
    def stage(rel: str) -> int:
        if "/" not in rel:
            return 2  # a tree-level file: the index, the model-file reference
        return 1 if rel.endswith("/" + MANIFEST) else 0
    order = sorted(pl.write, key=lambda rel: (stage(rel), rel))
    for rel in [r for r in order if stage(r) == 0]:
        write_atomic(out_root / rel, pl.write[rel])
    for rel in pl.delete:
        with contextlib.suppress(FileNotFoundError):
            (out_root / rel).unlink()
    for rel in [r for r in order if stage(r) > 0]:
        write_atomic(out_root / rel, pl.write[rel])
    return len(pl.write) + len(pl.delete)


def remove_temporaries(out_root: Path, files: dict[str, bytes]) -> list[Path]:
    """Remove the temporaries that interrupted writes left (``.<name>.<random>.wmrgen-tmp``,
    recognised by name): beside the tree-level files, and anywhere in the model folders
    being written.  Called under the lock, so no live writer's temporary is touched."""
    removed = remove_stale_temporaries(out_root, recursive=False)
    for model in _model_folders(files):
        removed += remove_stale_temporaries(out_root / model, recursive=True)
    return removed


def write_tree(files: dict[str, bytes], out_root: Path, index=None, force: bool = False) -> Plan:
    """Plan and apply under the output folder's lock; returns the plan that was applied.
    Temporaries of an earlier, interrupted write are removed first (and said so in the notes)."""
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    with locked(out_root):
        stale = remove_temporaries(out_root, files)
        pl = plan(files, out_root, index, force)
        if stale:
            pl.notes.append(f"removed {len(stale)} temporary file{'s' if len(stale) != 1 else ''} an interrupted "
                            f"write left in {out_root}")
        apply(pl, out_root)
    return pl


def diff_tree(files: dict[str, bytes], out_root: Path, index=None) -> list[str]:
    """Human-readable differences between the rendered files and the tree (for --check):
    missing and out-of-date files, and owned files that would no longer be generated.
    Files the pipeline does not own are not looked at."""
    out_root = Path(out_root)
    want = dict(files)
    for name, render in _top(index).items():
        if index_is_owned(out_root, name):
            want[name] = render(out_root, files).encode()
    problems = []
    for rel in sorted(want):
        path = out_root / rel
        if not path.exists():
            problems.append(f"missing: {rel}")
            continue
        old = path.read_bytes()
        if old == want[rel]:
            continue
        try:
            a, b = old.decode().splitlines(), want[rel].decode().splitlines()
        except UnicodeDecodeError:
            problems.append(f"out of date: {rel} (binary)")
            continue
        diff = list(difflib.unified_diff(a, b, f"{rel} (on disk)", f"{rel} (regenerated)", lineterm="", n=1))
        problems.append(f"out of date: {rel}\n" + "\n".join(diff[:40]) + ("\n..." if len(diff) > 40 else ""))
    for model in _model_folders(files):
        new = {rel.split("/", 1)[1] for rel in files if rel.startswith(model + "/")}
        for rel in sorted(set(owned_files(out_root / model)) - new):
            if (out_root / model / rel).exists():
                problems.append(f"stale (no longer generated): {model}/{rel}")
    return problems
