"""Slip-stick runs of the structural models against the MuJoCo witness with a smoothed
Coulomb law: as the smoothing speed eps and the time step shrink, the witness's slip
onsets, re-grips and poses converge to the generated model's.

The witness (mujoco_robot.py, ``coulomb_eps``): wheel contacts normal-only (condim 1),
and at every step a tangential force F = -mu N v_t / sqrt(|v_t|^2 + eps^2) at each
wheel's contact point (v_t its horizontal slip velocity, N its normal load of the
previous step), applied with xfrc_applied between mj_step1 and mj_step2 (semi-implicit
Euler).  The rigid model's rolling wheel is the limit eps -> 0 of that law, including its
split of the axle's lateral force (in the creep regime the law shares it in proportion
to each wheel's capacity left, sqrt((mu N)^2 - F_Lo^2), the rule of
derive/contacts/dynamics.py -- that is an identity of the law, not a tuning).

Scenario (each model): torques ramped from (1, 1) N m to (T_r, T_l) over 0.5 s, held 0.5 s,
ramped back to (1, 1) by 1.5 s, 3 s from rest, castor rolling resistance off, a low
friction coefficient; the generated model goes rolling -> sliding -> rolling (asserted).

Levels: eps = 0.02, 0.005, 0.00125 m/s; time step dt = 0.02 s/(m/s) * eps (the explicit
friction force is stable for dt < ~2 m_eff eps / (mu N) ~ 0.25 eps: 12x margin);
MuJoCo's normal contact time constant 10 dt.

Switches in the witness: a wheel slides while its contact-point slip speed (per step) is
above K * eps, K = 8 (the creep of a rolling wheel at friction use u is
eps u / sqrt(1 - u^2): 8 eps is u = 0.992).  The model's switches are its mode changes,
mapped per wheel (a wheel slides in the modes whose ``sliding`` lists it).  A fixed K
leaves a bias of about -1 / (2 K^2 du/dt) in an onset as eps -> 0 (the witness crosses
8 eps while still creeping, at u = 0.992: a few ms here), below the differences
measured; see README.md.  Each test takes about 7 s on the project machine (the slow one 25 s); the tables
are printed with ``pytest -s``.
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

from . import mujoco_robot as mr
from .test_witness_vs_models import WITNESS

T_END = 3.0
EPS = (0.02, 0.005, 0.00125)  # smoothing speeds of the three levels [m/s]
DT_PER_EPS = 0.02  # time step per unit eps [s / (m/s)]
K = 8.0  # a wheel slides in the witness while its slip speed > K * eps
RAMP = (0.0, 0.5, 1.0, 1.5)  # (1, 1) -> (T_r, T_l) -> held -> (1, 1) N m

# model: (wheel friction coefficient, held torques (T_r, T_l) [N m]); the witness's other
# parameters (payload, slope) are those of the rolling comparison
SCENARIOS = {
    "castor": (0.3, (3.0, 9.0)),  # noslip -> slip_l -> slip -> noslip
    "payload": (0.25, (6.0, 5.0)),  # noslip -> slip_r -> noslip
    "slope": (0.3, (4.0, 9.0)),  # noslip -> slip_l -> slip -> noslip (downhill)
}


def torque_table(T):
    return np.array(RAMP), np.array([(1.0, 1.0), T, T, (1.0, 1.0)])


def piecewise_linear(times, values):
    """t -> (T_r, T_l), linear between the table's rows (held outside), as TimeSeries."""
    ts, vs = [float(t) for t in times], [tuple(map(float, v)) for v in values]

    def fn(t):
        if t <= ts[0]:
            return vs[0]
        for i in range(1, len(ts)):
            if t < ts[i]:
                a = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
                return tuple(v0 + a * (v1 - v0) for v0, v1 in zip(vs[i - 1], vs[i]))
        return vs[-1]
    return fn


