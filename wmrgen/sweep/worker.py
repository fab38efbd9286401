"""The chunk functions: the compiled core's batch route, and one Simulator run by run.

``batch_chunk(ChunkInput) -> ChunkOutput`` (the default where a C compiler exists) hands the
chunk's runs to the compiled core's batch route: summaries computed in C, no Python per
step or sample; what a summary does not hold comes from a recorded run of the same core,
for the runs that need it (see batch_chunk and README.md, "The batch chunk function").

``simulate_chunk(ChunkInput) -> ChunkOutput`` runs the chunk's scenarios one by one with
the public simulator (``Options(integrator="c")`` unless the sweep says otherwise) and
summarizes each ``Results``; batch_chunk uses it for the runs that ask for trajectories.
The Simulator (model, compiled core, CasADi functions) is built on a worker's first chunk
and kept for the next ones: per thread, keyed by the model, its structure hash and the
options.

A run that raises or fails is recorded (status "failed", the reason in one line), never
dropped; runs that stop early (tipping, switch cap) keep their status and message.
"""

from __future__ import annotations

import math
import os
import threading
import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import WorkerMismatch
from .chunk import COMPLETED, FAILED, FINAL_POSE, STATUS, SWITCH_LIMIT, TIPPED, ChunkInput, ChunkOutput, empty_output
from .design import law_from_row

if TYPE_CHECKING:
    from ..model import Model

# simulated seconds per second of one worker on one core: the runner sizes chunks with it
# (benchmarks/bench_sweep.py, 10 s Case II runs, mu ~ U(0.05, 0.3), on the shared 2-vCPU Xeon:
# simulate_chunk's loop 0.5-0.7 ms of CPU per run (its Simulator.run alone: about 0.5 ms),
# batch_chunk 0.29-0.32 ms)
SIMULATED_SECONDS_PER_SECOND = 2000.0
BATCH_SIMULATED_SECONDS_PER_SECOND = 30000.0

_local = threading.local()
LOADS = {"count": 0, "pid": os.getpid()}  # simulators built in this process (the tests read it)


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
    from ..base.errors import WmrgenWarning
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
    sliding = np.nonzero(mode != res.all_roll)[0]
    onset = float(t[sliding[0]]) if len(sliding) else math.nan
    peak, peak_t = peak_use(t, np.asarray(res.data["friction"]))
    pose = res.final_pose()
    ke = np.asarray(res.data["kinetic_energy"]).reshape(len(t), -1)[:, 0]
    work = np.asarray(res.data["work"])
    resets = float(sum(s.energy_jump for s in res.switches))
    balance = res.energy_balance()  # the potential energy (a slope's) included
    w_t, w_f = float(work[-1, 0]), float(work[-1, 1])
    return {
        "t_final": float(t[-1]), "time_in_mode": tim,
        "switch_times": [float(s.time) for s in res.switches],
        "switch_modes": [index[s.to_mode] for s in res.switches],
        "slip_onset": onset, "peak_friction_use": peak, "peak_friction_use_t": peak_t,
        "critical_mu": critical_mu(res) if not len(sliding) else math.nan,
        "final_pose": np.array([pose[k] for k in FINAL_POSE]),
        "kinetic_energy": float(ke[-1]), "work_torque": w_t, "work_friction": w_f, "energy_resets": resets,
        "energy_error": float(balance[-1]),
    }


