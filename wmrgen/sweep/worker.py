"""The default chunk function: one reused ``wmrgen.Simulator`` per worker process.

``simulate_chunk(ChunkInput) -> ChunkOutput`` runs the chunk's scenarios one by one with
the public simulator (``Options(integrator="c")`` unless the sweep says otherwise) and
summarizes each ``Results``.  The Simulator (model, compiled segment library, CasADi
functions) is built on a worker's first chunk and kept for the next ones: per thread,
keyed by the model, its structure hash and the options.

A run that raises is recorded (status "failed", the exception in one line), never
dropped; the warnings of runs that stop early (tipping, switch cap) become their status.
"""

from __future__ import annotations

import math
import os
import threading
import warnings

import numpy as np

from .chunk import COMPLETED, FAILED, FINAL_POSE, SWITCH_LIMIT, TIPPED, ChunkInput, ChunkOutput, empty_output
from .design import law_from_row

# simulated seconds per second of one worker on one core: the runner sizes chunks with it
# (benchmarks/bench_sweep.py: 5.3-5.8 ms of CPU per 10 s Case II run on a 2.6 GHz Xeon core)
SIMULATED_SECONDS_PER_SECOND = 2000.0

_local = threading.local()
LOADS = {"count": 0, "pid": os.getpid()}  # simulators built in this process (the tests read it)


class WorkerMismatch(RuntimeError):
    """A worker's wmrgen or model is not the client's."""


def simulator_for(inp: ChunkInput):
    """This thread's Simulator for the chunk's model and options (built once)."""
    import wmrgen
    if inp.version != wmrgen.__version__:
        raise WorkerMismatch(f"worker (pid {os.getpid()}) has wmrgen {wmrgen.__version__}, the client "
                             f"{inp.version}: install the same version on every worker")
    cache = getattr(_local, "simulators", None)
    if cache is None:
        cache = _local.simulators = {}
    key = (inp.model, inp.structure_hash, tuple(sorted(inp.options.items())))
    sim = cache.get(key)
    if sim is None:
        sim = wmrgen.Simulator(inp.model, wmrgen.Options(**inp.options))
        have = sim.model.manifest["model"]["structure_hash"]
        if have != inp.structure_hash:
            raise WorkerMismatch(f"worker (pid {os.getpid()}): model {inp.model!r} has structure {have}, the "
                                 f"client's {inp.structure_hash}: the workers must load the same generated model")
        if tuple(sim.model.modes) != tuple(inp.modes):
            raise WorkerMismatch(f"worker (pid {os.getpid()}): model {inp.model!r} has modes {sim.model.modes}")
        cache[key] = sim
        if LOADS["pid"] != os.getpid():  # a forked child starts its own count
            LOADS.update(count=0, pid=os.getpid())
        LOADS["count"] += 1
    return sim


def simulate_chunk(inp: ChunkInput) -> ChunkOutput:
    """The chunk contract (wmrgen.sweep.chunk) implemented with wmrgen.Simulator, run by run."""
    from ..errors import WmrgenWarning
    sim = simulator_for(inp)
    n, modes = len(inp), list(inp.modes)
    out = empty_output(inp, COMPLETED, [""] * n)
    switch_times: list[list[float]] = []
    switch_modes: list[list[int]] = []
    traj: list[dict] = []
    for i in range(n):
        try:
            law = law_from_row(inp.torque_law, inp.torque[i])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", WmrgenWarning)
                res = sim.run(x0=inp.x0[i], torques=law, t_end=float(inp.t_end[i]), p=inp.p[i])
            row = summarize(res, modes)
        except Exception as exc:  # recorded with its message, never dropped
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            out.status[i] = FAILED
            out.message[i] = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
            switch_times.append([])
            switch_modes.append([])
            continue
        code = {"completed": COMPLETED, "tipped": TIPPED, "switch_limit": SWITCH_LIMIT}.get(res.status, FAILED)
        out.status[i] = code
        # a status the summary has no code for (a newer simulator's) is kept in the message
        out.message[i] = res.message if code != FAILED else f"{res.status}: {res.message}"
        for name in ChunkOutput.SCALARS:
            getattr(out, name)[i] = row[name]
        out.time_in_mode[i] = row["time_in_mode"]
        out.final_pose[i] = row["final_pose"]
        switch_times.append(row["switch_times"])
        switch_modes.append(row["switch_modes"])
        if inp.trajectory[i]:
            traj.append(trajectory_columns(res, int(inp.run[i]), modes, sim.model.state_labels))
    out.n_switches = np.array([len(s) for s in switch_times], np.int32)
    out.switch_offsets = np.concatenate([[0], np.cumsum(out.n_switches)]).astype(np.int64)
    out.switch_times = np.array([t for s in switch_times for t in s], np.float64)
    out.switch_modes = np.array([m for s in switch_modes for m in s], np.int8)
    if traj:
        out.trajectories = {k: np.concatenate([t[k] for t in traj]) for k in traj[0]}
    return out


FRICTION_COLUMNS = ("demand_r", "limit_r", "demand_l", "limit_l", "demand_vehicle", "limit_vehicle")
WORK_COLUMNS = ("W_torque", "W_friction")


