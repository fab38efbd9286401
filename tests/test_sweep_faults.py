"""Nothing lost: workers killed mid-chunk (local processes and a Dask LocalCluster), a run
that kills every worker it lands on, and a sweep interrupted (Ctrl-C) or killed and run
again.  Every run must be in the summary exactly once, with the results an undisturbed
sweep gives, and a resumed sweep must not redo the chunks it had finished.

The chunk functions below wrap the real one (the default: batch_chunk where a C compiler
exists, as for every sweep); the workers import them from this module."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")
import pyarrow.parquet as pq

from wmrgen.sweep import Sweep, Uniform, read, run
from wmrgen.sweep.runner import default_chunk_function

from .conftest import ROOT

N_RUNS = 24


def real_chunk(inp):
    """The chunk function a sweep runs on when none is given."""
    return default_chunk_function(inp.options)(inp)


def crash_once(inp):
    """Kill the worker the first time it is handed run $WMRGEN_TEST_CRASH_RUN."""
    target = int(os.environ["WMRGEN_TEST_CRASH_RUN"])
    if target in inp.run:
        marker = Path(os.environ["WMRGEN_TEST_MARKERS"]) / f"crashed-{target}"
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return real_chunk(inp)
        os.close(fd)
        os._exit(3)
    return real_chunk(inp)


def poison(inp):
    """Kill every worker that is handed run $WMRGEN_TEST_CRASH_RUN (counting the deaths)."""
    target = int(os.environ["WMRGEN_TEST_CRASH_RUN"])
    if target in inp.run:
        with open(Path(os.environ["WMRGEN_TEST_MARKERS"]) / "deaths", "a") as fh:
            fh.write(f"{os.getpid()} {len(inp)}\n")
        os._exit(3)
    return real_chunk(inp)


def slow(inp):
    """The real chunk function, slowed down so that a test can act during the sweep."""
    time.sleep(float(os.environ.get("WMRGEN_TEST_DELAY", "0.3")))
    return real_chunk(inp)


def fail_late(inp):
    """The real chunk function, but a chunk with a run from 12 on stops the sweep."""
    if inp.run.max() >= 12:
        raise RuntimeError("injected: this sweep stops here")
    return real_chunk(inp)


def design() -> Sweep:
    return Sweep("paper", torque={"law": "sinusoid", "amplitude": 4.0}, t_end=10.0,
                 random={"mu": Uniform(0.05, 0.3)}, samples=N_RUNS, seed=11)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return run(design(), tmp_path_factory.mktemp("ref") / "ref", engine="inline", chunk_size=6,
               progress=False).summary()


def exactly_once(table):
    runs = table.column("run").to_numpy()
    assert np.array_equal(runs, np.arange(N_RUNS)), runs


def test_local_worker_killed_mid_chunk_loses_nothing(tmp_path, monkeypatch, reference):
    monkeypatch.setenv("WMRGEN_TEST_MARKERS", str(tmp_path))
    monkeypatch.setenv("WMRGEN_TEST_CRASH_RUN", "13")
    res = run(design(), tmp_path / "out", workers=2, chunk_size=4, chunk_function=crash_once, progress=False)
    assert (tmp_path / "crashed-13").exists()  # the worker did die holding run 13
    t = res.summary()
    exactly_once(t)
    assert t.equals(reference)


def test_a_run_that_kills_its_worker_is_isolated_and_recorded(tmp_path, monkeypatch, reference):
    monkeypatch.setenv("WMRGEN_TEST_MARKERS", str(tmp_path))
    monkeypatch.setenv("WMRGEN_TEST_CRASH_RUN", "9")
    res = run(design(), tmp_path / "out", workers=2, chunk_size=4, chunk_function=poison, progress=False)
    t = res.summary()
    exactly_once(t)
    status = t.column("status").to_pylist()
    assert status[9] == "crashed" and status.count("completed") == N_RUNS - 1
    assert "worker process died running this run, alone" in t.column("message")[9].as_py()
    # chunk 8..11 died with another chunk in flight, then alone, then was halved until run 9 was
    # alone, which was tried twice
    deaths = [int(line.split()[1]) for line in (tmp_path / "deaths").read_text().splitlines()]
    assert deaths == [4, 4, 2, 1, 1]
    keep = [k for k in range(N_RUNS) if k != 9]
    for name in ("slip_onset", "final_x", "work_friction", "mu"):
        assert t.column(name).take(keep).equals(reference.column(name).take(keep))


def test_a_resumed_sweep_removes_the_temporaries_of_a_killed_writer(tmp_path, reference):
    """A client killed while it wrote a part leaves that write's temporary file in parts/; the
    sweep that resumes the folder removes it (and so the folder, at the end)."""
    from wmrgen.sweep import SweepError
    out = tmp_path / "out"
    with pytest.raises(SweepError, match="injected"):
        run(design(), out, engine="inline", chunk_size=6, chunk_function=fail_late, progress=False)
    assert sorted(p.name for p in (out / "parts").iterdir()) == [
        "summary-000000.parquet", "summary-000000.parquet.sha256", "summary-000001.parquet",
        "summary-000001.parquet.sha256"]
    (out / "parts" / ".summary-000002.parquet.k1ll3d.wmrgen-tmp").write_bytes(b"half a parquet file")
    res = run(design(), out, engine="inline", progress=False)
    assert res.ran == N_RUNS - 12 and not (out / "parts").exists()
    assert res.summary().equals(reference)


def _flip(path: Path, at: float = 0.5) -> None:
    """Corrupt one byte of a file (inside its data, not its Parquet footer)."""
    data = bytearray(path.read_bytes())
    data[int(len(data) * at)] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_part_that_fails_its_hash_is_run_again(tmp_path, reference):
    """A finished part that no longer matches the SHA-256 written beside it (a flipped byte, a
    truncation) is not taken for a finished chunk: the resumed sweep runs its chunk again and
    says so in one line; the result is the undisturbed sweep's."""
    from wmrgen.sweep import SweepError, SweepRepairWarning
    out = tmp_path / "out"
    with pytest.raises(SweepError, match="injected"):
        run(design(), out, engine="inline", chunk_size=6, chunk_function=fail_late, progress=False)
    _flip(out / "parts" / "summary-000001.parquet")
    part0 = out / "parts" / "summary-000000.parquet"
    part0.write_bytes(part0.read_bytes()[:-100])
    with pytest.warns(SweepRepairWarning) as caught:
        res = run(design(), out, engine="inline", progress=False)
    notes = sorted(str(w.message) for w in caught if issubclass(w.category, SweepRepairWarning))
    assert notes == [f"sweep: parts/summary-00000{k}.parquet fails its recorded hash: its chunk {k} is run again"
                     for k in (0, 1)], notes
    assert res.ran == N_RUNS and res.complete
    assert res.summary().equals(reference)


