"""The four-wheel skid-steer model against its smoothed-Coulomb MuJoCo witness
(mujoco_skid.py), slip-stick runs: the same method as test_witness_sliding.py (levels eps
= 0.02, 0.005, 0.00125 m/s, dt = 0.02 eps, normal time constant 10 dt; a wheel slides in
the witness while its contact-point slip speed is above 8 eps).

The witness's four contacts are equal linear springs (constant impedance), which is the
model's equal_stiffness rule for the statically indeterminate loads.  Scenarios, from
rest, 3 s, mu = 0.3, side torques ramped from (1, 1) N m to (T_right, T_left) over 0.5 s,
held 0.5 s, ramped back by 1.5 s (each side's torque split equally between its wheels):
  (20, 20): the front pair slides (unloaded by the acceleration's pitch transfer), then
            all four; the rear pair re-grips first, then the front;
  (6, 14):  the front-left wheel spins alone; the other three hold the lateral rows, so
            the rigid model does not turn (the witness's lateral creep lets it yaw by
            O(eps)).
About 5 s per scenario on the project machine; the table is printed with ``pytest -s``.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

import wmrgen
from wmrgen import Options
from wmrgen.torques import TimeSeries

from . import mujoco_skid as ms
from .test_witness_sliding import DT_PER_EPS, EPS, RAMP, T_END, K, crossing_events, model_events, piecewise_linear

MU = 0.3
SCENARIOS = {"straight_20_20": (20.0, 20.0), "one_wheel_6_14": (6.0, 14.0)}


def run(T):
    model = wmrgen.Model("skid_steer")
    times, values = np.array(RAMP), np.array([(1.0, 1.0), T, T, (1.0, 1.0)])
    ref = wmrgen.Simulator(model, Options(dt_output=5e-4)).run(torques=TimeSeries(times, values), t_end=T_END, mu=MU)
    events = model_events(ref, model)
    fn = piecewise_linear(times, values)
    levels = []
    for eps in EPS:
        dt = DT_PER_EPS * eps
        t0 = time.perf_counter()
        o = ms.simulate({"mu": MU}, fn, T_END, coulomb_eps=eps, timestep=dt, timeconst=10 * dt)
        wall = time.perf_counter() - t0
        st = o["steps"]
        i = np.searchsorted(ref.t, o["t"] - 1e-7).clip(0, len(ref.t) - 1)
        assert np.abs(ref.t[i] - o["t"]).max() < 1e-7
        N = ref.normal_load[i]  # labels N_fr, N_fl, N_rr, N_rl
        levels.append({
            "eps": eps, "dt": dt, "wall": wall,
            "events": crossing_events(st["t"], {w: st[f"slip_speed_{w}"] for w in ms.WHEELS}, K * eps),
            "position": float(np.hypot(o["x"] - ref.x[i, 0], o["y"] - ref.x[i, 1]).max()),
            "heading": float(np.abs(o["phi"] - ref.x[i, 2]).max()),
            "loads": float(max(np.abs(o[f"N_{w}"][1:] - N[1:, k]).max() for k, w in enumerate(ms.WHEELS))),
        })
    return ref, events, levels


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_skid_steer_witness_converges_to_the_model(name):
    ref, events, levels = run(SCENARIOS[name])
    assert tuple(ref.labels["normal_load"]) == tuple(f"N_{w}" for w in ms.WHEELS)
    listed = [(w, k, t) for w in ms.WHEELS for k, t in events[w]]
    print(f"\nskid_steer {name}: model switches "
          + ", ".join(f"{s.time:.4f} {s.from_mode}->{s.to_mode}" for s in ref.switches))
    print("| eps | dt | max pos diff [m] | max heading diff [rad] | max load diff [N] | "
          + " | ".join(f"{w} {k} {t:.4f} [ms]" for w, k, t in listed) + " | wall [s] |")
    print("|---" * (6 + len(listed)) + "|")
    for lv in levels:
        cells = []
        for w, k, t in listed:
            j = [e for e in events[w]].index((k, t))
            ev = lv["events"][w]
            cells.append(f"{1e3 * (ev[j][1] - t):+.1f}" if j < len(ev) and ev[j][0] == k else "-")
        print(f"| {lv['eps']:g} | {lv['dt']:.2e} | {lv['position']:.4f} | {lv['heading']:.2e} | {lv['loads']:.3f} | "
              + " | ".join(cells) + f" | {lv['wall']:.1f} |")
    # the model goes rolling -> sliding -> rolling
    assert ref.status == "completed" and ref.mode[0] == "noslip" and ref.mode[-1] == "noslip"
    assert any(k == "onset" for _, k, _ in listed) and any(k == "regrip" for _, k, _ in listed)
    # the same switches wheel by wheel at every level
    for lv in levels:
        assert {w: [k for k, _ in e] for w, e in lv["events"].items()} == \
            {w: [k for k, _ in e] for w, e in events.items()}, (lv["eps"], lv["events"], events)
    pairs = list(itertools.pairwise(levels))
    # position: first order (ratios 0.26-0.34 measured); the loads (largest difference at the
    # 10 ms samples, found next to a switch, where the rigid loads jump with the accelerations)
    # shrink overall, 1.3-1.5 N -> 0.06-0.10 N measured
    assert all(b["position"] < 0.6 * a["position"] for a, b in pairs), [lv["position"] for lv in levels]
    assert levels[-1]["loads"] < 0.25 * levels[0]["loads"], [lv["loads"] for lv in levels]
    assert levels[-1]["position"] < 0.03 and levels[-1]["heading"] < 6e-3 and levels[-1]["loads"] < 0.5, levels[-1]
    for w, k, t in listed:
        j = events[w].index((k, t))
        d = [abs(lv["events"][w][j][1] - t) for lv in levels]
        if k == "onset":
            assert all(b < 0.6 * a for a, b in itertools.pairwise(d)) and d[-1] < 0.02, (w, k, d)
        else:
            assert d[-1] < 0.005, (w, k, d)


def test_skid_witness_rest_loads():
    """Hand statics: at rest on level ground each of the four equal springs carries a
    quarter of the weight, (m_p + 4 m_w) g / 4 = 117.6 N (the mass centre above C)."""
    p = ms.resolve_params(None)
    o = ms.simulate(None, (0.0, 0.0), 0.2, coulomb_eps=0.005, timestep=1e-4, timeconst=1e-3)
    want = (p["m_p"] + 4 * p["m_w"]) * p["g"] / 4
    for w in ms.WHEELS:
        assert np.all(np.abs(o[f"N_{w}"] - want) < 1e-4 * want), (w, o[f"N_{w}"].min(), o[f"N_{w}"].max(), want)
    assert np.abs(o["x"]).max() < 1e-9 and np.abs(o["phi"]).max() < 1e-9