def summarize(res, modes: list[str]) -> dict:
    """The summary numbers of one Results (the ChunkOutput fields of one row), from its
    public record: t, x, mode, switches, data["friction"], data["work"], data["kinetic_energy"]."""
    t, mode = np.asarray(res.t, float), np.asarray(res.mode).astype(str)
    index = {m: k for k, m in enumerate(modes)}
    # Results.time_in_mode(), vectorized: the time from each sample to the next counts for its mode
    names, codes = np.unique(mode[:-1], return_inverse=True)
    per = np.bincount(codes.ravel(), weights=np.diff(t), minlength=len(names)) if len(t) > 1 else np.zeros(0)
    tim = np.zeros(len(modes))
    for name, v in zip(names, per):
        tim[index[str(name)]] = v
    sliding = np.nonzero(mode != "noslip")[0]
    onset = float(t[sliding[0]]) if len(sliding) else math.nan
    f = np.asarray(res.data["friction"])
    dem, lim = f[:, 0:-2:2], f[:, 1:-2:2]  # per wheel (the last pair is the whole vehicle)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(lim > 0, dem / lim, np.nan)
    per_sample = np.full(len(t), np.nan)
    ok = ~np.all(np.isnan(ratio), axis=1)
    per_sample[ok] = np.nanmax(ratio[ok], axis=1)
    if ok.any():
        k = int(np.nanargmax(per_sample))
        peak, peak_t = float(per_sample[k]), float(t[k])
    else:
        peak, peak_t = math.nan, math.nan
    pose = res.final_pose()
    ke = np.asarray(res.data["kinetic_energy"]).reshape(len(t), -1)[:, 0]
    work = np.asarray(res.data["work"])
    resets = float(sum(s.energy_jump for s in res.switches))
    w_t, w_f = float(work[-1, 0]), float(work[-1, 1])
    return {
        "t_final": float(t[-1]), "time_in_mode": tim,
        "switch_times": [float(s.time) for s in res.switches],
        "switch_modes": [index[s.to_mode] for s in res.switches],
        "slip_onset": onset, "peak_friction_use": peak, "peak_friction_use_t": peak_t,
        "critical_mu": critical_mu(res) if not len(sliding) else math.nan,
        "final_pose": np.array([pose[k] for k in FINAL_POSE]),
        "kinetic_energy": float(ke[-1]), "work_torque": w_t, "work_friction": w_f, "energy_resets": resets,
        "energy_error": float(ke[-1] - ke[0] - w_t - w_f - resets),
    }


def critical_mu(res) -> float:
    """For a run that rolled throughout: the smallest friction coefficient mu, common to all
    wheels, at which the same motion still rolls at every sample (NaN where the record has
    no ground forces of a two-wheel robot: rows F_Lo_r, F_Lo_l, F_La; loads N_r, N_l).

    Rolling motion and its forces do not depend on mu.  A sample passes the per-wheel test
    iff |F_Lo_i| <= mu N_i on both wheels and the lateral force fits in what they have left,
    |F_La| <= sum_i sqrt((mu N_i)^2 - F_Lo_i^2); both sides grow with mu, so each sample's
    threshold is bracketed between max_i |F_Lo_i| / N_i and the smallest mu at which one wheel
    alone carries its share, and bisected (all samples at once)."""
    try:
        cf, N = np.asarray(res.data["contact_force"]), np.asarray(res.data["normal_load"])
    except (KeyError, TypeError):
        return math.nan
    if cf.ndim != 2 or cf.shape[1] != 3 or N.shape != (len(cf), 2) or np.any(N <= 0):
        return math.nan
    Flo, Fla = np.abs(cf[:, :2]), np.abs(cf[:, 2])
    lo = np.max(Flo / N, axis=1)
    hi = np.maximum(lo, np.min(np.sqrt(Flo ** 2 + Fla[:, None] ** 2) / N, axis=1))

    def passes(mu):
        lim = mu[:, None] * N
        cap = np.sqrt(np.maximum(lim ** 2 - Flo ** 2, 0.0)).sum(axis=1)
        return Fla <= cap

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = passes(mid)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
        if np.all(hi - lo <= 1e-14 * np.maximum(hi, 1e-300)):
            break
    return float(hi.max())


def trajectory_columns(res, run: int, modes: list[str], state_labels) -> dict[str, np.ndarray]:
    """The samples of one run as flat columns (the contract's trajectory form): run, t, the
    state by its labels, mode, the friction demand and limit, the work and kinetic energy."""
    n = len(res.t)
    cols: dict[str, np.ndarray] = {"run": np.full(n, run, np.int64), "t": np.asarray(res.t, float)}
    for k, name in enumerate(state_labels):
        cols[name] = np.asarray(res.x[:, k], float)
    index = {m: k for k, m in enumerate(modes)}
    cols["mode"] = np.array([index[str(m)] for m in res.mode], np.int8)
    f = np.asarray(res.data["friction"])
    for k, name in enumerate(FRICTION_COLUMNS[:-2]):
        cols[name] = f[:, k].astype(float)
    cols["demand_vehicle"], cols["limit_vehicle"] = f[:, -2].astype(float), f[:, -1].astype(float)
    w = np.asarray(res.data["work"])
    for k, name in enumerate(WORK_COLUMNS):
        cols[name] = w[:, k].astype(float)
    cols["kinetic_energy"] = np.asarray(res.data["kinetic_energy"]).reshape(n, -1)[:, 0].astype(float)
    return cols


def null_chunk(inp: ChunkInput) -> ChunkOutput:
    """A chunk function that simulates nothing (every run 'completed' at t = 0, no
    switches): the benchmark measures the engines' own cost per chunk with it."""
    out = empty_output(inp, COMPLETED, [""] * len(inp))
    out.t_final[:] = 0.0
    return out


simulate_chunk.simulated_seconds_per_second = SIMULATED_SECONDS_PER_SECOND  # type: ignore[attr-defined]
null_chunk.simulated_seconds_per_second = 1e9  # type: ignore[attr-defined]
