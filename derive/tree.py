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
* Each model folder is replaced as a whole: the new folder is built in a staging folder
  beside it (``<out>/.wmrgen-staging/<model>.<random>.new``: the new files, and hard links to
  every file in the old folder that the pipeline does not own, so a user's file is at its
  path at every instant), then swapped with the old one in one step (Linux renameat2
  RENAME_EXCHANGE; elsewhere two renames, and the next run puts the old folder back if it
  was killed between them).  A kill at any moment leaves the old folder or the new one,
  never a mix.  The old folder is then emptied of what is ours (files its manifest lists,
  and links to files that are in the new folder); anything else in it stays and is named.
  Where a folder cannot be staged (a symlinked model folder, a user's file on another file
  system) it is written in place, file by file, as before, and the run says so.
* Every file is written to a temporary file and renamed (atomic on POSIX); temporaries and
  staging folders an interrupted run left are removed by the next one (recognised by name,
  and emptied only of files the pipeline wrote).  The index is written last.  The whole write
  phase holds an exclusive lock on the output folder (``<out>/.wmrgen.lock``), so two
  regenerations at once cannot interleave their files.
* The index lists every model folder present (not only the ones just derived), so
  deriving one model keeps the others listed.
"""

from __future__ import annotations

import contextlib
import difflib
import json
import os
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from wmrgen.base.errors import OwnershipError
from wmrgen.base.owned import (
    exchange,
    fault_point,
    is_temporary,
    locked,
    remove_stale_temporaries,
    sha256,
    write_atomic,
)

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
    folders: dict[str, dict[str, bytes]] = field(default_factory=dict)  # model -> its whole new folder, if it changes
    force: bool = False


def _model_folders(files: dict[str, bytes]) -> list[str]:
    return sorted({rel.split("/", 1)[0] for rel in files if "/" in rel})


def plan(files: dict[str, bytes], out_root: Path, index=None, force: bool = False) -> Plan:
    """Compare the rendered files of some model folders ({'<model>/<rel>': bytes}) with the
    tree on disk and decide what to write and delete, refusing what is not ours.

    index: the tree-level files, {name: render(out_root, files) -> text} (a bare callable: the
    index README), rendered for the tree as it will be."""
    pl = Plan(force=force)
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
        if any(k.startswith(model + "/") for k in (*pl.write, *pl.delete)):
            pl.folders[model] = new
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

    Each model folder that changes is replaced as a whole (_replace_folder); then the
    tree-level files (the index) are written, last, so that the index never lists a model
    whose folder is not in place.  Notes on what could not be done the usual way go to
    pl.notes."""
    if pl.refused:
        raise OwnershipError(pl.refused[0] + (f" (and {len(pl.refused) - 1} more)" if len(pl.refused) > 1 else ""))
    models = sorted({rel.split("/", 1)[0] for rel in (*pl.write, *pl.delete) if "/" in rel})
    for model in models:
        writes = {rel.split("/", 1)[1]: data for rel, data in pl.write.items() if rel.startswith(model + "/")}
        deletes = [rel.split("/", 1)[1] for rel in pl.delete if rel.startswith(model + "/")]
        if model in pl.folders:
            _replace_folder(out_root, model, pl.folders[model], pl)
        else:  # a plan made by hand, without the whole folder: file by file
            _write_in_place(out_root / model, writes, deletes)
    for rel in sorted(r for r in pl.write if "/" not in r):
        write_atomic(out_root / rel, pl.write[rel])
    return len(pl.write) + len(pl.delete)


def _write_in_place(folder: Path, writes: dict[str, bytes], deletes: list[str]) -> None:
    """Write a model folder file by file: its files, then the removal of the owned files no
    longer generated, then its manifest (a manifest never lists a file not yet written, and an
    interrupted run still owns what it did not remove).  Not atomic as a whole."""
    for rel in sorted(r for r in writes if r != MANIFEST):
        write_atomic(folder / rel, writes[rel])
    for rel in deletes:
        with contextlib.suppress(FileNotFoundError):
            (folder / rel).unlink()
    if MANIFEST in writes:
        write_atomic(folder / MANIFEST, writes[MANIFEST])


STAGING = ".wmrgen-staging"  # in the output folder: the staging folders of model folders being replaced


class _CannotStage(Exception):
    """A user's entry in a model folder cannot be linked into a staging folder."""


def _stage_entry(name: str) -> tuple[str, str] | None:
    """(model, kind) of a staging folder's name ``<model>.<12 hex>.<new|old>``, else None."""
    parts = name.rsplit(".", 2)
    if len(parts) != 3 or not parts[0] or parts[2] not in ("new", "old"):
        return None
    tag = parts[1]
    if len(tag) != 12 or any(c not in "0123456789abcdef" for c in tag):
        return None
    return parts[0], parts[2]


def _same(a: Path, b: Path) -> bool:
    """Whether two paths name the same file (a hard link, or the same symlink), not following links."""
    try:
        return os.path.samestat(os.lstat(a), os.lstat(b))
    except OSError:
        return False


