"""`wmrgen derive` under faults (issue 27, item 5): a kill at any point of a write leaves each
model folder whole (the old one or the new one), the next run removes what a killed run left
and is not refused after a failed first write, workers die with their parent, and the folder
lock lives with the folder.

Kills are injected at named points ($WMRGEN_TEST_FAULT, wmrgen.base.owned.fault_point): the
process kills itself with SIGKILL there, so every test knows exactly where it was stopped."""

from __future__ import annotations

import errno
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import derive.tree as tree
from derive.tree import STAGING, diff_tree, write_tree
from wmrgen.base.owned import FAULT_ENV, is_temporary, locked, sha256

from .conftest import MODELS
from .test_output_safety import _variant, index, rendered

A, B = b"\n/*A*/\n", b"\n/*B*/\n"
USER = {"c/main.c": "int main(void) { return 0; }\n", "mine/notes.txt": "my notes\n"}


def _put_user_files(folder: Path) -> None:
    for rel, text in USER.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)
    os.symlink("c/main.c", folder / "latest")


def _user_files_intact(folder: Path) -> None:
    for rel, text in USER.items():
        assert (folder / rel).read_text() == text, rel
    assert os.readlink(folder / "latest") == "c/main.c"


def _whole(out: Path, variants: dict[bytes, dict[bytes, bytes]]) -> bytes:
    """Which variant the model folder out/paper holds, checking that it holds all of it and
    nothing of the other (and the user's files)."""
    folder = out / "paper"
    man = (folder / "manifest.json").read_bytes()
    tags = [tag for tag, files in variants.items() if files["paper/manifest.json"] == man]
    assert tags, "the manifest is neither the old one nor the new one"
    for rel, data in variants[tags[0]].items():
        assert (out / rel).read_bytes() == data, f"{rel} is not from the same run as the manifest: a mixed folder"
    _user_files_intact(folder)
    return tags[0]


def _write_with_fault(out: str, files: dict[str, bytes], fault: str, two_renames: bool) -> None:
    os.environ[FAULT_ENV] = fault
    if two_renames:  # as on a system without renameat2's RENAME_EXCHANGE
        tree.exchange = lambda a, b: False
    write_tree(files, Path(out), index)


def _killed_write(out: Path, files: dict[str, bytes], fault: str, two_renames: bool = False) -> int | None:
    """Run write_tree in a child process that kills itself at `fault`; its exit code
    (-SIGKILL if the point was reached, 0 if the write went through without reaching it)."""
    p = multiprocessing.get_context("fork").Process(target=_write_with_fault, args=(str(out), files, fault,
                                                                                    two_renames))
    p.start()
    p.join(120)
    return p.exitcode


def _named_by_wmrgen(out: Path) -> list[Path]:
    """What an interrupted write leaves: temporaries and the staging folder."""
    return sorted(p for p in out.rglob("*") if is_temporary(p) or p.name == STAGING)


@pytest.mark.parametrize("swap", ["exchange", "two renames"])
def test_a_kill_at_any_point_leaves_the_old_or_the_new_model_folder(tmp_path, swap):
    """kill -9 after each file a regeneration writes, after staging, between the two renames
    (where there is no atomic exchange), after the swap and while the old folder is emptied:
    out/paper is always one whole run's folder, the user's files (a file, one in a folder of
    their own, a symlink) are always at their paths, and the next run completes the job."""
    out = tmp_path / "out"
    variants = {A: _variant(rendered("paper"), A), B: _variant(rendered("paper"), B)}
    write_tree(variants[A], out, index)
    _put_user_files(out / "paper")
    two_renames = swap == "two renames"
    current = A
    k = 0
    while True:  # a kill after the k-th file written, until a write goes through without reaching it
        k += 1
        target = B if current == A else A
        code = _killed_write(out, variants[target], f"file-written:{k}", two_renames)
        if code == 0:
            break
        assert code == -signal.SIGKILL, (k, code)
        current = _whole(out, variants)
    assert k > 50  # every file of the folder (and the index) was a point
    current = _whole(out, variants)
    assert current == target
    for fault in ["staged", *(["moved-old"] if two_renames else []), "swapped", "removed:1", "removed:20"]:
        target = B if current == A else A
        with locked(out):  # what the last kill left, so that the kill comes in this write, not in that cleanup
            tree.recover_staging(out)
        assert _killed_write(out, variants[target], fault, two_renames) == -signal.SIGKILL, fault
        if fault == "moved-old":  # the one moment with no folder at out/paper: the next run puts it back
            assert not (out / "paper").exists()
            with locked(out):
                notes = tree.recover_staging(out)
            assert any("back" in n for n in notes), notes
        current = _whole(out, variants)
        if fault in ("staged", "moved-old"):
            assert current != target  # not yet swapped: still the old folder
        else:
            assert current == target
    plan = write_tree(variants[B if current == A else A], out, index)
    assert _named_by_wmrgen(out) == [], plan.notes
    _whole(out, variants)


