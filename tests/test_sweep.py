"""wmrgen.sweep: designs, the chunk contract, storage, both engines, the slip map, the CLI.

The physics checks lean on one fact: rolling motion and its forces do not depend on mu,
so a run that rolled gives the friction threshold of its motion exactly (critical_mu);
every run with less friction must slip, every one with more must roll.  In Case II
(equal torques, straight line) the threshold is linear in the torque amplitude and is
0.1601 at 4 N m (docs/reproduction.md)."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

import wmrgen  # noqa: E402
from wmrgen.base.errors import InputError, OwnershipError, SimulationError  # noqa: E402
from wmrgen.sweep import STATUS, ChunkInput, Sweep, Uniform, run, slip_map  # noqa: E402
from wmrgen.sweep.chunk import ContractError, empty_output  # noqa: E402
from wmrgen.sweep.design import LAW_FIELDS, Normal  # noqa: E402
from wmrgen.sweep.runner import default_chunk_function  # noqa: E402
from wmrgen.sweep.worker import batch_chunk, null_chunk, simulate_chunk  # noqa: E402

SLIP_GRID = {"torque.amplitude": [2.0, 4.0, 6.0], "mu": list(np.linspace(0.04, 0.3, 14))}


def case_ii(**kw):
    kw.setdefault("torque", {"law": "sinusoid", "amplitude": 4.0, "omega": 1.0})
    kw.setdefault("t_end", 10.0)
    return Sweep("paper", **kw)


@pytest.fixture(scope="module")
def grid_result(tmp_path_factory):
    """A Case II slip map (3 amplitudes x 14 mu values), run in this process on the default
    chunk function (batch_chunk: runs 0 and 20, with trajectories, through Simulator.run)."""
    out = tmp_path_factory.mktemp("sweep") / "grid"
    sw = case_ii(grid=SLIP_GRID, trajectories=[0, 20])
    res = run(sw, out, engine="inline", chunk_size=5, progress=False)
    return sw, res


# ---- designs --------------------------------------------------------------------------
def test_grid_order_and_seeded_draws_are_reproducible():
    sw = case_ii(grid={"torque.amplitude": [1.0, 2.0, 3.0], "t_end": [5.0, 10.0]},
                 random={"mu": Uniform(0.05, 0.3)}, samples=4, seed=7)
    assert sw.n_runs == 24
    v = sw.inputs()
    # first grid axis slowest, then the second, then the draws
    assert v["torque.amplitude"].tolist() == [a for a in (1.0, 2.0, 3.0) for _ in range(8)]
    assert v["t_end"].tolist() == [t for _ in range(3) for t in (5.0, 10.0) for _ in range(4)]
    assert np.all((v["mu"] >= 0.05) & (v["mu"] < 0.3)) and len(np.unique(v["mu"])) == 24
    # same seed, same draws; any slice of the table is the same rows; chunking cannot change a run
    again = case_ii(grid={"torque.amplitude": [1.0, 2.0, 3.0], "t_end": [5.0, 10.0]},
                    random={"mu": Uniform(0.05, 0.3)}, samples=4, seed=7)
    assert np.array_equal(again.inputs()["mu"], v["mu"]) and again.hash == sw.hash
    for lo, hi in ((0, 5), (5, 17), (17, 24)):
        part = sw.scenarios(lo, hi)
        assert np.array_equal(part["run"], np.arange(lo, hi))
        assert np.array_equal(part["p"][:, sw.model.parameter_names.index("mu")], v["mu"][lo:hi])
        assert np.array_equal(part["t_end"], v["t_end"][lo:hi])
    # another axis leaves mu's draws alone; another seed changes them
    more = case_ii(grid={"torque.amplitude": [1.0, 2.0, 3.0], "t_end": [5.0, 10.0]},
                   random={"mu": Uniform(0.05, 0.3), "m_p": Normal(34.6, 1.0)}, samples=4, seed=7)
    assert np.array_equal(more.inputs()["mu"], v["mu"]) and more.hash != sw.hash
    other = case_ii(grid={"torque.amplitude": [1.0, 2.0, 3.0], "t_end": [5.0, 10.0]},
                    random={"mu": Uniform(0.05, 0.3)}, samples=4, seed=8)
    assert not np.array_equal(other.inputs()["mu"], v["mu"]) and other.hash != sw.hash


def test_normal_and_choice_draws_have_their_distribution():
    sw = case_ii(random={"m_p": Normal(34.0, 2.0), "torque.amplitude": {"choice": [2.0, 4.0, 8.0]}},
                 samples=20000, seed=3)
    v = sw.inputs()
    assert abs(v["m_p"].mean() - 34.0) < 0.05 and abs(v["m_p"].std() - 2.0) < 0.05
    values, counts = np.unique(v["torque.amplitude"], return_counts=True)
    assert values.tolist() == [2.0, 4.0, 8.0] and np.all(np.abs(counts / 20000 - 1 / 3) < 0.02)


def test_the_example_toml_and_dotted_keys(tmp_path):
    from wmrgen.cli.sweep import EXAMPLE
    path = tmp_path / "s.toml"
    path.write_text(EXAMPLE)
    sw = Sweep.from_toml(path)
    assert sw.n_runs == 8 * 20 and sw.law == "sinusoid" and len(sw.trajectory_runs) == 3
    assert sw.axes == ["torque.amplitude", "mu"] and sw.options["max_switches"] == 200
    s = sw.scenarios(0, sw.n_runs)
    f = LAW_FIELDS["sinusoid"]
    assert np.array_equal(s["torque"][:, f.index("amplitude_r")], s["torque"][:, f.index("amplitude_l")])
    assert np.all(s["p"][:, sw.model.parameter_names.index("h")] == 0.2)
    # the stored normalized form rebuilds the same sweep
    assert Sweep.from_dict(json.loads(json.dumps(sw.to_dict()))).hash == sw.hash


def test_x0_speed_starts_rolling_straight():
    sw = case_ii(x0={"phi": 0.6}, random={"x0.speed": Uniform(0.1, 2.0), "r": Uniform(0.08, 0.12)}, samples=5)
    s = sw.scenarios()
    slip = np.array([sw.model.slip_velocities(x, p) for x, p in zip(s["x0"], s["p"])])
    assert np.abs(slip).max() < 1e-12
    speed = s["x0"][:, 8] * np.cos(0.6) + s["x0"][:, 9] * np.sin(0.6)
    assert np.allclose(speed, sw.inputs()["x0.speed"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("kw, words", [
    ({"grid": {"foo": [1.0]}}, "unknown parameter 'foo'"),
    ({"grid": {"x0.warp": [1.0]}}, "unknown state entry 'warp'"),
    ({"grid": {"mu": [0.1]}, "x0": {"warp": 1.0}}, "x0.warp: unknown state entry 'warp'"),
    ({"grid": {"torque.speed": [1.0]}}, "has no field 'speed'"),
    ({"grid": {"mu": []}}, "empty list"),
    ({"grid": {"mu": {"start": 0.1, "stop": 0.3, "num": 0}}}, "empty range (num = 0)"),
    ({"grid": {"mu": {"start": 0.1, "stop": 0.1, "num": 5}}}, "empty range"),
    ({"grid": {"mu": {"start": 0.3, "stop": 0.1, "step": 0.1}}}, "empty range"),
    ({"random": {"mu": Uniform(0.3, 0.3)}, "samples": 4}, "empty range"),
    ({"grid": {"mu": {"start": 0.1, "stop": 0.3, "num": -2}}}, "negative count (-2)"),
    ({"random": {"mu": Uniform(0.1, 0.3)}, "samples": -5}, "negative count (-5)"),
    ({"grid": {"mu": [0.1]}, "trajectories": -1}, "negative count (-1)"),
    ({"grid": {"mu": [0.1]}, "trajectories": [3]}, "run 3 is outside 0..0"),
    ({"random": {"mu": Uniform(0.1, 0.3)}}, "give the number of random draws"),
    ({"grid": {"mu": [0.1]}, "samples": 3}, "no axis is random"),
    ({}, "no axes"),
    ({"grid": {"mu": [0.2, -0.1]}}, "run 1 (mu = -0.1): parameter mu"),
    ({"grid": {"m_p": [30.0, 0.0]}}, "run 1 (m_p = 0): parameter m_p"),
    ({"grid": {"mu": [0.1], "t_end": [0.0]}}, "t_end must be > 0"),
    ({"grid": {"mu": [0.1]}, "options": {"rk": 4}}, "unknown option 'rk'"),
    ({"grid": {"mu": [0.1]}, "options": {"progress": True}}, "unknown option 'progress'"),
    ({"grid": {"mu": [0.1]}, "options": {"rtol": -1.0}}, "option rtol"),
    ({"grid": {"mu": [0.1]}, "parameters": {"bogus": 1.0}}, "unknown parameter 'bogus'"),
    ({"grid": {"mu": [0.1]}, "torque": {"law": "square"}}, "unknown law 'square'"),
    ({"grid": {"mu": [0.1]}, "torque": {"law": "constant", "T_r": 1.0}}, "needs T_l"),
    ({"grid": {"mu": [0.1], "x0.speed": [1.0], "x0.thetadot_r": [2.0]}}, "do not give x0.thetadot_r"),
])
def test_bad_designs_are_refused_in_one_line(kw, words):
    with pytest.raises(InputError) as err:
        case_ii(**kw)
    text = str(err.value)
    assert words in text and "\n" not in text, text


def test_bad_toml_names_the_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    for text, words in (("model = 'paper'\n[gird]\nmu = [0.1]\n", "unknown key 'gird'"),
                        ("[grid]\nmu = [0.1\n", "not valid TOML"),
                        ("model = 'nonexistent'\n[grid]\nmu = [0.1]\n", "model: no generated model"),
                        ("[random]\nmu = {gaussian = [0.1, 0.2]}\nsamples = 3\n", "random.mu: a random axis is")):
        path.write_text(text)
        with pytest.raises(wmrgen.WmrgenError) as err:
            Sweep.from_toml(path)
        assert str(path) in str(err.value) and words in str(err.value), str(err.value)


# ---- one sweep, checked against physics and against direct runs ---------------------------
def test_every_run_once_and_the_slip_boundary_is_the_critical_mu(grid_result):
    sw, res = grid_result
    t = res.summary().to_pandas()
    assert t["run"].tolist() == list(range(sw.n_runs))
    assert set(t["status"]) == {"completed"}
    crit = {}
    for amp, rows in t.groupby("torque_amplitude"):
        rolled = rows[~rows["slipped"]]
        assert len(rolled) and len(rows[rows["slipped"]]), amp
        c = rolled["critical_mu"].to_numpy()
        assert np.ptp(c) < 1e-9 * c.mean()           # one threshold per amplitude, whatever mu
        crit[amp] = c.mean()
        assert rows[rows["slipped"]]["mu"].max() < crit[amp] <= rolled["mu"].min()
        assert rows[rows["slipped"]]["critical_mu"].isna().all()
        assert rows[rows["slipped"]]["slip_onset"].notna().all() and rolled["slip_onset"].isna().all()
    # straight line: the friction needed is linear in the torque; 0.1601 at 4 N m (the reproduction)
    assert abs(crit[4.0] - 0.1601) < 5e-5
    assert abs(crit[2.0] / 2.0 - crit[6.0] / 6.0) < 1e-9
    # physics of every row: power balance, friction dissipates, time adds up
    assert t["energy_error"].abs().max() < 1e-3
    assert t["work_friction"].max() < 1e-9
    modes = [f"time_{m}" for m in sw.model.modes]
    assert np.allclose(t[modes].sum(axis=1), t["t_final"], atol=1e-9)
    assert (t["n_switches"] == t["switch_times"].map(len)).all()


def test_stored_rows_are_the_runs_a_simulator_gives(grid_result):
    """Run k of the file has run k's inputs and results: runs simulated directly (3, rolling,
    and 15, slipping, on the batch route; 20 with its trajectory on Simulator.run)."""
    sw, res = grid_result
    t = res.summary().to_pandas().set_index("run")
    sim = wmrgen.Simulator("paper", wmrgen.Options(**sw.options))
    for k in (3, 15, 20):
        row = t.loc[k]
        direct = sim.run(torques=wmrgen.Sinusoid(row["torque_amplitude"], 1.0), t_end=10.0, mu=row["mu"])
        assert row["slipped"] == direct.slipped() and row["status"] == direct.status
        assert row["n_switches"] == len(direct.switches)
        assert np.allclose(row["switch_times"], [s.time for s in direct.switches], rtol=0, atol=1e-12)
        assert list(row["switch_modes"]) == [s.to_mode for s in direct.switches]
        pose = direct.final_pose()
        assert row["final_x"] == pytest.approx(pose["x"], abs=1e-12)
        assert row["final_speed"] == pytest.approx(pose["speed"], abs=1e-12)
        if k == 20:  # Simulator.run's row: the path length of its samples
            assert row["distance"] == pytest.approx(pose["distance"], abs=1e-12)
        else:  # a batch row keeps no samples, hence no path length
            assert np.isnan(row["distance"])
        tim = direct.time_in_mode()
        assert row["time_noslip"] == pytest.approx(tim.get("noslip", 0.0), abs=1e-12)
        assert row["work_friction"] == pytest.approx(direct.data["work"][-1, 1], abs=1e-12)
    # the stored trajectories are those runs' samples
    tr = res.trajectories(runs=[20]).to_pandas()
    direct = sim.run(torques=wmrgen.Sinusoid(t.loc[20, "torque_amplitude"], 1.0), t_end=10.0, mu=t.loc[20, "mu"])
    assert len(tr) == len(direct.t) and np.allclose(tr["t"], direct.t) and np.allclose(tr["thetadot_r"],
                                                                                        direct.x[:, 11])
    assert tr["mode"].tolist() == [str(m) for m in direct.mode]
    assert sorted(res.trajectories().to_pandas()["run"].unique().tolist()) == [0, 20]


def test_files_carry_identity_and_read_without_wmrgen(grid_result):
    sw, res = grid_result
    meta = pq.read_schema(res.summary_path).metadata
    assert meta[b"wmrgen.structure_hash"].decode() == sw.model.manifest["model"]["structure_hash"]
    assert meta[b"wmrgen.version"].decode() == wmrgen.__version__
    assert json.loads(meta[b"wmrgen.sweep"])["grid"][0][0] == "torque.amplitude"
    assert pq.read_schema(res.trajectories_path).metadata[b"wmrgen.sweep_hash"] == sw.hash.encode()
    schema = pq.read_schema(res.summary_path)
    assert schema.field("slip_onset").metadata[b"unit"] == b"s"
    assert sorted(p.name for p in res.folder.iterdir()) == [".lock", "summary.parquet", "sweep.json",
                                                            "trajectories.parquet"]
    # plain pandas and polars, no wmrgen involved
    code = ("import sys, pandas, polars; d = pandas.read_parquet(sys.argv[1]); p = polars.read_parquet(sys.argv[1]); "
            "print(len(d), p.height, d['switch_times'].map(len).sum(), p['switch_times'].list.len().sum(), "
            "'wmrgen' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(res.summary_path)], capture_output=True, text=True,
                         check=True).stdout.split()
    n = sw.n_runs
    switches = int(res.summary().column("n_switches").to_numpy().sum())
    assert out == [str(n), str(n), str(switches), str(switches), "False"]


def test_slip_map_draws_the_sweep_and_the_critical_curve(grid_result, tmp_path):
    from wmrgen.sweep import critical_mu_curve
    _, res = grid_result
    fig = slip_map(res, path=tmp_path / "map.png")
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("friction") and "torque amplitude" in ax.get_ylabel()
    curve = critical_mu_curve(res)
    (line,) = [ln for ln in ax.lines if "critical" in ln.get_label()]
    assert np.allclose(line.get_xdata(), curve["critical_mu"]) and np.allclose(line.get_ydata(), [2.0, 4.0, 6.0])
    with pytest.raises(InputError, match="no axis 'm_p'"):
        slip_map(res, x="mu", y="m_p")
    with pytest.raises(InputError, match=r"cannot write \.txt"):
        slip_map(res, path=tmp_path / "map.txt")


# ---- outcomes that are not "completed" ------------------------------------------------------
def test_a_failing_run_is_recorded_with_its_message(tmp_path, monkeypatch):
    """simulate_chunk keeps a run that raises (status failed, the exception in one line) and
    runs the rest of its chunk; a run at its switch cap keeps its status and message.  (The
    batch route's failures: test_batch_chunk_records_failures_tipping_and_switch_caps.)"""
    real = wmrgen.Simulator.run

    def flaky(self, x0=None, torques=None, t_end=10.0, p=None, **kw):
        if abs(p[self.model.parameter_names.index("mu")] - 0.1) < 1e-12:
            raise SimulationError("no consistent contact mode at t = 1 s (injected)")
        return real(self, x0, torques, t_end, p, **kw)

    monkeypatch.setattr(wmrgen.Simulator, "run", flaky)
    sw = case_ii(grid={"mu": [0.125, 0.1, 0.3]}, options={"max_switches": 1})
    t = run(sw, tmp_path / "f", engine="inline", chunk_size=3, chunk_function=simulate_chunk,
            progress=False).summary().to_pandas()
    assert t["status"].tolist() == ["switch_limit", "failed", "completed"]
    assert t["message"][1] == "SimulationError: no consistent contact mode at t = 1 s (injected)"
    assert "max_switches = 1" in t["message"][0] and t["message"][2] == ""
    assert t.loc[1, ["t_final", "final_x", "kinetic_energy"]].isna().all() and t["n_switches"][1] == 0


# ---- the batch chunk function against Simulator.run, run by run -----------------------------
def chunk_input(sw: Sweep, trajectory=(), lo: int = 0, hi: int | None = None) -> ChunkInput:
    s = sw.scenarios(lo, hi)
    return ChunkInput(model=sw.model_ref, structure_hash=sw.structure_hash, version=wmrgen.__version__,
                      options=dict(sw.options), modes=tuple(sw.model.modes), run=s["run"], p=s["p"], x0=s["x0"],
                      torque_law=sw.law, torque=s["torque"], t_end=s["t_end"],
                      trajectory=np.isin(s["run"], list(trajectory)))


# slipping and rolling runs of every law: straight (Case II) and turning, several end times,
# a torque jump, runs past the batch summary's 16 switches and at their switch cap
MIXED = [
    (dict(grid={"torque.amplitude": [2.0, 4.0, 6.0], "mu": list(np.linspace(0.05, 0.3, 6))}), (4, 11)),
    (dict(torque={"law": "sinusoid", "amplitude_r": 4.0, "amplitude_l": 1.0, "omega": 1.0},
          grid={"torque.amplitude_l": [-2.0, 1.0], "mu": [0.05, 0.2, 0.6], "t_end": [4.0, 7.0]}), (5,)),
    (dict(torque={"law": "constant", "T_r": 1.0, "T_l": 0.5}, t_end=5.0,
          grid={"torque.T_r": [0.5, 3.0], "mu": [0.05, 0.1, 0.5]}), ()),
    (dict(torque={"law": "step", "time": 1.0, "before": 0.5, "after": -2.5}, t_end=4.0,
          grid={"torque.after_r": [-2.5, 1.0], "mu": [0.05, 0.5]}), ()),
    (dict(torque={"law": "ramp", "t_start": 0.5, "t_end": 3.0, "start": 0.0, "end": 3.0}, t_end=4.0,
          grid={"mu": [0.05, 0.15, 0.4]}), ()),
    (dict(torque={"law": "sinusoid", "amplitude": 4.0, "omega": 3.0}, t_end=20.0, grid={"mu": [0.1, 0.12, 0.15]},
          options={"max_switches": 30}), (1,)),
]
CRITICAL_MU_RTOL = 1e-12  # the README's tolerance for batch_chunk's critical_mu against simulate_chunk's


@pytest.mark.compiler
@pytest.mark.parametrize("case", range(len(MIXED)))
def test_batch_chunk_agrees_with_simulate_chunk(case):
    kw, traj = MIXED[case]
    sw = case_ii(**kw)
    inp = chunk_input(sw, trajectory=traj)
    ref, out = simulate_chunk(inp), batch_chunk(inp)
    out.check(inp)
    assert out.status.tolist() == ref.status.tolist() and out.message == ref.message
    assert np.array_equal(out.n_switches, ref.n_switches) and np.array_equal(out.switch_offsets, ref.switch_offsets)
    assert np.array_equal(out.switch_modes, ref.switch_modes)
    assert np.allclose(out.switch_times, ref.switch_times, rtol=0, atol=1e-9)
    assert np.allclose(out.final_pose[:, :5], ref.final_pose[:, :5], rtol=0, atol=1e-9)
    assert np.allclose(out.time_in_mode, ref.time_in_mode, rtol=0, atol=1e-9)
    for name in ("t_final", "slip_onset", "kinetic_energy", "work_torque", "work_friction", "energy_resets",
                 "energy_error"):
        assert np.allclose(getattr(out, name), getattr(ref, name), rtol=0, atol=1e-9, equal_nan=True), name
    rolled, asked = np.isnan(ref.slip_onset), inp.trajectory
    assert np.array_equal(np.isnan(out.slip_onset), rolled)
    assert np.array_equal(np.isnan(out.critical_mu), np.isnan(ref.critical_mu))
    assert np.allclose(out.critical_mu, ref.critical_mu, rtol=CRITICAL_MU_RTOL, atol=0, equal_nan=True)
    # friction use: a rolled run's from its samples, as simulate_chunk; a slipped run's is 1 (a
    # sliding wheel uses all its friction), reached when it first slid
    assert np.allclose(out.peak_friction_use[rolled], ref.peak_friction_use[rolled], rtol=1e-12, atol=0)
    assert np.array_equal(out.peak_friction_use_t[rolled], ref.peak_friction_use_t[rolled])
    slid = ~rolled & ~asked
    assert np.all(out.peak_friction_use[slid] == 1.0) and np.all(ref.peak_friction_use[slid] > 1 - 1e-9)
    assert np.array_equal(out.peak_friction_use_t[slid], out.slip_onset[slid])
    # the path length needs samples: only the rows that went through Simulator.run have it
    assert np.isnan(out.final_pose[~asked, 5]).all()
    assert np.array_equal(out.final_pose[asked], ref.final_pose[asked])
    if len(traj):
        assert out.trajectories.keys() == ref.trajectories.keys()
        assert all(np.array_equal(out.trajectories[k], ref.trajectories[k]) for k in ref.trajectories)
    else:
        assert out.trajectories is None and ref.trajectories is None
    # what the case is there for
    if case in (0, 1):
        assert rolled.any() and (~rolled).any()
    if case == len(MIXED) - 1:
        assert ref.n_switches.max() > 16 and "switch_limit" in {STATUS[s] for s in ref.status}


@pytest.mark.compiler
def test_batch_chunk_records_failures_tipping_and_switch_caps(monkeypatch):
    """no_mode / bad batch runs are failed with Simulator.run's words (the time being where the
    core stopped, not its last sample); tipped runs name the load; switch caps keep their
    status and message; an empty chunk is an empty output."""
    sw = case_ii(grid={"mu": [0.1, 0.125, 0.3]}, options={"max_steps": 60, "max_switches": 1})
    inp = chunk_input(sw)
    ref, out = simulate_chunk(inp), batch_chunk(inp)
    out.check(inp)
    assert [STATUS[s] for s in out.status] == [STATUS[s] for s in ref.status] == ["failed", "failed", "completed"]
    for text in out.message[:2]:
        assert text.startswith("SimulationError: the compiled core stopped at t = ") and "max_steps = 60" in text
    assert np.isnan(out.t_final[:2]).all() and np.isnan(out.final_pose[:2]).all()
    assert out.n_switches[:2].tolist() == [0, 0]
    capped = batch_chunk(chunk_input(case_ii(grid={"mu": [0.125, 0.3]}, options={"max_switches": 1})))
    assert [STATUS[s] for s in capped.status] == ["switch_limit", "completed"]
    assert "more than max_switches = 1" in capped.message[0] and capped.n_switches.tolist() == [1, 0]
    # tipping: a fast turn in place with a high mass centre, past the model's own parameter check
    # (the chunk contract's parameters are validated by the sweep: here they are given directly)
    m = sw.model
    P = np.tile(m.parameters(), (3, 1))
    P[:, m.parameter_names.index("mu")], P[:, m.parameter_names.index("h")] = [1.0, 1.0, 0.3], [0.35, 0.3, 0.35]
    tip = ChunkInput("paper", sw.structure_hash, wmrgen.__version__, {"integrator": "c"}, tuple(m.modes),
                     np.arange(3, dtype=np.int64), P, np.zeros((3, len(m.state_labels))), "constant",
                     np.tile([-8.0, 8.0], (3, 1)), np.full(3, 5.0), np.zeros(3, bool))
    out = batch_chunk(tip)
    monkeypatch.setattr(wmrgen.Model, "check_parameters", lambda self, q: np.asarray(q, float))
    ref = simulate_chunk(tip)
    assert [STATUS[s] for s in out.status] == [STATUS[s] for s in ref.status] == ["tipped", "tipped", "completed"]
    assert out.message == ref.message and "normal load N_r of contact r reached zero" in out.message[0]
    assert np.allclose(out.t_final, ref.t_final, rtol=0, atol=1e-9)
    empty = chunk_input(sw, lo=0, hi=0)
    batch_chunk(empty).check(empty)


@pytest.mark.compiler
def test_the_default_chunk_function_is_the_batch_route(tmp_path):
    """With a C compiler every sweep on the compiled core runs on batch_chunk (the tests above
    and the engine and fault tests run on it); a sweep on another integrator keeps
    simulate_chunk, and batch_chunk handed one runs it there too."""
    assert default_chunk_function(case_ii(grid={"mu": [0.1]}).options) is batch_chunk
    assert default_chunk_function({"integrator": "auto"}) is batch_chunk
    assert default_chunk_function({"integrator": "cvodes"}) is simulate_chunk
    sw = case_ii(grid={"mu": [0.1, 0.3]}, t_end=2.0, options={"integrator": "scipy"})
    inp = chunk_input(sw)
    out, ref = batch_chunk(inp), simulate_chunk(inp)
    assert np.array_equal(out.final_pose, ref.final_pose) and not np.isnan(out.final_pose[:, 5]).any()
    assert batch_chunk.simulated_seconds_per_second > simulate_chunk.simulated_seconds_per_second


def test_a_chunk_function_that_breaks_the_contract_stops_the_sweep(tmp_path):
    sw = case_ii(grid={"mu": [0.1, 0.2, 0.3, 0.4]})
    with pytest.raises(ContractError, match="chunk output t_final"):
        run(sw, tmp_path / "c", engine="inline", chunk_size=2, chunk_function=_short_chunk, progress=False)
    # the pluggable function: a do-nothing one fills the same table
    t = run(sw, tmp_path / "n", engine="inline", chunk_function=null_chunk, progress=False).summary()
    assert t.column("status").to_pylist() == ["completed"] * 4 and t.column("t_final").to_pylist() == [0.0] * 4


def _short_chunk(inp: ChunkInput):
    out = empty_output(inp, 0, [""] * len(inp))
    out.t_final = out.t_final[:-1]
    return out


# ---- the output folder -----------------------------------------------------------------------
def test_folders_with_other_data_are_refused_before_any_run(tmp_path, grid_result):
    sw, res = grid_result
    before = {p.name: p.read_bytes() for p in res.folder.iterdir() if p.is_file() and p.name != ".lock"}
    other = case_ii(grid={"mu": [0.1, 0.2]})
    with pytest.raises(OwnershipError, match="holds another sweep"):
        run(other, res.folder, engine="inline")
    assert {p.name: p.read_bytes() for p in res.folder.iterdir() if p.is_file() and p.name != ".lock"} == before
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("my data")
    with pytest.raises(OwnershipError, match="not a wmrgen sweep"):
        run(other, user, engine="inline")
    (user / "sweep.json").write_text('{"writer": "someone else"}')
    with pytest.raises(OwnershipError, match="not written by wmrgen sweep"):
        run(other, user, engine="inline")
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt", "sweep.json"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        run(other, tmp_path / "file", engine="inline")
    # the same sweep again: complete, nothing runs, nothing is rewritten
    again = run(sw, res.folder, engine="inline", progress=False)
    assert again.ran == 0 and again.complete
    assert {p.name: p.read_bytes() for p in res.folder.iterdir() if p.is_file() and p.name != ".lock"} == before
    with pytest.raises(InputError, match="started with chunk size 5"):
        run(sw, res.folder, engine="inline", chunk_size=7)


def test_an_unreachable_scheduler_is_one_line_and_creates_nothing(tmp_path):
    pytest.importorskip("distributed")
    sw = case_ii(grid={"mu": [0.1]})
    with pytest.raises(InputError) as err:
        run(sw, tmp_path / "d", dask="tcp://127.0.0.1:9", dask_timeout=1.0)
    assert "cannot reach the scheduler" in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "d").exists()


