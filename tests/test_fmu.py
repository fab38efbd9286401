"""The FMI 3.0 Co-Simulation FMU (`wmrgen export fmu`, wmrgen/fmu/), checked with FMPy.

The paper model's FMU is validated by FMPy and simulated through fmpy.simulate_fmu; its
trajectory must match wmrgen.run_case to 1e-6 m at the FMU's output points with the same
mode switches.  Co-Simulation holds the inputs over a communication step, so the FMU sees
the torques sampled at the communication points: Case III's constant torques exactly, Case
II's sinusoid as a staircase.  The reference of Case II is run_case with that staircase (a
TimeSeries with interpolation "previous" of the same samples); how far the staircase is from
the sinusoid itself is the sampling, not the FMU (the guide gives the figure).
"""

from __future__ import annotations

import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

import wmrgen
from wmrgen.cases import get_case
from wmrgen.cli import main
from wmrgen.model import Model
from wmrgen.torques import TimeSeries

fmpy = pytest.importorskip("fmpy")
from fmpy import simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402  (raised for a call of any FMI version)
from fmpy.validation import validate_fmu  # noqa: E402

pytestmark = pytest.mark.compiler

DT = 0.01  # [s] the communication step (= the output interval)
T_END = 10.0


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    from wmrgen.fmu import build_fmu
    return build_fmu("paper", tmp_path_factory.mktemp("fmu") / "paper.fmu")


@pytest.fixture(scope="module")
def castor_fmu(tmp_path_factory):
    """A non-paper model's FMU, built through the command line."""
    out = tmp_path_factory.mktemp("fmu") / "castor.fmu"
    assert main(["export", "fmu", "--model", "castor", "--out", str(out)]) == 0
    return out


def _inputs(law, names, t_end=T_END, dt=DT):
    """The input table fmpy applies: the law at the communication points."""
    t = np.arange(round(t_end / dt) + 1) * dt
    u = np.array([law(tk, np.zeros(13)) for tk in t]).reshape(len(t), -1)
    table = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    table["time"] = t
    for k, n in enumerate(names):
        table[n] = u[:, k]
    return table, t, u


def _compare(res, ref, modes):
    """Max position deviation [m] at the FMU's output points and the modes there.  At a time
    with several reference samples (a switch) the first is the one to compare: an FMU output at
    t is the state reached at t, before what the inputs set at t do in the next step."""
    idx = []
    for t in res["time"]:
        k = np.nonzero(np.abs(ref.t - t) < 1e-9)[0]
        assert len(k), f"no reference sample at t = {t}"
        idx.append(k[0])
    idx = np.array(idx)
    xr = ref.x[idx]
    dev = np.hypot(res["x_c"] - xr[:, 0], res["y_c"] - xr[:, 1])
    fmu_modes = np.array([modes[k] for k in res["mode"]])
    return dev, fmu_modes, ref.mode[idx], idx


OUTPUTS = ["x_c", "y_c", "phi", "mode", "friction_use_r", "friction_use_l"]


def test_paper_fmu_validates(paper_fmu):
    assert validate_fmu(str(paper_fmu)) == []
    with zipfile.ZipFile(paper_fmu) as z:
        names = z.namelist()
        md = ET.fromstring(z.read("modelDescription.xml"))
    from wmrgen.fmu import platform_tuple
    assert f"binaries/{platform_tuple()}/wmrgen_paper.so" in names
    assert "sources/wmrgen_paper_fmu3.c" in names
    # names, units and start values are the manifest's
    m = Model("paper")
    variables = {v.get("name"): v for v in md.find("ModelVariables")}
    for p in m.manifest["parameters"]:
        v = variables[p["symbol"]]
        assert (v.get("causality"), v.get("variability")) == ("parameter", "tunable")
        assert float(v.get("start")) == p["value"] and v.get("unit") == p["unit"]
    for name, unit in zip(m.manifest["input"], m.manifest["input_units"]):
        assert variables[name].get("causality") == "input" and variables[name].get("unit") == unit
    assert len(m.manifest["state_units"]) == len(m.state_labels)
    for name, unit in zip(m.state_labels, m.manifest["state_units"]):
        assert variables[name].get("causality") == "output" and variables[name].get("unit") == unit
    assert variables["phi"].get("unit") == "rad" and variables["thetadot_r"].get("unit") == "rad/s"


