"""The structural models against the MuJoCo witness: as the witness's contact is made
stiff, its trajectory and its loads converge to the generated model's.

The witness (mujoco_robot.py) is a 3-D rigid-body simulation built by hand from the same
numbers (a free-floating platform with roll and pitch, spinning wheel bodies, a castor
sphere, soft contacts); it shares no code with derive/ or wmrgen/ and is checked against
hand statics in test_mujoco_witness.py.  Its gyroscopic moments, castor load and pitch
balance come from MuJoCo's own dynamics, so agreement tests the new physics of
models/castor, payload and slope (loads with pitch, wheel gyroscopics, a loaded castor,
a payload off the axis, gravity on an inclined plane).

Case III's torques (T_r = 3, T_l = 5 N m) from rest, mu = 0.7 (rolling), 5 s; castor
rolling resistance off (the witness's castor is frictionless).  Contact time constants
0.02, 0.005, 0.002 s: MuJoCo's deviation from rigid contact is about first order in the
time constant (creep), so the differences must shrink with it; at 0.002 s (measured on
the project machine): position 3-6 mm, heading 0.3-0.6 mrad, loads 0.01-0.14 N after
the first 0.1 s.  About 5 s in all.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import wmrgen
from wmrgen.torques import Constant

from . import mujoco_robot as mr

TORQUES, T_END, TIMECONSTS = (3.0, 5.0), 5.0, (0.02, 0.005, 0.002)
SLOPE = 0.0872664626  # models/slope.toml: alpha

# the witness's parameters for each model file (castor 0.35 m ahead of the axle in both)
WITNESS = {
    "castor": {"mu": 0.7},
    "payload": {"mu": 0.7, "payload": [{"mass": 8.0, "pos": (0.0, 0.12, 0.30), "inertia": (0.05, 0.05, 0.05)}]},
    "slope": {"mu": 0.7, "slope": SLOPE, "slope_dir": 0.0},
}


def differences(ref, o) -> dict:
    i = np.searchsorted(ref.t, o["t"] - 1e-12).clip(0, len(ref.t) - 1)
    same = np.abs(ref.t[i] - o["t"]) < 1e-9
    i, t = i[same], o["t"][same]
    assert len(t) > 400
    N = ref.normal_load[i]
    late = t >= 0.1  # the witness's loads settle from their rest values within ~50 time constants
    return {
        "position": float(np.hypot(o["x"][same] - ref.x[i, 0], o["y"][same] - ref.x[i, 1]).max()),
        "heading": float(np.abs(o["phi"][same] - ref.x[i, 2]).max()),
        "loads": float(max(np.abs(o[f"{k}_avg"][same][late] - N[late, j]).max()
                           for j, k in enumerate(("N_r", "N_l", "N_c")))),
    }


@pytest.mark.parametrize("name", list(WITNESS))
def test_witness_converges_to_the_model(name):
    model = wmrgen.Model(name)
    assert model.parameter_dict()["x_c0"] + model.parameter_dict()["d"] == pytest.approx(
        mr.resolve_params(None)["castor_offset"])
    ref = wmrgen.Simulator(model).run(torques=Constant(*TORQUES), t_end=T_END, c_rr=0.0)
    assert ref.status == "completed" and set(ref.mode) == {"noslip"}
    assert np.hypot(*ref.x[-1, :2]) > 15.0  # a real manoeuvre: ~16-26 m and a turn
    runs = [differences(ref, mr.simulate(WITNESS[name], TORQUES, T_END, contact={"timeconst": tc}))
            for tc in TIMECONSTS]
    print(f"\n{name}: " + "; ".join(f"tc {tc}: " + ", ".join(f"{k} {v:.4g}" for k, v in r.items())
                                   for tc, r in zip(TIMECONSTS, runs)))
    for k in ("position", "heading"):
        assert runs[1][k] < 0.5 * runs[0][k] and runs[2][k] < 0.6 * runs[1][k], (k, [r[k] for r in runs])
    assert runs[2]["loads"] < runs[0]["loads"]
    assert runs[2]["position"] < 0.01 and runs[2]["heading"] < 1e-3 and runs[2]["loads"] < 0.3, runs[2]


def test_witness_tells_the_structures_apart():
    """The agreement above is not a coincidence of similar models: the castor model's
    trajectory against the payload witness (and the other way round) differs by more
    than ten times the converged difference."""
    castor = wmrgen.Simulator("castor").run(torques=Constant(*TORQUES), t_end=T_END, c_rr=0.0)
    o = mr.simulate(WITNESS["payload"], TORQUES, T_END, contact={"timeconst": 0.002})
    assert differences(castor, o)["position"] > 0.1