def _other_model() -> dict[str, bytes]:
    """A tiny model folder of another model (a run that does not write paper)."""
    data = b"another model\n"
    man = {"generator": "wmrgen derive", "files": {"a.txt": sha256(data)}}
    return {"other/a.txt": data, "other/manifest.json": (json.dumps(man) + "\n").encode()}


def test_what_a_killed_write_left_is_removed_by_the_next_run(tmp_path):
    """A kill while a temporary is written, after staging, after the swap and while the old
    folder is emptied leaves a temporary or a staging folder; the next run, even one that writes
    another model only, removes them and says so, and leaves what wmrgen did not write:
    a user's file in the staging folder, a folder there not named like a staging folder, a
    staged file that differs from what its manifest records."""
    out = tmp_path / "out"
    variants = {A: _variant(rendered("paper"), A), B: _variant(rendered("paper"), B)}
    write_tree(variants[A], out, index)
    _put_user_files(out / "paper")
    current = A
    for fault in ("temporary-written:3", "staged", "swapped", "removed:2"):
        target = B if current == A else A
        assert _killed_write(out, variants[target], fault) == -signal.SIGKILL, fault
        assert _named_by_wmrgen(out), fault  # it did leave something
        plan = write_tree(_other_model(), out, None)
        assert _named_by_wmrgen(out) == [], (fault, _named_by_wmrgen(out))
        assert any("removed" in n for n in plan.notes), (fault, plan.notes)
        current = _whole(out, variants)
    # entries there that wmrgen did not write stay
    staging = out / STAGING
    (staging / "paper.not-a-tag.new").mkdir(parents=True)
    (staging / "paper.not-a-tag.new" / "mine.txt").write_text("mine\n")
    (staging / "readme.txt").write_text("mine\n")
    assert _killed_write(out, variants[B if current == A else A], "staged") == -signal.SIGKILL
    stage = next(p for p in staging.iterdir() if p.name.endswith(".new") and "not-a-tag" not in p.name)
    (stage / "mine.txt").write_text("mine\n")  # a file of no run, in a staging folder
    (stage / "equations.md").write_text("edited\n")  # listed in its manifest, with other bytes
    plan = write_tree(_other_model(), out, None)
    assert (staging / "paper.not-a-tag.new" / "mine.txt").read_text() == "mine\n"
    assert (staging / "readme.txt").read_text() == "mine\n"
    assert (stage / "mine.txt").read_text() == "mine\n" and (stage / "equations.md").read_text() == "edited\n"
    assert sorted(p.name for p in stage.rglob("*")) == ["equations.md", "mine.txt"]  # the rest was ours
    assert any(f"kept {stage}" in n and "mine.txt" in n for n in plan.notes), plan.notes
    _whole(out, variants)


def test_after_a_failed_first_write_the_next_run_is_not_refused(tmp_path, monkeypatch):
    """Disk full (ENOSPC on the 5th file) or a kill -9 during the first write into a fresh
    --out: the next run writes the folder (before, it refused: the folder "holds files that
    wmrgen did not write")."""
    files = rendered("paper")
    out = tmp_path / "fresh"
    real = os.fsync
    calls = []

    def disk_full(fd):
        calls.append(fd)
        if len(calls) == 5:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(os, "fsync", disk_full)
    with pytest.raises(OSError, match="No space left"):
        write_tree(files, out, index)
    monkeypatch.setattr(os, "fsync", real)
    assert len(calls) == 5
    write_tree(files, out, index)
    assert diff_tree(files, out, index) == []
    assert _named_by_wmrgen(out) == []

    out = tmp_path / "fresh-killed"
    assert _killed_write(out, files, "file-written:5") == -signal.SIGKILL
    write_tree(files, out, index)
    assert diff_tree(files, out, index) == []
    assert _named_by_wmrgen(out) == []