# ---- engines ------------------------------------------------------------------------------------
def test_local_processes_and_a_dask_cluster_write_the_same_table(tmp_path, grid_result):
    distributed = pytest.importorskip("distributed")
    sw, res = grid_result
    reference = res.summary()
    local = run(sw, tmp_path / "local", workers=2, chunk_size=5, progress=False)
    assert local.summary().equals(reference)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        remote = run(sw, tmp_path / "dask", client=client, chunk_size=5, progress=False)
        loads = client.run(_loads)
    assert remote.summary().equals(reference)
    assert pq.read_table(remote.trajectories_path).equals(pq.read_table(res.trajectories_path))
    # each worker built its simulator once, for all the chunks it ran
    assert sorted(loads.values()) == [1, 1]


def _loads():
    from wmrgen.sweep.worker import LOADS
    return LOADS["count"]


# ---- progress and the command line -------------------------------------------------------------
def test_progress_line_and_quiet_off_a_terminal(capsys, tmp_path):
    from wmrgen.sweep.progress import Progress
    buf = io.StringIO()
    bar = Progress(1000, already=100, enabled=True, stream=buf, interval=0.0)
    bar.add(50, failed=2)
    bar.close()
    line = buf.getvalue().split("\r")[-1].strip()
    assert line.startswith("150/1000 runs (15 %)") and "runs/s" in line and "left" in line and "2 failed" in line
    run(case_ii(grid={"mu": [0.2, 0.3]}), tmp_path / "q", engine="inline")  # progress=None: stderr is no terminal
    assert capsys.readouterr().err == ""