def model_events(ref, model) -> dict:
    """Per wheel, the list of (kind, time) of the model's run: 'onset' when a mode that
    lets the wheel slide begins, 'regrip' when it ends."""
    sliding = {name: set(m["sliding"]) for name, m in model.manifest["modes"].items()}
    out = {w: [] for w in model.manifest["wheels"]}
    for s in ref.switches:
        for w in out:
            a, b = w in sliding[s.from_mode], w in sliding[s.to_mode]
            if a != b:
                out[w].append(("onset" if b else "regrip", s.time))
    return out


def crossing_events(t, speeds: dict, threshold: float) -> dict:
    """Per wheel, (kind, time) where its slip speed crosses threshold (linear interpolation)."""
    out = {}
    for w, s in speeds.items():
        above = s > threshold
        ev = []
        for i in np.nonzero(above[1:] != above[:-1])[0]:
            tc = t[i] + (threshold - s[i]) / (s[i + 1] - s[i]) * (t[i + 1] - t[i])
            ev.append(("onset" if above[i + 1] else "regrip", float(tc)))
        out[w] = ev
    return out


def pose_differences(ref, o) -> dict:
    # (the witness's sample times carry the rounding of ~1e5 time steps: ~1e-11 s)
    i = np.searchsorted(ref.t, o["t"] - 1e-7).clip(0, len(ref.t) - 1)
    same = np.abs(ref.t[i] - o["t"]) < 1e-7
    i = i[same]
    assert same.sum() > 250
    dpos = np.hypot(o["x"][same] - ref.x[i, 0], o["y"][same] - ref.x[i, 1])
    return {"position": float(dpos.max()), "heading": float(np.abs(o["phi"][same] - ref.x[i, 2]).max()),
            "final_position": float(dpos[-1])}


def run(name, eps_levels=EPS):
    mu, T = SCENARIOS[name]
    model = wmrgen.Model(name)
    times, values = torque_table(T)
    law = TimeSeries(times, values)
    # the model on a fine output grid (the crossings of its own slip speeds are read on it)
    ref = wmrgen.Simulator(model, Options(dt_output=5e-4)).run(torques=law, t_end=T_END, c_rr=0.0, mu=mu)
    sv = ref.slip_velocity  # delta_dot_r, delta_dot_l, zeta_dot: contact-point slip (-delta_dot, zeta_dot)
    ref_speed = {"r": np.hypot(sv[:, 0], sv[:, 2]), "l": np.hypot(sv[:, 1], sv[:, 2])}
    events = model_events(ref, model)
    fn = piecewise_linear(times, values)
    levels = []
    for eps in eps_levels:
        dt = DT_PER_EPS * eps
        t0 = time.perf_counter()
        o = mr.simulate({**WITNESS[name], "mu": mu}, fn, T_END, contact={"timeconst": 10 * dt}, timestep=dt,
                        coulomb_eps=eps, record_steps=True, average=False, settle_time=0.3)
        wall = time.perf_counter() - t0
        st = o["steps"]
        wit = crossing_events(st["t"], {w: st[f"slip_speed_{w}"] for w in "rl"}, K * eps)
        same_threshold = crossing_events(ref.t, ref_speed, K * eps)
        levels.append({"eps": eps, "dt": dt, "wall": wall, "events": wit, "ref_crossings": same_threshold,
                       **pose_differences(ref, o)})
    return ref, events, levels