def test_case_III_matches_run_case(paper_fmu):
    m = Model("paper")
    case = get_case("III")
    table, _, _ = _inputs(case.torques, m.input_labels)
    res = simulate_fmu(str(paper_fmu), stop_time=T_END, output_interval=DT, input=table, output=OUTPUTS)
    ref = wmrgen.run_case("III")
    dev, fm, rm, idx = _compare(res, ref, [md["name"] for md in m.manifest["hybrid"]["modes"]])
    print(f"Case III: max position deviation {dev.max():.3g} m over {len(dev)} points; "
          f"{len(ref.switches)} switches")
    assert len(res) == len(table)
    assert dev.max() < 1e-6
    assert np.array_equal(fm, rm)
    assert np.count_nonzero(fm[1:] != fm[:-1]) == len(ref.switches)
    # the friction use against the reference's demand / limit (constant torques: the same inputs)
    use = ref.friction_demand[idx, :2] / ref.friction_limit[idx, :2]
    assert np.max(np.abs(res["friction_use_r"] - use[:, 0])) < 1e-6
    assert np.max(np.abs(res["friction_use_l"] - use[:, 1])) < 1e-6
    assert 0 < np.max(res["friction_use_r"]) < 1  # it rolls throughout, with friction in use


def test_case_II_low_friction_matches_run_case(paper_fmu):
    m = Model("paper")
    case = get_case("II")
    table, t, u = _inputs(case.torques, m.input_labels)
    res = simulate_fmu(str(paper_fmu), stop_time=T_END, output_interval=DT, input=table, output=OUTPUTS,
                       start_values={"mu": 0.1})
    ref = wmrgen.run_case("II", mu=0.1, torques=TimeSeries(t, u, "previous"))
    modes = [md["name"] for md in m.manifest["hybrid"]["modes"]]
    dev, fm, rm, _ = _compare(res, ref, modes)
    smooth = wmrgen.run_case("II", mu=0.1)
    dev_sin, _, _, _ = _compare(res, smooth, modes)
    print(f"Case II (mu 0.1): max position deviation {dev.max():.3g} m from run_case with the sampled torques, "
          f"{dev_sin.max():.3g} m from the sinusoid itself (sampling at {DT} s); {len(ref.switches)} switches")
    assert len(ref.switches) >= 2  # it slides and rolls again: the switches are the point
    assert dev.max() < 1e-6
    assert np.array_equal(fm, rm)
    assert np.count_nonzero(fm[1:] != fm[:-1]) == len(ref.switches)
    # the mode output changes in the communication step of each reference switch
    changes = np.nonzero(fm[1:] != fm[:-1])[0]
    for k, sw in zip(changes, ref.switches):
        assert res["time"][k] - 1e-9 <= sw.time < res["time"][k + 1] + 1e-9
        assert (fm[k], fm[k + 1]) == (sw.from_mode, sw.to_mode)


def test_refuses_bad_values(paper_fmu):
    m = Model("paper")
    table, _, _ = _inputs(get_case("III").torques, m.input_labels, t_end=0.1)
    for name, value in (("mu", float("nan")), ("m_p", 0.0), ("r", -0.1), ("g", float("inf"))):
        with pytest.raises(FMICallException):
            simulate_fmu(str(paper_fmu), stop_time=0.1, output_interval=DT, input=table, output=OUTPUTS,
                         start_values={name: value})
    bad = table.copy()
    bad["T_r"][3] = np.nan
    with pytest.raises(FMICallException):
        simulate_fmu(str(paper_fmu), stop_time=0.1, output_interval=DT, input=bad, output=OUTPUTS)
    # a good value still runs, and a negative Delta (a finite parameter) is allowed
    res = simulate_fmu(str(paper_fmu), stop_time=0.1, output_interval=DT, input=table, output=OUTPUTS,
                       start_values={"Delta": -0.01})
    assert np.all(np.isfinite(res["x_c"]))