def test_a_merged_summary_that_fails_its_hash_is_rebuilt(tmp_path, reference):
    """After completion the merged summary's SHA-256 is in sweep.json.  A corrupted summary is not
    'complete', reading it is a one-line error, and running the sweep again rebuilds it (its
    parts are gone, so its chunks run again) with a one-line note."""
    from wmrgen.base.errors import InputError
    from wmrgen.sweep import SweepRepairWarning
    out = tmp_path / "out"
    assert run(design(), out, engine="inline", chunk_size=6, progress=False).complete
    _flip(out / "summary.parquet")
    broken = read(out)
    assert not broken.complete
    with pytest.raises(InputError, match=r"summary.parquet fails its recorded hash: run the sweep again"):
        broken.summary()
    with pytest.warns(SweepRepairWarning, match=r"^sweep: summary.parquet fails its recorded hash: its chunks are "
                                                 r"run again$"):
        res = run(design(), out, engine="inline", progress=False)
    assert res.complete and res.ran == N_RUNS and read(out).complete
    assert res.summary().equals(reference)



@pytest.mark.parametrize("damage", ["truncated", "no runs"])
def test_a_damaged_sweep_json_is_named_as_damaged(tmp_path, damage):
    """A sweep.json cut short (or one that lost a key) is refused as damaged, with what to do,
    not as a file somebody else wrote; the folder is left as it was."""
    import json

    from wmrgen.base.errors import OwnershipError
    out = tmp_path / "out"
    assert run(design(), out, engine="inline", chunk_size=6, progress=False).complete
    path = out / "sweep.json"
    text = path.read_text()
    if damage == "truncated":
        path.write_text(text[: len(text) // 2])
    else:
        data = json.loads(text)
        del data["runs"]
        path.write_text(json.dumps(data))
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(OwnershipError, match=r"sweep.json is damaged \((not JSON|no runs)\b.*move the folder aside"):
        run(design(), out, engine="inline", progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before

def _live_workers(client):
    return client.run(os.getpid)


def test_dask_worker_killed_during_the_sweep_loses_nothing(tmp_path, monkeypatch, reference):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("WMRGEN_TEST_DELAY", "0.3")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=50) as cluster, distributed.Client(cluster) as client:
        before = _live_workers(client)
        box: dict = {}
        worker = threading.Thread(target=lambda: box.update(res=run(design(), out, client=client, chunk_size=2,
                                                                     chunk_function=slow, progress=False)))
        worker.start()
        deadline = time.monotonic() + 60
        while len(list((out / "parts").glob("summary-*.parquet"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        done_at_kill = len(list((out / "parts").glob("summary-*.parquet")))
        victim = sorted(before.values())[0]
        os.kill(victim, signal.SIGKILL)
        worker.join(timeout=120)
        assert not worker.is_alive()
        after = _live_workers(client)
    assert done_at_kill < N_RUNS // 2  # the worker died while chunks were still to do
    assert victim not in after.values()  # it is gone (the nanny started a new one)
    t = box["res"].summary()
    exactly_once(t)
    assert t.equals(reference)


@pytest.mark.slow
def test_dask_isolates_a_run_that_kills_its_workers(tmp_path, monkeypatch, reference):
    distributed = pytest.importorskip("distributed")
    import dask
    monkeypatch.setenv("WMRGEN_TEST_MARKERS", str(tmp_path))
    monkeypatch.setenv("WMRGEN_TEST_CRASH_RUN", "5")
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                     silence_logs=50) as cluster, distributed.Client(cluster) as client:
        res = run(design(), tmp_path / "out", client=client, chunk_size=2, chunk_function=poison, progress=False)
    t = res.summary()
    exactly_once(t)
    status = t.column("status").to_pylist()
    assert status[5] == "crashed" and status.count("completed") == N_RUNS - 1


# The sweep starts with Python's own Ctrl-C handler, as in a terminal, however pytest was started:
# a process inherits an ignored SIGINT (a background job of a non-interactive shell, `pytest &`,
# ignores it), Python then installs no handler, and every Ctrl-C this test sends is ignored (the
# sweep ran to its end with exit 0 in such a run)
CLI = ("import signal, sys, wmrgen.cli as c\nfrom wmrgen.cli import sweep\n"
       "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
       "c.COMMANDS = c.COMMANDS if sweep in c.COMMANDS else (*c.COMMANDS, sweep)\nsys.exit(c.main(sys.argv[1:]))\n")


def _start(args, env=None):
    return subprocess.Popen([sys.executable, "-c", CLI, "sweep", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _parts(out: Path) -> list[Path]:
    return sorted((out / "parts").glob("summary-*.parquet")) if (out / "parts").exists() else []


def _wait_for_parts(out: Path, proc, at_least: int, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while len(_parts(out)) < at_least:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the sweep made no progress"
        time.sleep(0.02)


def _children(pid: int) -> list[int]:
    import psutil
    return [c.pid for c in psutil.Process(pid).children(recursive=True)]


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals: main thread only")
def test_a_second_ctrl_c_does_not_cut_the_clean_stop_short():
    from wmrgen.cli.sweep import _one_interrupt
    before = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        stopped = []
        with _one_interrupt():
            try:
                signal.raise_signal(signal.SIGINT)
                stopped.append("not interrupted")
            except KeyboardInterrupt:
                signal.raise_signal(signal.SIGINT)  # pressed again during the clean stop: nothing happens
                signal.raise_signal(signal.SIGINT)
                stopped.append("stopped")
        assert stopped == ["stopped"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        # an ignored SIGINT (the parent's choice) stays ignored
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with _one_interrupt():
            signal.raise_signal(signal.SIGINT)
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_interrupted_and_killed_sweeps_resume_without_redoing_chunks(tmp_path):
    import psutil
    spec = tmp_path / "s.toml"
    # 1,200 chunks: the Ctrl-C is sent once two are on disk, and the sweep cannot end without its
    # parent (which handles the signal) handing out the other 1,198
    n, size = 6000, 5
    spec.write_text(f"t_end = 10.0\nseed = 2\nsamples = {n}\n[torque]\nlaw = 'sinusoid'\n"
                    f"[random]\nmu = {{uniform = [0.05, 0.3]}}\n")
    out = tmp_path / "out"
    args = [str(spec), "--out", str(out), "--workers", "2", "--chunk-size", str(size)]
    # 1. Ctrl-C: a clean stop, the finished chunks kept, exit 130
    proc = _start(args)
    _wait_for_parts(out, proc, 2)
    proc.send_signal(signal.SIGINT)  # once: a Ctrl-C is never lost
    _, err = proc.communicate(timeout=120)  # (a hang guard)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "run the same command again to resume" in err and "Traceback" not in err
    kept = {p.name: p.stat().st_mtime_ns for p in _parts(out)}
    assert kept
    partial = read(out)  # an interrupted sweep is readable as it is
    assert not partial.complete and partial.summary().num_rows == len(kept) * size
    # 2. killed outright (SIGKILL): its worker processes go too
    proc = _start(args)
    _wait_for_parts(out, proc, len(kept) + 2)
    workers = _children(proc.pid)
    proc.kill()
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 15
    while any(psutil.pid_exists(w) and psutil.Process(w).status() != psutil.STATUS_ZOMBIE for w in workers):
        assert time.monotonic() < deadline, "the workers of a killed sweep kept running"
        time.sleep(0.1)
    saved = {p.name: p.stat().st_mtime_ns for p in _parts(out)}
    assert {k: saved[k] for k in kept} == kept  # the first run's chunks were not redone
    # 3. run again: only the missing chunks run, and every run is there once
    proc = _start(args)
    stdout, err = proc.communicate(timeout=600)  # (a hang guard: the rest of the 18,000 runs)
    assert proc.returncode == 0, err
    assert f"{n - len(saved) * size} runs now" in stdout, stdout
    t = pq.read_table(out / "summary.parquet")
    assert np.array_equal(t.column("run").to_numpy(), np.arange(n))
    assert set(t.column("status").to_pylist()) == {"completed"}
    assert not (out / "parts").exists()
