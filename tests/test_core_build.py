"""Building the compiled core into the cache: a build killed mid-way leaves a temporary
that the next build removes (never a live build's), and the compile a first simulation
triggers says so on a terminal and is not counted as the run's time (issue 20, items 6, 7).

The compiler is replaced by a stand-in where the test is about the cache and the clock,
not about the C (the real builds are tested in test_cli.py and every simulation test)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import types

import pytest

from wmrgen import cbuild
from wmrgen.model import Model
from wmrgen.sim import Options, Simulator, core

from .conftest import ROOT

pytestmark = pytest.mark.compiler


def _temporaries(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(cbuild.TEMP_TAG))


def _fake_compile(real_lib):
    """A compile_program that copies an already built library (seconds saved, same result)."""
    def compile_program(srcs, output, **kw):
        shutil.copyfile(real_lib, output)
        return output
    return compile_program


def test_a_killed_build_leaves_a_temporary_that_the_next_build_removes(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    # a first compile killed (SIGKILL) while it writes: half a library in its temporary folder
    script = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from wmrgen.model import Model\n"
        "from wmrgen.sim import core\n"
        "def slow(srcs, output, **kw):\n"
        "    Path(output).write_bytes(b'half a library')\n"
        "    print('writing', flush=True)\n"
        "    time.sleep(600)\n"
        "core.compile_program = slow\n"
        "core.build(Model('paper'), flags=core.FLAGS)\n")
    env = {**os.environ, "WMRGEN_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    left = _temporaries(cache)
    assert len(left) == 1 and f".{proc.pid}." in left[0], left
    assert not list(cache.glob("libwmcore_*.so"))  # no half library under the final name
    # a live build's temporary (this process), an old one from an earlier version's
    # tempfile folder, and a file of the user's
    live = cache / cbuild.temp_name("libwmcore_other.so")
    live.mkdir()
    legacy = cache / "tmpab12cd34"
    legacy.mkdir()
    (legacy / "libwmcore_wmrgen_paper-0123.so").write_bytes(b"half")
    old = time.time() - 2 * cbuild.STALE_AGE
    os.utime(legacy, (old, old))
    mine = cache / "notes.txt"
    mine.write_text("mine")

    monkeypatch.setenv("WMRGEN_CACHE", str(cache))
    monkeypatch.setattr(core, "compile_program", _fake_compile(_real_library()))
    lib = core.build(Model("paper"))
    assert lib.exists() and lib.parent == cache
    assert _temporaries(cache) == [live.name]
    assert not legacy.exists() and mine.read_text() == "mine"


def test_stale_temporaries_of_dead_builds_are_removed_and_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_pid = int(dead.stdout)
    name = cbuild.temp_name("libwmcore_x.so").replace(f".{os.getpid()}.", f".{dead_pid}.")
    (tmp_path / name).write_bytes(b"half")
    other_host = cbuild.temp_name("libwmcore_y.so").replace(f".{cbuild._host()}.", ".elsewhere.")
    (tmp_path / other_host).write_bytes(b"half")  # another machine's build: only its age tells
    live = cbuild.temp_name("libwmcore_z.so")
    (tmp_path / live).write_bytes(b"half")
    removed = cbuild.remove_stale_temporaries(tmp_path)
    assert [p.name for p in removed] == [name]
    assert sorted(_temporaries(tmp_path)) == sorted([other_host, live])
    old = time.time() - 2 * cbuild.STALE_AGE
    os.utime(tmp_path / other_host, (old, old))
    assert [p.name for p in cbuild.remove_stale_temporaries(tmp_path)] == [other_host]


def _real_library():
    return core.build(Model("paper"))  # in the machine's cache: built once


def _fake_clock(monkeypatch, compile_seconds: float):
    """The simulator's clock, and a compile that takes compile_seconds on it (no sleeping)."""
    offset = [0.0]
    real = _real_library()

    def compile_program(srcs, output, **kw):
        offset[0] += compile_seconds
        shutil.copyfile(real, output)
        return output
    from wmrgen.sim import simulator
    monkeypatch.setattr(simulator, "_time", types.SimpleNamespace(perf_counter=lambda: time.perf_counter()
                                                                  + offset[0]))
    monkeypatch.setattr(core, "compile_program", compile_program)


def test_the_compile_of_a_first_run_is_not_its_run_time(tmp_path, monkeypatch, capsys):
    _fake_clock(monkeypatch, 1000.0)
    monkeypatch.setenv("WMRGEN_CACHE", str(tmp_path))
    r = Simulator("paper", Options(integrator="c")).run(torques=(3.0, 5.0), t_end=1.0)
    assert list(tmp_path.glob("libwmcore_wmrgen_paper-*.so"))  # built in this call
    assert r.stats["build_time"] >= 1000.0
    assert r.stats["wall_time"] < 1000.0
    # stderr is no terminal here and no progress was asked for: nothing printed
    assert "compiling" not in capsys.readouterr().err
    # the next run finds the library: no build
    r2 = Simulator("paper", Options(integrator="c")).run(torques=(3.0, 5.0), t_end=1.0)
    assert r2.stats["build_time"] < 1000.0


def test_a_compile_says_so_on_stderr_when_progress_is_asked(tmp_path, monkeypatch, capsys):
    _fake_clock(monkeypatch, 0.0)
    monkeypatch.setenv("WMRGEN_CACHE", str(tmp_path))
    Simulator("paper", Options(integrator="c", progress=True)).run(torques=(3.0, 5.0), t_end=0.5)
    err = capsys.readouterr().err
    assert "compiling the C core of model paper" in err and "compiled the C core of model paper in" in err


def test_a_compile_says_so_when_stderr_is_a_terminal(tmp_path, monkeypatch, capsys):
    _fake_clock(monkeypatch, 0.0)
    monkeypatch.setenv("WMRGEN_CACHE", str(tmp_path))
    monkeypatch.setattr(core, "_stderr_is_tty", lambda: True)
    core.build(Model("paper"))
    assert "compiling the C core of model paper" in capsys.readouterr().err


def test_wmrgen_build_removes_what_a_killed_build_left(tmp_path):
    """`wmrgen build` cleans the cache of a dead build's temporary even when every library
    is there already (nothing to compile)."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    name = cbuild.temp_name("libwmcore_x.so").replace(f".{os.getpid()}.", f".{int(dead.stdout)}.")
    (tmp_path / name).mkdir()
    shutil.copyfile(_real_library(), tmp_path / _real_library().name)
    env = {**os.environ, "WMRGEN_CACHE": str(tmp_path), "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "build", "--model", "paper"], capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert f"removed {tmp_path / name}" in proc.stdout and not _temporaries(tmp_path)