def test_tunable_parameter_between_steps(paper_fmu):
    """mu lowered between two steps acts at once: the step after it slides where the first half
    rolled (a jump checked like one of the torques)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(paper_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(paper_fmu))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([vr["T_r"], vr["T_l"]], [3.0, 5.0])
        fmu.exitInitializationMode()
        t, modes = 0.0, []
        for k in range(100):
            if k == 50:
                fmu.setFloat64([vr["mu"]], [0.01])
            fmu.doStep(t, DT)
            t += DT
            modes.append(fmu.getInt32([vr["mode"]])[0])
        names = [m["name"] for m in Model("paper").manifest["hybrid"]["modes"]]
        assert {names[k] for k in modes[:50]} == {"noslip"}
        assert names[modes[50]] != "noslip"
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_castor_fmu_builds_and_validates(castor_fmu):
    out = castor_fmu
    assert validate_fmu(str(out)) == []
    m = Model("castor")
    table, _, _ = _inputs(get_case("III").torques, m.input_labels, t_end=1.0)
    res = simulate_fmu(str(out), stop_time=1.0, output_interval=DT, input=table, output=["x_c", "y_c", "mode"])
    ref = wmrgen.run_case("III", model="castor", t_end=1.0)
    dev, fm, rm, _ = _compare(res, ref, [md["name"] for md in m.manifest["hybrid"]["modes"]])
    assert dev.max() < 1e-6 and np.array_equal(fm, rm)


def test_dc_motor_inputs_are_voltages():
    """The inputs are the manifest's, with its units: the dc_motor model's are voltages."""
    from wmrgen.fmu import interface, model_description
    m = Model("dc_motor")
    md = ET.fromstring(model_description(m, interface(m)))
    inputs = [(v.get("name"), v.get("unit")) for v in md.find("ModelVariables") if v.get("causality") == "input"]
    assert inputs == [("V_r", "V"), ("V_l", "V")]
    params = {v.get("name"): v for v in md.find("ModelVariables") if v.get("causality") == "parameter"}
    for p in m.manifest["parameters"]:
        assert float(params[p["symbol"]].get("start")) == p["value"]


def test_cli_errors(tmp_path, monkeypatch, capsys):
    out = tmp_path / "paper.fmu"
    out.write_bytes(b"not an fmu")
    assert main(["export", "fmu", "--model", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert out.read_bytes() == b"not an fmu"  # untouched
    assert main(["export", "fmu", "--model", "no_such_model", "--out", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_model" in err
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler on it
    assert main(["export", "fmu", "--model", "paper", "--out", str(tmp_path / "y.fmu")]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "compiler" in err
    assert not (tmp_path / "y.fmu").exists()
    monkeypatch.undo()
    assert main(["export", "fmu", "--model", "paper", "--out", str(out), "--force"]) == 0
    assert zipfile.is_zipfile(out)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporaries left


def test_binary_builds_from_the_fmus_sources(paper_fmu, tmp_path):
    """The route for another platform: the FMU's sources/ and buildDescription.xml, compiled by
    FMPy's CMake build (here for the host again), give a binary that simulates Case III as the
    shipped one does."""
    import shutil as _shutil

    from fmpy import extract
    from fmpy.build import build_platform_binary
    if _shutil.which("cmake") is None:
        pytest.fail("cmake is not on the PATH (FMPy installs it: pip install 'wmrgen[fmu]')")
    unzip = tmp_path / "unzipped"
    extract(str(paper_fmu), str(unzip))
    shipped = simulate_fmu(str(unzip), stop_time=1.0, output_interval=DT, output=OUTPUTS,
                           start_values={"T_r": 3.0, "T_l": 5.0})
    _shutil.rmtree(unzip / "binaries")
    build_platform_binary(str(unzip.resolve()), build_dir=None)
    assert validate_fmu(str(unzip)) == []
    rebuilt = simulate_fmu(str(unzip), stop_time=1.0, output_interval=DT, output=OUTPUTS,
                           start_values={"T_r": 3.0, "T_l": 5.0})
    assert np.max(np.abs(rebuilt["x_c"] - shipped["x_c"])) < 1e-9
    assert np.array_equal(rebuilt["mode"], shipped["mode"])


def test_fmu_extra_is_in_dev():
    import tomllib
    from pathlib import Path
    toml = Path(__file__).resolve().parent.parent / "pyproject.toml"
    extras = tomllib.loads(toml.read_text())["project"]["optional-dependencies"]
    assert extras["fmu"] and set(extras["fmu"]) <= set(extras["dev"])


def test_tipping_ends_the_simulation_where_run_case_does(castor_fmu):
    """A load that vanishes ends the FMU's simulation there (terminateSimulation; with early
    return allowed the last output is at the tip), where run_case ends.  (Here the tip comes at
    a communication point: the torque step there takes the castor's load below zero at once.)"""
    import warnings

    from wmrgen.torques import Sinusoid
    out = castor_fmu
    m = Model("castor")
    law = Sinusoid(50.0, 3.0)  # drives the castor's load to zero within a tenth of a second
    table, t, u = _inputs(law, m.input_labels, t_end=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wmrgen.TippingWarning)
        ref = wmrgen.run_case("III", model="castor", torques=TimeSeries(t, u, "previous"), t_end=0.5)
    assert ref.status == "tipped" and 0 < ref.t[-1] < 0.5
    res = simulate_fmu(str(out), stop_time=0.5, output_interval=DT, input=table, output=["x_c", "y_c", "mode"],
                       early_return_allowed=True)
    print(f"tip: run_case at {ref.t[-1]:.12g} s, the FMU's last output at {res['time'][-1]:.12g} s")
    assert abs(res["time"][-1] - ref.t[-1]) < 1e-9
    assert np.hypot(res["x_c"][-1] - ref.x[-1, 0], res["y_c"][-1] - ref.x[-1, 1]) < 1e-6
