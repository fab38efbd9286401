"""Loading a model and its compiled core again is cheap, and still safe (issue 26 item 1,
issue 27 item 5).

* A second Model, Simulator or run_case of the same folder reads no generated file again:
  the manifest, the CasADi functions and the core are kept per process by their hashes,
  and each load checks the files by a stat (wmrgen/filecache.py).
* A file edited after a first load is hashed again on the next load and refused, even an
  edit in place of the same size whose modification time was put back.
* The C is checked against the manifest before it is built or loaded: C from another
  derivation is refused with a one-line error naming the file, never run.
* Concurrent first loads of the same core in several processes compile it once (a lock
  file beside the library in the cache folder).
"""

from __future__ import annotations

import builtins
import io
import os
import shutil
import subprocess
import sys
import time

import pytest

import wmrgen
from wmrgen import cbuild, filecache
from wmrgen.base.errors import GeneratedMismatch
from wmrgen.sim import Options, core

from .conftest import GENERATED, ROOT

OLD = 1_000_000_000 * 1_000_000_000  # 2001-09-09, in ns: a modification time far in the past


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A private copy of generated/paper whose files are old enough to be trusted by their
    stat (filecache.RACY_SECONDS lowered to 0.05 s, and waited for)."""
    dest = tmp_path / "paper"
    shutil.copytree(GENERATED / "paper", dest)
    for p in dest.rglob("*"):
        os.utime(p, ns=(OLD, OLD))
    monkeypatch.setattr(filecache, "RACY_SECONDS", 0.05)
    time.sleep(0.1)  # past the window of the change times the copy and utime set
    return dest


@pytest.fixture
def no_reads(monkeypatch):
    """A switch that makes every open() of a file under a folder fail (Python's open,
    pathlib's read_text/read_bytes): what a load does without reading."""
    real = builtins.open

    def arm(folder):
        root = str(folder)

        def guarded(file, *args, **kw):
            if isinstance(file, (str, os.PathLike)) and os.path.abspath(os.fspath(file)).startswith(root):
                raise AssertionError(f"read {file} again")
            return real(file, *args, **kw)
        monkeypatch.setattr(builtins, "open", guarded)
        monkeypatch.setattr(io, "open", guarded)
    return arm


def _flip_in_place(path) -> None:
    """Change one byte of a file in place (same size, same inode), then put its
    modification time back: only the change time tells.  In C, the last space becomes a
    tab (the C still compiles); elsewhere the middle byte flips one bit."""
    st = os.stat(path)
    data = bytearray(path.read_bytes())
    if path.suffix in (".c", ".h"):
        data[data.rindex(b" ")] = ord("\t")
    else:
        data[len(data) // 2] ^= 0x01
    with open(path, "r+b") as fh:
        fh.write(bytes(data))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = os.stat(path)
    assert (after.st_ino, after.st_size, after.st_mtime_ns) == (st.st_ino, st.st_size, st.st_mtime_ns)


@pytest.mark.compiler
def test_a_second_run_case_reads_no_generated_file(folder, no_reads):
    first = wmrgen.run_case("III", model=str(folder))  # loads, checks (and builds the core once per machine)
    out = wmrgen.Model(str(folder)).outputs("noslip", first.x[-1], (3.0, 5.0))
    no_reads(folder)
    again = wmrgen.run_case("III", model=str(folder))
    assert again.route == first.route == "c"
    assert (again.x[-1] == first.x[-1]).all() and len(again.switches) == len(first.switches)
    model = wmrgen.Simulator(str(folder)).model
    assert (model.outputs("noslip", first.x[-1], (3.0, 5.0))["normal_load"] == out["normal_load"]).all()


def test_an_edit_in_place_after_a_first_load_is_refused_on_the_next(folder):
    m = wmrgen.Model(str(folder))
    m.rhs("slip", [0.0] * 13, (1.0, 1.0))
    path = folder / "casadi" / "slip_rhs.casadi"
    _flip_in_place(path)  # same size, same inode, same modification time
    with pytest.raises(GeneratedMismatch) as info:
        wmrgen.Model(str(folder)).rhs("slip", [0.0] * 13, (1.0, 1.0))
    assert str(path) in str(info.value) and "does not match" in str(info.value)


def test_a_rewritten_manifest_is_read_again(folder):
    wmrgen.Model(str(folder)).rhs("slip", [0.0] * 13, (1.0, 1.0))
    manifest = folder / "manifest.json"
    text = manifest.read_text()
    sha = wmrgen.Model(str(folder)).manifest["functions"]["slip_rhs"]["sha256"]
    tmp = folder / "manifest.json.new"
    tmp.write_text(text.replace(sha, "0" * 64))  # same size
    os.replace(tmp, manifest)  # as wmrgen derive writes: a new inode
    os.utime(manifest, ns=(OLD, OLD))
    with pytest.raises(GeneratedMismatch) as info:
        wmrgen.Model(str(folder)).rhs("slip", [0.0] * 13, (1.0, 1.0))
    assert str(folder / "casadi" / "slip_rhs.casadi") in str(info.value) and "000000000000" in str(info.value)


@pytest.mark.compiler
def test_an_edit_of_the_c_after_a_first_load_is_refused_on_the_next(folder):
    sim = wmrgen.Simulator(str(folder), Options(integrator="c"))
    sim.run(torques=(3.0, 5.0), t_end=0.1)
    src = folder / "c" / "wmrgen_paper_hybrid.c"
    _flip_in_place(src)
    with pytest.raises(GeneratedMismatch) as info:
        wmrgen.Simulator(str(folder), Options(integrator="c")).run(torques=(3.0, 5.0), t_end=0.1)
    assert str(src) in str(info.value) and "manifest.json" in str(info.value)
    with pytest.raises(GeneratedMismatch):
        core.load_stepper(wmrgen.Model(str(folder)))
    with pytest.raises(GeneratedMismatch):
        cbuild.sources(wmrgen.Model(str(folder)), step=True)


def _mix(folder, other: str) -> None:
    """Put the C of another model's derivation, renamed to this model's prefix, into folder
    (what a half-finished or mixed derive could leave): it compiles, but its structs have
    other sizes than the manifest's."""
    src = GENERATED / other / "c"
    for f in src.glob(f"wmrgen_{other}*"):
        text = f.read_text().replace(f"wmrgen_{other}", "wmrgen_paper").replace(f"WMRGEN_{other.upper()}",
                                                                                  "WMRGEN_PAPER")
        (folder / "c" / f.name.replace(other, "paper")).write_text(text)


@pytest.mark.compiler
def test_c_of_another_derivation_is_refused_never_run(folder, tmp_path):
    _mix(folder, "unequal_wheels")
    env = {**os.environ, "WMRGEN_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "simulate", "--model", str(folder), "--torques", "3,5",
                           "--t-end", "1"], capture_output=True, text=True, env=env, timeout=600)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(folder / "c" / "wmrgen_paper_hybrid.c") in err and "does not match" in err, err
    assert not list((tmp_path / "cache").glob("libwmcore_*.so"))  # nothing was built from it


READY = """
import sys, time
from pathlib import Path
from wmrgen.model import Model
from wmrgen.sim import core
m = Model("paper")
Path(sys.argv[1]).write_text("ready")
while not Path(sys.argv[2]).exists():
    time.sleep(0.005)
print(core.load(m, progress=True).path)
"""


@pytest.mark.compiler
def test_concurrent_first_loads_compile_the_core_once(tmp_path):
    cache = tmp_path / "cache"
    env = {**os.environ, "WMRGEN_CACHE": str(cache), "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp_path)}
    go = tmp_path / "go"
    procs = []
    for k in range(3):  # each with a TMPDIR of its own: the lock must not live there
        tmpdir = tmp_path / f"tmp{k}"
        tmpdir.mkdir()
        procs.append(subprocess.Popen([sys.executable, "-c", READY, str(tmp_path / f"ready{k}"), str(go)],
                                      env={**env, "TMPDIR": str(tmpdir)}, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    deadline = time.monotonic() + 300
    while not all((tmp_path / f"ready{k}").exists() for k in range(3)):  # all imported, none has built
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "a child did not start"
        time.sleep(0.01)
    go.write_text("go")  # all of them load at once
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    compiles = sum(e.count("wmrgen: compiling the C core of model paper") for _, e in outs)
    assert compiles == 1, [e for _, e in outs]
    libs = {o.strip() for o, _ in outs}
    assert len(libs) == 1 and [p.name for p in cache.glob("libwmcore_*.so")] == [os.path.basename(libs.pop())]
    assert list(cache.glob("libwmcore_*.so.lock"))  # the lock beside the library
