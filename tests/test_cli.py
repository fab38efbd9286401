"""The command line as a user meets it: one line per error, a non-zero exit status, no
traceback; outputs checked before a run; the torque laws, the summary and the figure."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .conftest import ROOT


def wmrgen(*args, cwd=None, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "wmrgen.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT, env=env)


def one_line_error(proc, code=2) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert "Traceback" not in proc.stderr
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("args, words", [
    (["simulate", "--case", "III", "--csv", "/nonexistent/x.csv"], "/nonexistent does not exist"),
    (["simulate", "--case", "III", "--plot", "x.txt"], "cannot write .txt"),
    (["simulate", "--case", "III", "--param", "foo=1"], "unknown parameter 'foo'"),
    (["simulate", "--case", "III", "--param", "mu"], "expected NAME=VALUE"),
    (["simulate", "--case", "III", "--param", "mu=abc"], "'abc' is not a number"),
    (["simulate", "--case", "III", "--param", "I_w=-1"], "I_w"),
    (["simulate", "--case", "III", "--mu", "0.3", "--param", "mu=0.2"], "mu is given twice"),
    (["simulate", "--case", "III", "--x0", "1,2"], "the state has 13"),
    (["simulate", "--case", "III", "--x0", "warp=3"], "unknown state entry 'warp'"),
    (["simulate", "--case", "III", "--x0", "phi=1", "--x0", "phi=2"], "--x0 is given twice"),
    (["simulate", "--case", "III", "--x0", "phi=1,x_c=2,phi=3"], "--x0: phi is given twice"),
    (["simulate", "--case", "III", "--torques", "fast"], "not a torque law"),
    (["simulate", "--case", "III", "--torques", "ramp(2,1,0,5)"], "t_end (1 s) must be after t_start"),
    (["simulate", "--case", "III", "--torques", "csv:/nope.csv"], "cannot read the torque table"),
    (["simulate", "--torque-r", "3"], "give both --torque-r and --torque-l"),
    (["simulate"], "give --case"),
    (["simulate", "--case", "III", "--model", "nonexistent"], "no generated model 'nonexistent'"),
    (["simulate", "--case", "III", "--model", "./nowhere"], "not a generated model folder"),
    (["simulate", "--case", "III", "--t-end", "-1"], "--t-end must be > 0"),
    (["simulate", "--case", "III", "--t-end", "1e7"], "1,000,000,001 output samples, more than max_samples"),
    (["simulate", "--case", "III", "--dt-output", "0"], "--dt-output must be > 0"),
    (["derive", "--jobs", "0"], "--jobs must be at least 1"),
    (["derive", "--model", "/nonexistent.toml", "--out", "/tmp/x", "--check"], "cannot read model file"),
    (["info", "--model", "nonexistent"], "no generated model"),
    (["build", "--model", "nonexistent"], "no generated model"),
])
def test_bad_input_is_one_line_and_exit_2(args, words):
    err = one_line_error(wmrgen(*args))
    assert words in err, err


def test_usage_errors_are_one_line_too():
    err = one_line_error(wmrgen("simulate", "--case", "IV"))
    assert "invalid choice" in err
    err = one_line_error(wmrgen("nonsense"))
    assert "invalid choice" in err


def test_help_lists_only_commands_that_exist():
    proc = wmrgen("--help")
    assert proc.returncode == 0
    for command in ("derive", "simulate", "reproduce", "export", "info"):
        assert command in proc.stdout
        assert wmrgen(command, "--help").returncode == 0
    assert "c (compiled" in wmrgen("simulate", "--help").stdout  # the fast route is offered


def test_info_lists_and_describes_models():
    proc = wmrgen("info")
    assert proc.returncode == 0 and "paper" in proc.stdout and "unequal_wheels" in proc.stdout
    proc = wmrgen("info", "--model", "unequal_wheels")
    assert proc.returncode == 0
    assert "mu_r" in proc.stdout and "slip_r" in proc.stdout and "thetadot_l" in proc.stdout


def test_param_mu_and_per_wheel_header(tmp_path):
    proc = wmrgen("simulate", "--case", "III", "--param", "mu=0.3", "--t-end", "0.5")
    assert proc.returncode == 0, proc.stderr
    assert "mu = 0.3 (given)" in proc.stdout.splitlines()[0]
    proc = wmrgen("simulate", "--case", "III", "--model", "unequal_wheels", "--param", "mu_r=0.2", "--t-end", "0.5")
    assert proc.returncode == 0, proc.stderr
    head = proc.stdout.splitlines()[0]
    # the model's own left friction is kept and both are named; no "mu = 0.7" from the case
    assert "mu_r = 0.2 (given)" in head and "mu_l = 0.7 (model unequal_wheels)" in head and "mu = " not in head


def test_run_case_keeps_per_wheel_friction():
    import wmrgen as w
    r = w.run_case("II", model="unequal_wheels", t_end=0.2)
    assert r.parameters["mu_r"] == 0.5 and r.parameters["mu_l"] == 0.7
    r = w.run_case("II", model="unequal_wheels", t_end=0.2, mu=0.25)
    assert r.parameters["mu_r"] == 0.25 and r.parameters["mu_l"] == 0.25
    assert w.run_case("II", t_end=0.2).parameters["mu"] == 0.3


def test_torque_laws_summary_csv_and_plot(tmp_path):
    table = tmp_path / "torques.csv"
    table.write_text("t,T_r,T_l\n0,0,0\n0.5,2,4\n1.0,2,4\n")
    csv_out, png = tmp_path / "run.csv", tmp_path / "run.png"
    proc = wmrgen("simulate", "--torques", f"csv:{table}", "--torque-r", "step(0.3,0,3)", "--t-end", "1.2",
                  "--csv", str(csv_out), "--plot", str(png), "--param", "h=0.25")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "right: step at t = 0.3 s from 0 N m to 3 N m; left: torques from torques.csv" in out
    assert "h = 0.25 (given)" in out
    assert "final pose at t = 1.2 s: x = " in out and "heading" in out and "path length" in out
    assert csv_out.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert proc.stderr == ""  # no progress output when not on a terminal
    import numpy as np
    data = np.genfromtxt(csv_out, delimiter=",", names=True, dtype=None, encoding=None)
    k = int(np.argmin(np.abs(data["t"] - 0.75)))
    assert data["T_r"][k] == pytest.approx(3.0) and data["T_l"][k] == pytest.approx(4.0)


def test_progress_goes_to_stderr_only_when_asked_off_a_terminal():
    proc = wmrgen("simulate", "--case", "I", "--t-end", "2", "--progress")
    assert proc.returncode == 0
    assert "t = " in proc.stderr and "done" in proc.stderr
    assert "t = " not in proc.stdout.split("\n")[0]


def test_an_internal_error_is_one_line_with_status_70(tmp_path):
    """A bug must not show a traceback either (WMRGEN_DEBUG=1 does)."""
    code = ("import sys, wmrgen.cli.info as i\n"
            "def boom(args): raise ZeroDivisionError('boom')\n"
            "i.run = boom\nimport wmrgen.cli as c\nc.info.run = boom\n"
            "sys.argv = ['wmrgen', 'info']\n"
            "p = c.build_parser(); a = p.parse_args(['info']); a.func = boom\n"
            "import argparse\norig = argparse.ArgumentParser.parse_args\n"
            "argparse.ArgumentParser.parse_args = lambda self, argv=None: a\n"
            "sys.exit(c.main(['info']))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    err = one_line_error(proc, 70)
    assert err.startswith("internal error: ZeroDivisionError: boom")


def test_a_run_that_stops_early_exits_3():
    proc = wmrgen("simulate", "--case", "II", "--mu", "0.1", "--max-switches", "1", "--quiet")
    assert proc.returncode == 3, proc.stderr
    assert "status switch_limit" in proc.stdout
    assert proc.stderr.startswith("warning: more than max_switches = 1") and "Traceback" not in proc.stderr


def test_build_compiles_a_core_into_the_cache(tmp_path):
    """`wmrgen build` (run by scripts/setup.sh) compiles a model's core into the cache
    folder it is given; a second call finds it there."""
    env = {**os.environ, "WMRGEN_CACHE": str(tmp_path)}
    proc = wmrgen("build", "--model", "paper", env=env)
    assert proc.returncode == 0, proc.stderr
    libs = list(tmp_path.rglob("libwmcore_wmrgen_paper-*.so"))
    assert len(libs) == 1 and str(libs[0]) in proc.stdout
    again = wmrgen("build", "--model", "paper", env=env)
    assert again.returncode == 0 and list(tmp_path.rglob("*.so")) == libs


def test_a_motor_driven_model_names_its_inputs_as_voltages():
    """The summary of a model whose inputs are motor voltages says V_r, V_l in volts (the
    manifest's input labels and units), not wheel torques; a torque model keeps T and N m."""
    proc = wmrgen("simulate", "--model", "dc_motor", "--torques", "2,3", "--t-end", "0.5")
    assert proc.returncode == 0, proc.stderr
    head = proc.stdout.splitlines()[0]
    assert "V_r = 2 V, V_l = 3 V" in head and "N m" not in head and "T_r" not in head, head
    assert wmrgen_api_units("dc_motor") == ("V", "V") and wmrgen_api_units("paper") == ("N m", "N m")


def wmrgen_api_units(name):
    import wmrgen as api
    return api.Model(name).input_units


def test_derive_outside_the_checkout_asks_for_out(tmp_path):
    """Run from a folder outside the source checkout (an editable install: the package still
    finds its checkout), `wmrgen derive` without --out must not write into the installed source
    tree: it asks for --out, as a wheel install does, and leaves generated/ untouched."""
    env = {k: v for k, v in os.environ.items() if k not in ("WMRGEN_ROOT", "WMRGEN_GENERATED")}
    env["PYTHONPATH"] = str(ROOT)
    manifest = ROOT / "generated" / "paper" / "manifest.json"
    before = manifest.stat().st_mtime_ns
    proc = wmrgen("derive", "--model", str(ROOT / "models" / "paper.toml"), "--jobs", "1", cwd=tmp_path, env=env)
    err = one_line_error(proc)
    assert "give --out DIR" in err and str(ROOT) in err, err
    assert manifest.stat().st_mtime_ns == before
    assert list(tmp_path.iterdir()) == []


def test_a_run_too_long_for_memory_is_refused_before_it_starts():
    """t_end = 1e7 s on the 0.01 s grid would be 1e9 samples (a MemoryError after a long wait):
    the API refuses it before the run with the numbers and the way out."""
    import wmrgen as api
    from wmrgen.base.errors import InputError
    sim = api.Simulator("paper")
    with pytest.raises(InputError, match="max_samples = 1,000,000"):
        sim.run(torques=(3.0, 5.0), t_end=1e7)
    short = api.Simulator("paper", api.Options(dt_output=0.5, max_samples=11))
    assert len(short.run(torques=(3.0, 5.0), t_end=5.0).t) >= 11  # exactly at the bound: runs
    with pytest.raises(InputError, match="12 output samples"):
        short.run(torques=(3.0, 5.0), t_end=5.5)


def test_the_api_summary_of_a_motor_model_says_volts():
    """Simulator.run without a description (the Python API, not the CLI) describes the inputs in
    the model's own names and units from the manifest: V_r, V_l in V for dc_motor."""
    import wmrgen as api
    res = api.Simulator("dc_motor").run(torques=(2.0, 3.0), t_end=0.2)
    assert res.description == "V_r = 2 V, V_l = 3 V", res.description
    head = res.summary().splitlines()[0]
    assert "N m" not in head and "T_r" not in head
    res = api.Simulator("paper").run(torques=api.Sinusoid(4.0), t_end=0.2)
    assert "T_r" in res.description and "N m" in res.description, res.description


def test_derive_reports_progress_per_model_and_phase_without_changing_a_byte(tmp_path):
    """A derive takes a while: with --progress (default on a terminal) it reports each model's
    phases on stderr; the files are the same bytes as a silent run's (which prints nothing on
    stderr off a terminal)."""
    model = str(ROOT / "models" / "paper.toml")
    loud = wmrgen("derive", "--model", model, "--out", str(tmp_path / "a"), "--jobs", "1", "--progress", "--full")
    assert loud.returncode == 0, loud.stderr
    lines = loud.stderr.splitlines()
    for phase in ("paper: deriving the equations", "paper: 4 contact modes derived", "CasADi functions built",
                  "paper: C code done", "paper: done", "writing "):
        assert any(phase in line for line in lines), (phase, lines)
    assert "deriving" not in loud.stdout
    quiet = wmrgen("derive", "--model", model, "--out", str(tmp_path / "b"), "--jobs", "1", "--full")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    a = {p.relative_to(tmp_path / "a"): p.read_bytes() for p in (tmp_path / "a").rglob("*") if p.is_file()}
    b = {p.relative_to(tmp_path / "b"): p.read_bytes() for p in (tmp_path / "b").rglob("*") if p.is_file()}
    assert len(a) > 20 and a == b


def test_an_absurd_torque_gets_one_warning_in_the_api_and_the_cli():
    """--torques 1e8 on the paper model (slips of 1e9 m/s) is far beyond the most friction the
    ground can give the whole robot (mu_max x weight, from the model's parameters and loads):
    one ImplausibleInputWarning, in the API and on the command line; ordinary inputs (the
    paper's cases, a torque that merely spins the wheels) are silent."""
    import contextlib
    import warnings

    import wmrgen as api
    sim = api.Simulator("paper")
    with pytest.warns(api.ImplausibleInputWarning) as record:
        sim.run(torques=(1e8, 1e8), t_end=0.05)
    absurd = [w for w in record if issubclass(w.category, api.ImplausibleInputWarning)]
    assert len(absurd) == 1 and "T_r reaches 1e+08 N m" in str(absurd[0].message)
    assert "mu 0.7 x its weight on the ground 370" in str(absurd[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error", api.ImplausibleInputWarning)
        sim.run(torques=(3.0, 5.0), t_end=0.05)
        sim.run(torques=(30.0, 30.0), t_end=0.05, mu=0.1)  # spins the wheels: physical, no warning
        api.Simulator("dc_motor").run(torques=(2.0, 2.0), t_end=0.05)
    # (the castor-based models tip at the start under such inputs: the warning comes before the run)
    with pytest.warns(api.ImplausibleInputWarning, match="V_r reaches 1e\\+06 V"), \
            contextlib.suppress(api.SimulationError):
        api.Simulator("dc_motor").run(torques=(1e6, 0.0), t_end=0.01)
    with pytest.warns(api.ImplausibleInputWarning, match="wheel force"), \
            contextlib.suppress(api.SimulationError):  # one sliding mode only: the torque over the radius
        api.Simulator("smooth").run(torques=api.Sinusoid(1e8), t_end=0.01)
    proc = wmrgen("simulate", "--torques", "1e8", "--t-end", "0.05")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "reaches 1e+08 N m" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: "), proc.stderr


def test_a_paper_structured_model_with_other_numbers_does_not_claim_the_papers_parameters(tmp_path):
    """The paper check of a copy of paper.toml with a heavier platform states the numbers it
    used as the model's own, naming what differs from the paper's printed data; the shipped
    paper model keeps "the paper's parameters"."""
    text = (ROOT / "models" / "paper.toml").read_text().replace('name = "paper"', 'name = "heavy"')
    text = text.replace("m_p   = { value = 34.648,", "m_p   = { value = 40.0,")
    assert "value = 40.0" in text
    (tmp_path / "heavy.toml").write_text(text)
    proc = wmrgen("derive", "--model", str(tmp_path / "heavy.toml"), "--out", str(tmp_path / "out"), "--jobs", "1")
    assert proc.returncode == 0, proc.stderr
    report = (tmp_path / "out" / "heavy" / "paper_check.md").read_text()
    assert "the paper's parameters" not in report
    assert "the parameters of model `heavy` (not the paper's: m_p 40 (paper 34.648), I " in report
    assert "at the paper's parameters" in (ROOT / "generated" / "paper" / "paper_check.md").read_text()
