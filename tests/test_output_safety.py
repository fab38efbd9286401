"""The pipeline never loses a user's data: it writes only the files it owns (listed in a
model folder's manifest, plus its marked index), atomically, under a lock."""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from derive.tree import INDEX, diff_tree, owned_files, write_tree
from wmrgen.base.errors import OwnershipError
from wmrgen.base.owned import locked, sha256

from .conftest import GENERATED, MODELS, ROOT


@functools.cache
def rendered(*names: str) -> dict[str, bytes]:
    from derive.pipeline import render_all
    files, _ = render_all([MODELS / f"{n}.toml" for n in names])
    return files


def index(out_root, files):
    from derive.pipeline import index_readme
    return index_readme(out_root, files)


def _fresh(tmp_path) -> Path:
    out = tmp_path / "out"
    write_tree(rendered("paper"), out, index)
    return out


def test_a_users_file_in_a_model_folder_survives(tmp_path):
    out = _fresh(tmp_path)
    main_c = out / "paper" / "c" / "main.c"
    main_c.write_text("int main(void) { return 0; }\n")
    write_tree(rendered("paper"), out, index)
    assert main_c.read_text() == "int main(void) { return 0; }\n"
    assert "c/main.c" not in owned_files(out / "paper")
    # and --check does not call it stale: it is not ours
    assert diff_tree(rendered("paper"), out, index) == []


def test_a_users_readme_is_not_overwritten(tmp_path):
    out = tmp_path / "project"
    out.mkdir()
    (out / INDEX).write_text("# my project\n")
    plan = write_tree(rendered("paper"), out, index)
    assert (out / INDEX).read_text() == "# my project\n"
    assert any("not wmrgen's index" in n for n in plan.notes)
    assert (out / "paper" / "manifest.json").exists()


def test_deriving_one_model_keeps_the_others_in_the_index(tmp_path):
    out = tmp_path / "generated"
    shutil.copytree(GENERATED, out)
    write_tree(rendered("unequal_wheels"), out, index)
    text = (out / INDEX).read_text()
    assert "`paper`" in text and "`unequal_wheels`" in text
    # the whole tree still checks clean against a full regeneration
    assert diff_tree(rendered("paper", "unequal_wheels"), out, index) == []


def test_a_hand_edited_generated_file_is_refused_unless_forced(tmp_path):
    out = _fresh(tmp_path)
    eq = out / "paper" / "equations.md"
    eq.write_text("my notes\n")
    files = dict(rendered("paper"))
    files["paper/equations.md"] = files["paper/equations.md"] + b"\nnew line\n"
    with pytest.raises(OwnershipError, match="edited by hand"):
        write_tree(files, out, index)
    assert eq.read_text() == "my notes\n"  # nothing was written
    write_tree(files, out, index, force=True)
    assert eq.read_bytes() == files["paper/equations.md"]


def test_a_file_of_the_same_name_not_written_by_wmrgen_is_refused(tmp_path):
    out = tmp_path / "out"
    (out / "paper").mkdir(parents=True)
    (out / "paper" / "equations.md").write_text("mine\n")
    with pytest.raises(OwnershipError, match="did not write"):
        write_tree(rendered("paper"), out, index)
    assert (out / "paper" / "equations.md").read_text() == "mine\n"
    assert not (out / "paper" / "manifest.json").exists()


def test_stale_owned_files_go_and_unowned_ones_stay(tmp_path):
    out = _fresh(tmp_path)
    man_path = out / "paper" / "manifest.json"
    man = json.loads(man_path.read_text())
    old = out / "paper" / "casadi" / "old_function.casadi"
    old.write_bytes(b"stale")
    man["files"]["casadi/old_function.casadi"] = sha256(b"stale")
    man_path.write_text(json.dumps(man))
    mine = out / "paper" / "casadi" / "my_function.casadi"
    mine.write_bytes(b"mine")
    problems = diff_tree(rendered("paper"), out, index)
    assert "stale (no longer generated): paper/casadi/old_function.casadi" in problems
    assert not any("my_function" in p for p in problems)
    write_tree(rendered("paper"), out, index)
    assert not old.exists() and mine.read_bytes() == b"mine"