def cli(monkeypatch, *args):
    import wmrgen.cli as wcli
    from wmrgen.cli import sweep as sweep_command
    if sweep_command not in wcli.COMMANDS:
        monkeypatch.setattr(wcli, "COMMANDS", (*wcli.COMMANDS, sweep_command))
    return wcli.main(list(args))


def test_cli_runs_resumes_and_draws(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text("t_end = 10.0\n[torque]\nlaw = 'sinusoid'\n[grid]\ntorque.amplitude = [3.0, 5.0]\n"
                    "mu = {start = 0.1, stop = 0.25, num = 4}\n")
    out = tmp_path / "out"
    assert cli(monkeypatch, "sweep", str(spec), "--out", str(out), "--workers", "1", "--slip-map",
               str(tmp_path / "m.png")) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith(f"{out / 'summary.parquet'}: 8 runs (8 completed);") and "8 runs now" in lines[0]
    assert lines[-1] == f"wrote {tmp_path / 'm.png'}" and (tmp_path / "m.png").stat().st_size > 1000
    assert cli(monkeypatch, "sweep", "--out", str(out)) == 0  # no TOML: the stored sweep
    assert "already complete" in capsys.readouterr().out
    assert cli(monkeypatch, "sweep", "--example") == 0
    assert "[grid]" in capsys.readouterr().out


@pytest.mark.parametrize("args, words", [
    (["--out", "OUT", "--chunk-size", "-4"], "--chunk-size is a negative count (-4)"),
    (["--out", "OUT", "--workers", "0"], "--workers must be at least 1"),
    (["--out", "OUT", "--slip-map", "m.txt"], "cannot write .txt"),
    (["--out", "OUT", "--slip-map", "m.png", "--x", "m_p"], "--x m_p: not an axis"),
    (["--out", "OUT", "--x", "mu"], "give --slip-map"),
    (["--out", "OUT", "--dask", "tcp://127.0.0.1:9", "--dask-timeout", "1"], "cannot reach the scheduler"),
    (["--out", "/nonexistent/out"], "the folder /nonexistent does not exist"),
    (["--out", "OUT", "--dask", "local", "--workers", "2"], "a Dask cluster has its own workers"),
    ([], "give --out DIR"),
    ("BAD", "unknown parameter 'foo'"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, monkeypatch, capsys, args, words):
    spec = tmp_path / "s.toml"
    spec.write_text("[grid]\nfoo = [1.0]\n" if args == "BAD" else "[grid]\nmu = [0.1, 0.2]\ntorque.amplitude = [1.0]\n")
    argv = ["sweep", str(spec)] + ([] if args == "BAD" else [a.replace("OUT", str(tmp_path / "o")) for a in args])
    if args == "BAD":
        argv += ["--out", str(tmp_path / "o")]
    try:
        code = cli(monkeypatch, *argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and words in err and len(err.splitlines()) == 1, (code, err)
    assert not (tmp_path / "o").exists()