def table(name, ref, events, levels) -> str:
    mu, T = SCENARIOS[name]
    lines = [f"\n{name}: mu = {mu}, held torques {T} N m; model switches: "
             + ", ".join(f"{s.time:.4f} {s.from_mode}->{s.to_mode}" for s in ref.switches),
             "| eps [m/s] | dt [s] | max pos diff [m] | max heading diff [rad] | final pos diff [m] | "
             + " | ".join(f"{w} {k} {t:.4f}: dt_sw, dt_cross [ms]" for w in "rl" for k, t in events[w])
             + " | wall [s] |",
             "|---" * (6 + sum(len(v) for v in events.values())) + "|"]
    for lv in levels:
        cells = []
        for w in "rl":
            for j, (k, t) in enumerate(events[w]):
                ev, rc = lv["events"][w], lv["ref_crossings"][w]
                a = f"{1e3 * (ev[j][1] - t):+.1f}" if j < len(ev) and ev[j][0] == k else "-"
                b = f"{1e3 * (ev[j][1] - rc[j][1]):+.1f}" if j < min(len(ev), len(rc)) and ev[j][0] == rc[j][0] == k \
                    else "-"
                cells.append(f"{a}, {b}")
        lines.append(f"| {lv['eps']:g} | {lv['dt']:.2e} | {lv['position']:.4f} | {lv['heading']:.2e} | "
                     f"{lv['final_position']:.4f} | " + " | ".join(cells) + f" | {lv['wall']:.1f} |")
    return "\n".join(lines)


def check(ref, events, levels):
    """The assertions on a run of the model and its witness levels (see the test)."""
    # the model really goes rolling -> sliding -> rolling
    assert ref.status == "completed" and ref.mode[0] == "noslip" and ref.mode[-1] == "noslip"
    kinds = [k for ev in events.values() for k, _ in ev]
    assert kinds.count("onset") >= 1 and kinds.count("regrip") >= 1
    assert np.hypot(*ref.x[-1, :2]) > 3.0  # metres of travel, not a twitch
    # the witness has the same switches, wheel by wheel, at every level
    for lv in levels:
        assert {w: [k for k, _ in ev] for w, ev in lv["events"].items()} == \
            {w: [k for k, _ in ev] for w, ev in events.items()}, (lv["eps"], lv["events"], events)
    pairs = list(itertools.pairwise(levels))
    # poses: the differences shrink (about first order in eps: ratio 0.25 predicted, 0.33-0.39
    # measured) and are small at the finest level
    for key in ("position", "heading"):
        assert all(b[key] < 0.5 * a[key] for a, b in pairs), (key, [lv[key] for lv in levels])
    assert levels[-1]["position"] < 0.02 and levels[-1]["heading"] < 6e-3, levels[-1]
    for w, ev in events.items():
        for j, (kind, t_model) in enumerate(ev):
            d = [abs(lv["events"][w][j][1] - t_model) for lv in levels]
            if kind == "onset":
                # onsets: slow starts (the slip grows like (t - t_switch)^2 from a continuous
                # ramp of the friction demand), converging like eps^0.6 here (ratios 0.28-0.46): < 0.6
                assert all(b < 0.6 * a for a, b in itertools.pairwise(d)), (w, kind, d)
                assert d[-1] < 0.08, (w, kind, d)
            else:
                # re-grips: the slip falls linearly through the threshold; converged to a few ms
                # already at eps = 0.005 (the difference is then that of two O(eps) offsets of
                # opposite sign, the witness's lag and the threshold's lead, and need not shrink
                # monotonically)
                assert all(abs(lv["events"][w][j][1] - t_model) < 0.01 for lv in levels if lv["eps"] <= 0.005)
                assert d[-1] < 0.005, (w, kind, d)
                # against the model's own slip speed falling through the same threshold: first
                # order (ratio 0.25 predicted, 0.31-0.35 measured)
                c = [abs(lv["events"][w][j][1] - lv["ref_crossings"][w][j][1]) for lv in levels]
                assert all(b < 0.5 * a for a, b in itertools.pairwise(c)), (w, kind, c)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_sliding_witness_converges_to_the_model(name):
    ref, events, levels = run(name)
    print(table(name, ref, events, levels))
    check(ref, events, levels)


@pytest.mark.slow
def test_sliding_witness_fourth_level():
    """The castor model (four switches per wheel pair, the slowest onset) with a fourth
    level, eps = 0.0003125 m/s (dt 6.25e-6 s): the trends go on.  About 25 s; the other
    two models' four-level tables are in README.md (same run(name, levels) call)."""
    name = "castor"
    ref, events, levels = run(name, EPS + (EPS[-1] / 4,))
    print(table(name, ref, events, levels))
    check(ref, events, levels)