def test_a_write_that_fails_midway_leaves_whole_files(tmp_path, monkeypatch):
    """Each file is written to a temporary file and renamed: a failure leaves the old file
    whole and no temporary file behind."""
    out = _fresh(tmp_path)
    files = {k: v + b"\n" if k.endswith(".md") else v for k, v in rendered("paper").items()}
    eq = out / "paper" / "equations.md"
    before = eq.read_bytes()
    real = os.replace

    def failing(src, dst):
        if str(dst).endswith("equations.md"):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError):
        write_tree(files, out, index)
    assert eq.read_bytes() == before
    assert not list(out.rglob("*.wmrgen-tmp"))


def test_the_lock_keeps_a_second_writer_out(tmp_path):
    out = _fresh(tmp_path)
    files = {k: v + b"\n" if k.endswith("equations.md") else v for k, v in rendered("paper").items()}
    done = threading.Event()

    def second():
        write_tree(files, out, index)
        done.set()

    with locked(out):
        t = threading.Thread(target=second)
        t.start()
        time.sleep(0.5)
        assert not done.is_set()  # waiting for the lock
        assert (out / "paper" / "equations.md").read_bytes() != files["paper/equations.md"]
    t.join(30)
    assert done.is_set() and (out / "paper" / "equations.md").read_bytes() == files["paper/equations.md"]


def _variant(files: dict[str, bytes], tag: bytes) -> dict[str, bytes]:
    """The rendered files with every text file changed, and a manifest that records them."""
    out = {k: (v + tag if k.endswith((".md", ".c", ".h")) else v) for k, v in files.items()}
    man = json.loads(out["paper/manifest.json"])
    man["files"] = {rel: sha256(out[f"paper/{rel}"]) for rel in man["files"]}
    out["paper/manifest.json"] = (json.dumps(man, indent=1) + "\n").encode()
    return out


def _writer(out: str, tag: bytes, rounds: int) -> None:
    files = _variant(rendered("paper"), tag)
    for _ in range(rounds):
        write_tree(files, Path(out), index, force=True)


def test_two_regenerations_at_once_leave_one_whole_tree(tmp_path):
    out = _fresh(tmp_path)
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(str(out), tag, 4)) for tag in (b"\n/*A*/\n", b"\n/*B*/\n")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    man = json.loads((out / "paper" / "manifest.json").read_text())
    for rel, digest in man["files"].items():
        assert sha256((out / "paper" / rel).read_bytes()) == digest, rel  # every file from the same run


def test_cli_writes_a_users_model_outside_the_repository(tmp_path):
    """`wmrgen derive --model FILE --out DIR` writes DIR/<model>/ and a marked index, and the
    runtime loads the folder by its path."""
    model = tmp_path / "my_robot.toml"
    model.write_text((MODELS / "paper.toml").read_text().replace('name = "paper"', 'name = "my_robot"'))
    out = tmp_path / "models_out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(model), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "my_robot" / "manifest.json").exists() and (out / INDEX).exists()
    import wmrgen
    m = wmrgen.Model(out / "my_robot")
    assert m.name == "my_robot" and m.model_file_path is not None
    assert m.model_file_path.resolve() == model.resolve()
    assert ROOT not in (out / "my_robot").resolve().parents


def test_written_files_get_ordinary_permissions(tmp_path):
    """Atomic writes go through a 0600 temporary file; the result has the permissions a
    plain open() gives (0666 less the umask), so other users can read generated code."""
    import os
    import stat

    from wmrgen.base.owned import write_atomic
    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "a.txt", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644


def test_temporaries_of_an_interrupted_write_are_removed_by_the_next(tmp_path):
    """A killed write leaves `.README.md.<random>.wmrgen-tmp`; the next write_tree removes such
    temporaries (recognised by name, beside the index and in the model folders it writes) and
    says so; a user's file of a similar name stays."""
    out = _fresh(tmp_path)
    left = [out / ".README.md.k3x9_a2b.wmrgen-tmp", out / "paper" / "c" / ".wmrgen_paper.c.0a1b2c3d4e5f.wmrgen-tmp"]
    for p in left:
        p.write_bytes(b"")
    mine = [out / ".mine.wmrgen-tmp", out / "paper" / "notes.txt", out / ".README.md.my notes.wmrgen-tmp"]
    for p in mine:
        p.write_text("keep\n")
    plan = write_tree(rendered("paper"), out, index)
    assert not any(p.exists() for p in left)
    assert all(p.read_text() == "keep\n" for p in mine)
    assert any("removed 2 temporary files" in n for n in plan.notes), plan.notes