def _walk_entries(folder: Path, topdown: bool = True):
    """(folder, its subfolders, its other entries) below `folder`, not following symlinks:
    a symlink to a folder counts as an entry, not a folder.  Unreadable folders raise."""
    def fail(exc):
        raise exc
    for dirpath, dirnames, filenames in os.walk(folder, topdown=topdown, onerror=fail):
        here = Path(dirpath)
        links = [d for d in dirnames if (here / d).is_symlink()]
        dirnames[:] = [d for d in dirnames if d not in links]
        yield here, dirnames, sorted(filenames + links)


def _fill_stage(stage: Path, live: Path, new: dict[str, bytes], old_owned: dict[str, str | None]) -> None:
    """Put the whole new model folder into `stage`: its manifest first (a staging folder that
    holds anything names what is ours in it), then the rendered files (a file unchanged on
    disk is hard-linked rather than written again), then a hard link to every entry of the old
    folder the pipeline does not own, in folders with the old folders' permissions."""
    for rel in [MANIFEST, *sorted(r for r in new if r != MANIFEST)]:
        src, dst = live / rel, stage / rel
        if src.is_file() and not src.is_symlink() and src.read_bytes() == new[rel]:
            dst.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(src, dst, follow_symlinks=False)
                fault_point("file-written")
                continue
            except OSError:
                pass
        write_atomic(dst, new[rel])
    if not live.is_dir():
        return
    modes = {}
    try:
        for here, _dirs, entries in _walk_entries(live):
            rel_dir = here.relative_to(live)
            (stage / rel_dir).mkdir(exist_ok=True)
            modes[stage / rel_dir] = os.lstat(here).st_mode & 0o7777
            for name in entries:
                rel = (rel_dir / name).as_posix()
                if rel in new or rel in old_owned or is_temporary(Path(name)):
                    continue  # replaced, no longer generated, or left by an interrupted write
                os.link(here / name, stage / rel, follow_symlinks=False)
                fault_point("file-written")
    except OSError as exc:
        raise _CannotStage(f"{exc.filename or live}: {exc.strerror or exc}") from None
    for path, mode in modes.items():  # last: a read-only folder of the user's is filled first
        os.chmod(path, mode)


def clear_folder(folder: Path, live: Path, force: bool = False) -> list[Path]:
    """Empty a staging folder (or a model folder swapped out of its place) of what is ours,
    and remove it if nothing else is left: the temporaries of interrupted writes (by name),
    links to the same file as the one at the same path in the live folder `live` (removing a
    second name loses nothing), the files its own manifest lists with their recorded bytes
    (any bytes with force), and the manifest.  Returns what stays (not ours: never removed)."""
    folder = Path(folder)
    owned = owned_files(folder)
    kept: list[Path] = []
    for here, dirnames, entries in _walk_entries(folder, topdown=False):
        for name in entries:
            path = here / name
            rel = path.relative_to(folder).as_posix()
            if rel == MANIFEST and here == folder:
                continue  # last: it says what the rest is
            ours = (is_temporary(path) and path.is_file() and not path.is_symlink()) or _same(path, live / rel)
            if not ours and rel in owned and path.is_file() and not path.is_symlink():
                ours = force or owned[rel] is None or sha256(path.read_bytes()) == owned[rel]
            if ours:
                try:
                    path.unlink()
                    fault_point("removed")
                    continue
                except OSError:  # e.g. a folder without write permission: it stays, and is named
                    pass
            kept.append(path)
        for d in dirnames:
            with contextlib.suppress(OSError):
                (here / d).rmdir()  # only if empty
    man = folder / MANIFEST
    if man.is_file() and not man.is_symlink():
        if _same(man, live / MANIFEST) or (read_manifest(folder) or {}).get("generator") == "wmrgen derive":
            man.unlink()
        else:
            kept.append(man)
    with contextlib.suppress(OSError):
        folder.rmdir()
    return sorted(kept)


def _kept_note(folder: Path, kept: list[Path]) -> str:
    return (f"kept {folder}: it holds {len(kept)} file{'s' if len(kept) != 1 else ''} wmrgen did not write "
            f"({', '.join(str(p.relative_to(folder)) for p in kept[:3])}{', ...' if len(kept) > 3 else ''}); "
            f"move them where you want them and remove the folder")