def peak_use(t: np.ndarray, friction: np.ndarray) -> tuple[float, float]:
    """Max over samples and wheels of friction demand / limit, and the first sample time
    it is reached (friction: the record's rows demand_1, limit_1, ..., demand_vehicle,
    limit_vehicle; the last pair, the whole vehicle, is left out); NaN where no wheel has a
    positive limit."""
    f = np.asarray(friction)
    wheels = (f.shape[1] - 2) // 2
    if wheels > 0 and len(t) and np.all(f[:, 1:-2:2] > 0):  # the common case, without NaN bookkeeping
        per_sample = f[:, 0] / f[:, 1]
        for j in range(1, wheels):
            np.maximum(per_sample, f[:, 2 * j] / f[:, 2 * j + 1], out=per_sample)
        if not np.isnan(per_sample).any():
            k = int(per_sample.argmax())
            return float(per_sample[k]), float(t[k])
    dem, lim = f[:, 0:-2:2], f[:, 1:-2:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(lim > 0, dem / lim, np.nan)
    per_sample = np.full(len(t), np.nan)
    ok = ~np.all(np.isnan(ratio), axis=1)
    per_sample[ok] = np.nanmax(ratio[ok], axis=1)
    if ok.any():
        k = int(np.nanargmax(per_sample))
        return float(per_sample[k]), float(t[k])
    return math.nan, math.nan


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
    return float(critical_mu_of([cf], [N])[0])


def critical_mu_of(forces: list, loads: list) -> np.ndarray:
    """critical_mu of several runs at once from their samples: forces[j] (m_j, 3) rows
    F_Lo_r, F_Lo_l, F_La and loads[j] (m_j, 2) rows N_r, N_l (NaN for a run whose arrays
    are not of that form or have a load <= 0).  One bisection for all runs; a sample whose
    bracket lies below another sample's lower end cannot hold its run's maximum and is left
    out, which changes nothing but the work (each sample is bisected on its own, to 1e-14)."""
    out = np.full(len(forces), np.nan)
    parts: list[tuple[np.ndarray, ...]] = []  # per run: Flo, Fla, N, lo, hi, owner of the samples kept
    for j, (cf, n) in enumerate(zip(forces, loads)):
        cf, n = np.asarray(cf, float), np.asarray(n, float)
        if cf.ndim != 2 or cf.shape[1] != 3 or n.shape != (len(cf), 2) or not len(cf) or np.any(n <= 0):
            continue
        flo, fla = np.abs(cf[:, :2]), np.abs(cf[:, 2])
        a = np.max(flo / n, axis=1)
        b = np.maximum(a, np.min(np.sqrt(flo ** 2 + fla[:, None] ** 2) / n, axis=1))
        keep = b >= a.max()
        parts.append((flo[keep], fla[keep], n[keep], a[keep], b[keep], np.full(int(keep.sum()), j)))
    if not parts:
        return out
    Flo, Fla, N, lo, hi, owner = (np.concatenate(column) for column in zip(*parts))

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
    best = np.full(len(forces), -np.inf)
    np.maximum.at(best, owner, hi)
    done = np.isfinite(best)
    out[done] = best[done]
    return out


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


# --------------------------------------------------------------------------------------
# The batch chunk function: the compiled core's batch route, no Python per simulated step
# --------------------------------------------------------------------------------------
SWITCH_LOG = 16  # switches a batch summary keeps (times and modes entered)


def _core_status():
    """The core's statuses (sim.loop.CORE_OUTCOME) as ChunkOutput statuses; any other fails."""
    from ..sim.loop import CORE_OUTCOME
    return {k: STATUS.index(v) for k, v in CORE_OUTCOME.items()}


def _chunk_status(spec, codes: np.ndarray) -> np.ndarray:
    """ChunkOutput statuses of the core's status codes."""
    status = np.full(len(codes), FAILED, np.int8)
    for c in np.unique(codes):
        status[codes == c] = _core_status().get(spec.status_name(int(c)), FAILED)
    return status


def batch_route(options: dict) -> bool:
    """Whether runs with these wmrgen.Options keywords go through the compiled core:
    integrator "c" (a missing compiler is then an error, as for simulate_chunk's runs), or
    "auto" where a C compiler exists; "cvodes" and "scipy" keep their own routes."""
    from ..sim import core
    route = options.get("integrator", "auto")
    return route == "c" or (route == "auto" and core.available())


def batch_chunk(inp: ChunkInput) -> ChunkOutput:
    """The chunk contract (wmrgen.sweep.chunk) on the compiled core's batch route.

    The runs without a trajectory request go through the core's run_batch (summaries
    computed in C, one call per distinct t_end); a run with trajectory=True goes through
    simulate_chunk (Simulator.run), as does the whole chunk when the sweep's integrator is
    not the compiled core.  Most fields are the batch summary's own numbers, which are
    those of Simulator.run (the same integration: no record changes no step).  What a
    summary does not hold comes from a second run of the same core with its record, for
    the runs that need it only:

    * runs that rolled throughout: critical_mu and peak_friction_use(_t) from the samples,
      exactly as simulate_chunk computes them (rolling motion does not depend on mu, so
      runs that differ only in their friction coefficients, and whose batch runs ended in
      the bitwise same state, share one recorded run; their friction use is evaluated
      with each run's own parameters);
    * runs with more than 16 switches: all the switches (the summary keeps 16);
    * tipped runs: which normal load reached zero (for the message).

    A second run that disagrees with the batch (status, switch count, end time) sends its
    runs to simulate_chunk.  final_pose's path length (distance) is NaN for the batch's
    rows: it is a sum over samples, which the batch does not keep."""
    if not batch_route(inp.options):
        return simulate_chunk(inp)
    from ..sim.loop import tip_message
    from ..torques import sample_torques
    sim = simulator_for(inp)
    info = _batch_info(sim)
    core, o = sim.core, sim.options
    n, M = len(inp), len(inp.modes)
    out = empty_output(inp, COMPLETED, [""] * n)
    if n == 0:
        return out
    P, X0 = np.ascontiguousarray(inp.p, float), np.ascontiguousarray(inp.x0, float)
    t_end = np.asarray(inp.t_end, float)
    slow = np.asarray(inp.trajectory, bool).copy()  # rows for simulate_chunk
    fast = np.nonzero(~slow)[0]
    profiles: list = [None] * n
    known: dict = {}
    for i in fast:
        key = inp.torque[i].tobytes()
        if key not in known:
            known[key] = law_from_row(inp.torque_law, inp.torque[i]).profile()
        profiles[i] = known[key]
    summ = np.zeros(n, dtype=info["dtype"])
    for te in np.unique(t_end[fast]):
        idx = fast[t_end[fast] == te]
        sums = core.run_batch(P[idx], X0[idx], [profiles[i] for i in idx], float(te), sim.h, o.rtol, o.atol,
                              o.dt_output, o.event_tol, o.gamma, o.max_switches, o.max_steps, threads=1)
        summ[idx] = np.ctypeslib.as_array(sums)
    status = _chunk_status(sim.spec, summ["status"])
    status[slow] = COMPLETED  # simulate_chunk's, below
    out.status[:] = status
    ok = ~slow & (status != FAILED)
    r = np.nonzero(ok)[0]
    s = summ[r]
    out.t_final[r] = s["t_end"]
    out.time_in_mode[r] = s["time_in_mode"][:, :M]
    out.n_switches[r] = s["n_switches"].astype(np.int32)
    out.slip_onset[r] = np.where(s["first_slip"] < 0, np.nan, s["first_slip"])
    use, use_t = s["peak_use"], s["peak_use_t"]
    if use.shape[1]:
        peak = use.max(axis=1)
        out.peak_friction_use[r] = peak
        out.peak_friction_use_t[r] = np.where(use == peak[:, None], use_t, np.inf).min(axis=1)  # the earliest
    X = s["x"]
    ix, iy, iphi, ivx, ivy, iw = info["pose"]
    out.final_pose[r, 0], out.final_pose[r, 1], out.final_pose[r, 2] = X[:, ix], X[:, iy], X[:, iphi]
    out.final_pose[r, 3] = np.cos(X[:, iphi]) * X[:, ivx] + np.sin(X[:, iphi]) * X[:, ivy]
    out.final_pose[r, 4] = X[:, iw]
    out.final_pose[r, 5] = np.nan  # a path length needs the samples
    out.kinetic_energy[r] = s["ke_end"]
    out.work_torque[r] = s["work_torque"]
    out.work_friction[r] = s["work_friction"]
    out.energy_resets[r] = s["reset_energy"]
    out.energy_error[r] = (s["ke_end"] + s["pe_end"] - s["ke_start"] - s["pe_start"] - s["work_torque"]
                           - s["work_friction"] - s["reset_energy"])  # pe: the generated potential_energy, in C
    for i in np.nonzero(~slow & (status == FAILED))[0]:
        out.message[i] = _failure(sim, summ[i], int(summ["status"][i]))

    # the runs that need a recorded run of the core
    switches: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # row -> all its switches
    rolled = ok & (summ["first_slip"] < 0)
    need = ok & (rolled | (summ["n_switches"] > SWITCH_LOG) | (status == TIPPED))
    groups: dict = {}
    for i in np.nonzero(need)[0]:
        if rolled[i]:
            p = P[i].copy()
            p[info["friction"]] = 0.0
            key = (p.tobytes(), X0[i].tobytes(), inp.torque[i].tobytes(), t_end[i].tobytes(),
                   summ["x"][i].tobytes(), int(summ["steps"][i]), int(status[i]))
        else:
            key = int(i)
        groups.setdefault(key, []).append(int(i))
    critical: list = []  # (rows, contact forces, loads) of each rolled group
    for rows in groups.values():
        k = rows[0]
        rec = core.run(P[k], sim.h, profiles[k], X0[k], float(t_end[k]), o.rtol, o.atol, o.dt_output, o.event_tol,
                       o.gamma, o.max_switches, o.max_steps)
        if (_core_status().get(sim.spec.status_name(rec.status), FAILED) != status[k]
                or len(rec.switches) != summ["n_switches"][k] or not len(rec.t) or rec.t[-1] != summ["t_end"][k]):
            slow[rows] = True
            continue
        if summ["n_switches"][k] > SWITCH_LOG:
            switches[k] = (np.array([w[0] for w in rec.switches], np.float64),
                           np.array([w[2] for w in rec.switches], np.int8))
        if status[k] == TIPPED:
            c = rec.state.last_crossing if rec.state is not None else -1
            for i in rows:
                out.message[i] = tip_message(sim.spec, int(rec.mode[-1]), c, float(rec.t[-1]))
        if rolled[k]:
            # the same samples for every run of the group, the friction use with each run's own
            # parameters (the split of the lateral force between the wheels depends on mu);
            # critical_mu once per distinct set of ground forces and loads (which rolling leaves
            # independent of mu: in practice once per group)
            U = sample_torques(profiles[k], rec.t, rec.mode)
            shared: list = []
            for i in rows:
                fields = core.fields(rec.mode, rec.x, U, P[i])
                out.peak_friction_use[i], out.peak_friction_use_t[i] = peak_use(rec.t, fields[:, info["fric"]])
                cf, load = fields[:, info["cf"]], fields[:, info["N"]]
                if shared and bool((shared[1] == cf).all()) and bool((shared[2] == load).all()):
                    shared[0].append(i)
                else:
                    shared = [[i], cf, load]
                    critical.append(shared)
    if critical:
        values = critical_mu_of([c[1] for c in critical], [c[2] for c in critical])
        for (rows, _, _), v in zip(critical, values):
            out.critical_mu[rows] = v
    for i in np.nonzero(~slow & (status == SWITCH_LIMIT))[0]:
        out.message[i] = _switch_limit_message(sim, summ[i], switches.get(int(i)))

    # the switches of the batch's rows, then the rows simulate_chunk runs
    sub = None
    if slow.any():
        idx = np.nonzero(slow)[0]
        sub = simulate_chunk(_rows(inp, idx))
        for name in ChunkOutput.SCALARS + ("time_in_mode", "final_pose", "status", "n_switches"):
            getattr(out, name)[idx] = getattr(sub, name)
        for j, i in enumerate(idx):
            out.message[i] = sub.message[j]
            a, b = sub.switch_offsets[j], sub.switch_offsets[j + 1]
            switches[int(i)] = (sub.switch_times[a:b], sub.switch_modes[a:b])
        out.trajectories = sub.trajectories
    out.n_switches[~slow & (status == FAILED)] = 0
    out.switch_offsets = np.concatenate([[0], np.cumsum(out.n_switches, dtype=np.int64)]).astype(np.int64)
    total = int(out.switch_offsets[-1])
    out.switch_times = np.zeros(total, np.float64)
    out.switch_modes = np.zeros(total, np.int8)
    plain = np.nonzero(ok & ~slow & (out.n_switches <= SWITCH_LOG))[0]
    plain = plain[[int(i) not in switches for i in plain]] if switches else plain
    if len(plain):
        slot = np.arange(SWITCH_LOG)
        mask = slot[None, :] < out.n_switches[plain][:, None]
        pos = (out.switch_offsets[plain][:, None] + slot[None, :])[mask]
        out.switch_times[pos] = summ["switch_t"][plain][mask]
        out.switch_modes[pos] = summ["switch_to"][plain][mask].astype(np.int8)
    for row, (times, modes) in switches.items():
        a, b = out.switch_offsets[row], out.switch_offsets[row + 1]
        out.switch_times[a:b], out.switch_modes[a:b] = times, modes
    return out


def _rows(inp: ChunkInput, idx: np.ndarray) -> ChunkInput:
    """Some rows of a chunk as a chunk of their own."""
    return ChunkInput(inp.model, inp.structure_hash, inp.version, inp.options, inp.modes, inp.run[idx], inp.p[idx],
                      inp.x0[idx], inp.torque_law, inp.torque[idx], inp.t_end[idx], inp.trajectory[idx])


_INFO: dict = {}


def rolling_free_parameters(m: Model) -> list[int]:
    """The columns of the parameters a rolled run does not depend on (batch_chunk's runs that
    differ only in them share one recorded run), by the manifest's roles: a wheel's one friction
    coefficient (kind "mu"; a static and kinetic pair keeps its runs apart) used for nothing but
    friction (one use per wheel it is the coefficient of), in a model with an all-rolling mode."""
    if m.all_roll is None:
        return []
    uses = {i.symbol: len(i.used_in) for i in m.info}
    return [m.parameter_names.index(n) for n in m.friction_parameters()
            if m.friction_kind(n) == "mu" and uses[n] == len(m.friction_wheels(n))]


def _batch_info(sim) -> dict:
    """What batch_chunk needs of a Simulator, computed once: the summary's numpy dtype, the
    columns of the core's record fields, the friction coefficients' parameter columns, the
    state columns of the final pose."""
    info = _INFO.get(id(sim))
    if info is not None and info["sim"] is sim:
        return info
    m, spec = sim.model, sim.spec
    cols, c = {}, len(m.input_labels)
    for name in spec.record_fields:
        k = len(m.labels(f"{spec.modes[0].name}_outputs", name))
        cols[name] = slice(c, c + k)
        c += k
    friction = rolling_free_parameters(m)
    labels = list(m.state_labels)
    info = {"sim": sim, "dtype": np.dtype(sim.core.S.Summary), "fric": cols["friction"], "cf": cols["contact_force"],
            "N": cols["normal_load"], "friction": np.array(friction, dtype=np.int64),
            "pose": [labels.index(k) for k in ("x_c", "y_c", "phi", "xdot_c", "ydot_c", "phidot")]}
    _INFO[id(sim)] = info
    return info


def _failure(sim, s, code: int) -> str:
    """The message of a batch run that failed: Simulator.run's words for the same stop."""
    t = float(s["t_end"])
    started = int(s["steps"]) > 0 or int(s["rhs_evaluations"]) > 0
    from ..sim.loop import core_failure_message, no_mode_message
    name = sim.spec.status_name(code)
    mode = sim.spec.names[int(s["mode"])] if 0 <= int(s["mode"]) < len(sim.spec.names) else "?"
    if name == "NO_MODE":
        if not started:
            return f"SimulationError: {no_mode_message(0.0, None)}"
        return f"SimulationError: {no_mode_message(t, mode)}"
    if name == "BAD_INPUT" and not started:
        return "InputError: the initial state, torques or parameters are not finite"
    if name in ("MAX_STEPS", "STEP_UNDERFLOW", "NOT_FINITE"):
        labels = (*sim.model.state_labels, "work_torque", "work_friction")
        return "SimulationError: " + core_failure_message(name, t, mode, float(s["h_fail"]), int(s["fail_index"]),
                                                          labels, sim.options.max_steps)
    return f"SimulationError: the compiled core returned status {name} at t = {t:.9g} s"


def _switch_limit_message(sim, s, log) -> str:
    """Simulator.run's message for a run stopped at max_switches (log: all its switches, as
    (times, modes entered), when the summary's 16 are not all of them)."""
    from types import SimpleNamespace

    from ..sim.simulator import _switch_pattern
    names = sim.spec.names
    if log is None:
        k = int(s["n_switches"])
        times, to = s["switch_t"][:k], s["switch_to"][:k]
    else:
        times, to = log
    # _switch_pattern reads the last switches' times and the last one's modes
    sw = [SimpleNamespace(time=float(t), from_mode=names[int(to[j - 1])] if j else "?", to_mode=names[int(to[j])])
          for j, t in enumerate(times)]
    return (f"more than max_switches = {sim.options.max_switches} switches by t = {float(s['t_end']):.9g} s"
            f"{_switch_pattern(sw)}; run stopped, results up to there are returned")


def null_chunk(inp: ChunkInput) -> ChunkOutput:
    """A chunk function that simulates nothing (every run 'completed' at t = 0, no
    switches): the benchmark measures the engines' own cost per chunk with it."""
    out = empty_output(inp, COMPLETED, [""] * len(inp))
    out.t_final[:] = 0.0
    return out


simulate_chunk.simulated_seconds_per_second = SIMULATED_SECONDS_PER_SECOND  # type: ignore[attr-defined]
batch_chunk.simulated_seconds_per_second = BATCH_SIMULATED_SECONDS_PER_SECOND  # type: ignore[attr-defined]
null_chunk.simulated_seconds_per_second = 1e9  # type: ignore[attr-defined]