def test_an_interrupt_while_a_temporary_is_created_leaves_none(tmp_path, monkeypatch):
    """Ctrl-C right after the temporary file is created (before anything is written to it)
    must not leave a 0-byte temporary behind."""
    out = _fresh(tmp_path)
    files = {k: v + b"\n" if k.endswith(".md") else v for k, v in rendered("paper").items()}
    real = os.open

    def interrupted(path, flags, *args, **kwargs):
        fd = real(path, flags, *args, **kwargs)
        if str(path).endswith(".wmrgen-tmp") and Path(path).name.startswith(".equations.md."):
            os.close(fd)
            raise KeyboardInterrupt
        return fd

    monkeypatch.setattr(os, "open", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_tree(files, out, index, force=True)
    monkeypatch.setattr(os, "open", real)
    assert not list(out.rglob("*.wmrgen-tmp"))


def test_the_index_is_written_after_every_model_file(tmp_path, monkeypatch):
    """An interrupted run must not leave an index that lists a model whose files are not all
    written: the tree-level files come last, when each model's whole folder is in place."""
    import derive.tree as tree
    out = tmp_path / "out"
    files = rendered("paper")
    order = []
    real = tree.write_atomic

    def recording(path, data):
        rel = path.relative_to(out).as_posix()
        in_place = all((out / r).is_file() and (out / r).read_bytes() == d for r, d in files.items())
        order.append((rel, in_place))
        real(path, data)

    monkeypatch.setattr(tree, "write_atomic", recording)
    write_tree(files, out, {INDEX: index_readme_of, "model_file.md": index_readme_of})
    top = [k for k, (rel, _) in enumerate(order) if "/" not in rel]
    assert len(top) == 2 and top == list(range(len(order) - 2, len(order))), order[:3] + order[-3:]
    assert all(in_place for rel, in_place in order if "/" not in rel), order[-3:]
    assert not any(in_place for rel, in_place in order if "/" in rel)  # the folder appears at once, whole


def index_readme_of(out_root, files):
    from derive.pipeline import index_readme
    return index_readme(out_root, files)


def test_a_read_only_out_is_refused_before_the_derivation(tmp_path, monkeypatch, capsys):
    """`wmrgen derive --out RO` on a folder that cannot be written ends at once with one line
    (before, it derived for a minute and then failed writing).  The folder is made read-only;
    as root (who may write anyway) the file system's refusal is simulated on creating files in it."""
    import errno

    import derive.pipeline
    from wmrgen import cli
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    real = os.open

    def refusing(path, flags, *args, **kwargs):
        if flags & os.O_CREAT and str(path).startswith(str(ro) + "/"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real(path, flags, *args, **kwargs)

    def no_derivation(*args, **kwargs):
        raise AssertionError("the derivation ran although --out cannot be written")

    monkeypatch.setattr(os, "open", refusing)
    monkeypatch.setattr(derive.pipeline, "render_all", no_derivation)
    try:
        for out in (ro, ro / "sub" / "folder"):
            code = cli.main(["derive", "--model", str(MODELS / "paper.toml"), "--out", str(out), "--jobs", "1"])
            err = capsys.readouterr().err.strip()
            assert code == 2 and len(err.splitlines()) == 1, (code, err)
            assert err.startswith(f"error: --out {out}: cannot write into {ro}"), err
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_write_new_never_replaces_a_file_and_leaves_no_temporary(tmp_path):
    from wmrgen.base.owned import TMP_SUFFIX, write_new
    target = tmp_path / "out.fmu"
    write_new(target, b"first")
    assert target.read_bytes() == b"first"
    with pytest.raises(FileExistsError):
        write_new(target, b"second")
    assert target.read_bytes() == b"first"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(TMP_SUFFIX)]