def _replace_folder(out_root: Path, model: str, new: dict[str, bytes], pl: Plan) -> None:
    """Replace the model folder out_root/<model> by one holding exactly `new` and the old
    folder's entries that are not ours, in one step (see the module's docstring)."""
    live = out_root / model
    if live.exists() and not live.is_dir():
        raise OwnershipError(f"{live} exists and is not a folder: refusing to replace it")
    if live.is_symlink():
        pl.notes.append(f"{live} is a symlink: written in place, file by file (not as a whole)")
        _write_in_place(live, {r: d for r, d in new.items() if not (live / r).is_file()
                               or (live / r).read_bytes() != d}, _deletions(pl, model))
        return
    container = out_root / STAGING
    container.mkdir(exist_ok=True)
    tag = secrets.token_hex(6)
    stage = container / f"{model}.{tag}.new"
    stage.mkdir()
    old_owned = owned_files(live) if live.is_dir() else {}
    swapped_out: Path | None = None
    try:
        try:
            _fill_stage(stage, live, new, old_owned)
        except _CannotStage as exc:
            clear_folder(stage, live)
            pl.notes.append(f"{model}: written in place, file by file (not as a whole): cannot link {exc} "
                            f"into a staging folder")
            _write_in_place(live, {r: d for r, d in new.items() if not (live / r).is_file()
                                   or (live / r).read_bytes() != d}, _deletions(pl, model))
            return
        with contextlib.suppress(OSError):
            os.chmod(stage, os.lstat(live).st_mode & 0o7777)
        fault_point("staged")
        if not live.exists():
            os.rename(stage, live)
        elif exchange(stage, live):
            swapped_out = stage
        else:  # two steps; a kill between them is repaired by the next run (recover_staging)
            old = container / f"{model}.{tag}.old"
            os.rename(live, old)
            try:
                fault_point("moved-old")
                os.rename(stage, live)
            except BaseException:
                os.rename(old, live)
                raise
            swapped_out = old
        fault_point("swapped")
    except BaseException:
        if stage.exists() and swapped_out is None:
            with contextlib.suppress(OSError):
                clear_folder(stage, live)
        raise
    finally:
        if swapped_out is not None:
            kept = clear_folder(swapped_out, live, force=pl.force)
            if kept:
                pl.notes.append(_kept_note(swapped_out, kept))
        with contextlib.suppress(OSError):
            container.rmdir()


def _deletions(pl: Plan, model: str) -> list[str]:
    return [rel.split("/", 1)[1] for rel in pl.delete if rel.startswith(model + "/")]


def recover_staging(out_root: Path) -> list[str]:
    """Repair what a killed run left in <out_root>/.wmrgen-staging (call it under the lock):
    a model folder moved out by a two-step swap and not yet replaced is put back, and every
    staging folder is emptied of what is ours (clear_folder) and removed.  Entries whose name
    is not a staging folder's are not touched.  Returns notes."""
    container = Path(out_root) / STAGING
    if container.is_symlink() or not container.is_dir():
        return []
    notes = []
    listed = [(e, _stage_entry(e.name)) for e in sorted(container.iterdir())]
    entries = [(e, parsed) for e, parsed in listed if parsed is not None and e.is_dir() and not e.is_symlink()]
    for e, (model, kind) in entries:
        live = Path(out_root) / model
        if kind == "old" and not live.exists() and not live.is_symlink():
            os.rename(e, live)
            notes.append(f"put {live} back: an interrupted run had moved it out to replace it")
    cleared = 0
    for e, (model, _kind) in entries:
        if not e.exists():
            continue
        kept = clear_folder(e, Path(out_root) / model)
        if kept:
            notes.append(_kept_note(e, kept))
        else:
            cleared += 1
    if cleared:
        notes.append(f"removed {cleared} staging folder{'s' if cleared != 1 else ''} an interrupted write left in "
                     f"{container}")
    with contextlib.suppress(OSError):
        container.rmdir()
    return notes


def remove_temporaries(out_root: Path, files: dict[str, bytes]) -> list[Path]:
    """Remove the temporaries that interrupted writes left (``.<name>.<random>.wmrgen-tmp``,
    recognised by name): beside the tree-level files, and anywhere in the model folders being
    written and in every other model folder of the tree (one with a wmrgen manifest), so a run
    that writes other models cleans up too.  Called under the lock, so no live writer's
    temporary is touched."""
    out_root = Path(out_root)
    removed = remove_stale_temporaries(out_root, recursive=False)
    folders = set(_model_folders(files))
    if out_root.is_dir():
        folders |= {p.name for p in out_root.iterdir() if p.is_dir() and not p.is_symlink()
                    and not p.name.startswith(".") and (read_manifest(p) or {}).get("generator") == "wmrgen derive"}
    for model in sorted(folders):
        removed += remove_stale_temporaries(out_root / model, recursive=True)
    return removed


def write_tree(files: dict[str, bytes], out_root: Path, index=None, force: bool = False,
               waiting: Callable[[], None] | None = None) -> Plan:
    """Plan and apply under the output folder's lock; returns the plan that was applied.
    What an earlier, interrupted write left (staging folders, temporaries) is repaired or
    removed first, and said so in the notes.  waiting: called if another process holds the lock."""
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    with locked(out_root, waiting):
        recovered = recover_staging(out_root)
        stale = remove_temporaries(out_root, files)
        pl = plan(files, out_root, index, force)
        pl.notes += recovered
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