def test_a_user_file_created_while_the_folder_is_staged_is_kept(tmp_path, monkeypatch):
    """A file the user puts into the model folder after it was staged (so it is not linked into
    the new folder) is not lost with the old folder: it stays there, and the run names it."""
    out = tmp_path / "out"
    write_tree(_variant(rendered("paper"), A), out, index)
    real = tree.fault_point

    def user_writes(name):
        if name == "staged":
            (out / "paper" / "late.txt").write_text("late\n")
        real(name)

    monkeypatch.setattr(tree, "fault_point", user_writes)
    plan = write_tree(_variant(rendered("paper"), B), out, index)
    kept = [p for p in (out / STAGING).rglob("late.txt")]
    assert len(kept) == 1 and kept[0].read_text() == "late\n"
    assert any("kept" in n and "late.txt" in n for n in plan.notes), plan.notes


HOLD = textwrap.dedent("""
    import os, sys, time
    import derive.pipeline

    def hold(args):
        open(os.path.join(sys.argv[1], f"worker-{os.getpid()}"), "w").close()
        while True:
            time.sleep(3600)

    derive.pipeline._render_path = hold  # each worker stops at its first model, for good
    from wmrgen.cli import main
    sys.exit(main(["derive", "--model", sys.argv[2], "--model", sys.argv[3], "--out", sys.argv[4],
                   "--jobs", "2", "--full", "--quiet"]))
""")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_workers_die_with_their_parent(tmp_path, sig):
    """`wmrgen derive --jobs 2` killed while its two workers derive: the workers end too
    (before, they derived on for a minute and more).  The workers are held at their first model,
    so they are surely running when the parent is killed."""
    marks = tmp_path / "marks"
    marks.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(marks), str(MODELS / "paper.toml"),
                             str(MODELS / "smooth.toml"), str(tmp_path / "out")], cwd=tmp_path)
    pids: list[int] = []
    try:
        guard = time.monotonic() + 300  # a hang guard, not a timing assertion
        while len(pids) < 2:
            assert proc.poll() is None and time.monotonic() < guard, "the workers did not start"
            time.sleep(0.05)
            pids = [int(p.name.split("-")[1]) for p in marks.iterdir()]
        proc.send_signal(sig)
        proc.wait(60)
        guard = time.monotonic() + 60
        while any(_alive(p) for p in pids) and time.monotonic() < guard:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids), "a worker outlived its parent"
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in pids:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/locks")
def test_two_writers_with_different_tmpdirs_exclude_each_other(tmp_path, monkeypatch):
    """The lock is a file in the output folder: a second writer whose TMPDIR differs waits
    for the first (seen in /proc/locks as a blocked waiter) and enters once it is released."""
    import tempfile
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "tmp-a").mkdir()
    (tmp_path / "tmp-b").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp-a"))
    second = textwrap.dedent(f"""
        from wmrgen.base.owned import locked
        with locked({str(out)!r}):
            print("entered", flush=True)
    """)
    with locked(out):
        proc = subprocess.Popen([sys.executable, "-c", second], stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "TMPDIR": str(tmp_path / "tmp-b")})
        try:
            guard = time.monotonic() + 120  # a hang guard, not a timing assertion
            while not any(line.split()[1:2] == ["->"] and line.split()[5:6] == [str(proc.pid)]
                          for line in Path("/proc/locks").read_text().splitlines()):
                assert proc.poll() is None, "the second writer took the lock while the first held it"
                assert time.monotonic() < guard, "the second writer neither waited nor entered"
                time.sleep(0.05)
        except BaseException:
            proc.kill()
            raise
    out_text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0 and out_text == "entered\n"
