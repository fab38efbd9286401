"""The chunk contract: what a chunk function receives and returns.

A sweep is cut into chunks of consecutive runs.  An engine calls a *chunk function*
``f(ChunkInput) -> ChunkOutput`` once per chunk (or per piece of a chunk, when a chunk is
split to isolate a run that kills its worker), in a worker process that keeps whatever
it loads (the model, compiled code) between calls.  The function is pure: the same input
gives the same output, so a chunk lost with its worker is simply computed again.

Everything crossing the boundary is numpy arrays (plus a few strings), one row per run,
in the order of ``ChunkInput.run``; no wmrgen objects, so a compiled batch core can fill
the output directly.  ``ChunkOutput.check(inp)`` verifies shapes and dtypes on the
client; an output that fails it stops the sweep (a bug in the chunk function).

The client adds the swept input values and writes the Parquet table
(``to_table``); the chunk function never touches the output folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import ContractError

# run status codes (ChunkOutput.status holds the index)
STATUS = ("completed", "tipped", "switch_limit", "failed", "crashed")
COMPLETED, TIPPED, SWITCH_LIMIT, FAILED, CRASHED = range(5)
FINAL_POSE = ("x", "y", "phi", "speed", "phidot", "distance")


@dataclass
class ChunkInput:
    """One chunk of runs.  n = len(run).

    model           the model: a shipped name ("paper") or the absolute path of a generated folder
    structure_hash  the model's structure hash on the client; a worker whose model differs must refuse
    version         wmrgen.__version__ on the client; a worker of another version must refuse
    options         keyword arguments of wmrgen.Options (the sweep's [options]; integrator "c" by default)
    modes           the model's contact modes, in the order of time_in_mode columns and switch codes
    run             int64 (n,)          global run numbers
    p               float64 (n, n_p)    parameter vectors, in model.parameter_names order, already
                                        validated (rules and the model's parameter condition)
    x0              float64 (n, n_x)    initial states, model.state_labels order
    torque_law      "constant" | "sinusoid" | "step" | "ramp"
    torque          float64 (n, k)      the law's parameters, columns design.LAW_FIELDS[torque_law]:
                      constant (T_r, T_l); sinusoid (amplitude_r, amplitude_l, omega, phase_r, phase_l,
                      offset_r, offset_l): T_i = offset_i + amplitude_i sin(omega t + phase_i);
                      step (time, before_r, before_l, after_r, after_l);
                      ramp (t_start, t_end, start_r, start_l, end_r, end_l)  [s, N m, rad/s, rad]
    t_end           float64 (n,)        simulated time of each run [s]
    trajectory      bool (n,)           also return the samples of these runs
    """

    model: str
    structure_hash: str
    version: str
    options: dict
    modes: tuple
    run: np.ndarray
    p: np.ndarray
    x0: np.ndarray
    torque_law: str
    torque: np.ndarray
    t_end: np.ndarray
    trajectory: np.ndarray

    def __len__(self) -> int:
        return len(self.run)

    def piece(self, a: int, b: int) -> ChunkInput:
        """Rows a..b-1 (relative) as a chunk of their own."""
        return ChunkInput(self.model, self.structure_hash, self.version, self.options, self.modes,
                          self.run[a:b], self.p[a:b], self.x0[a:b], self.torque_law, self.torque[a:b],
                          self.t_end[a:b], self.trajectory[a:b])


@dataclass
class ChunkOutput:
    """Per-run summaries of a chunk.  n = len(run); S = total switches; m = trajectory samples.

    run                  int64 (n,)        = ChunkInput.run
    status               int8 (n,)         index into STATUS: completed, tipped (a wheel lost its
                                           load), switch_limit (max_switches reached), failed (the run
                                           raised; message says why), crashed (set by the client only)
    message              list of n str     "" for completed runs
    t_final              float64 (n,)      where the run ended [s]
    time_in_mode         float64 (n, M)    time spent in each of ChunkInput.modes [s]
    n_switches           int32 (n,)
    switch_offsets       int64 (n + 1,)    run i's switches are switch_times[switch_offsets[i]:switch_offsets[i+1]]
    switch_times         float64 (S,)      [s]
    switch_modes         int8 (S,)         index into modes of the mode entered at each switch
    slip_onset           float64 (n,)      first time a wheel slides [s]; NaN if none does
    peak_friction_use    float64 (n,)      max over samples and wheels of friction demand / limit
    peak_friction_use_t  float64 (n,)      when [s]
    critical_mu          float64 (n,)      for a run that rolled throughout: the smallest common friction
                                           coefficient of all wheels for which the same motion still rolls
                                           (its forces do not depend on mu); NaN otherwise
    final_pose           float64 (n, 6)    FINAL_POSE: x, y [m], phi [rad], speed along the heading
                                           [m/s], phidot [rad/s], path length [m]
    kinetic_energy       float64 (n,)      at the end [J]
    work_torque          float64 (n,)      work of the wheel torques [J]
    work_friction        float64 (n,)      work of the ground forces (<= 0) [J]
    energy_resets        float64 (n,)      kinetic energy changed by the velocity resets at switches [J]
    energy_error         float64 (n,)      (KE + PE)(end) - (KE + PE)(0) - work_torque - work_friction
                                           - energy_resets [J] (PE: the potential energy of gravity)
    trajectories         None, or flat columns of equal length m for the runs with trajectory=True:
                         "run" int64, "t" float64, one float64 column per wmrgen.results column
                         (STATE_COLUMNS, then every SAMPLE_FIELDS label), "mode" int8 (index into modes)
    Every float may be NaN for a failed run.
    """

    run: np.ndarray
    status: np.ndarray
    message: list
    t_final: np.ndarray
    time_in_mode: np.ndarray
    n_switches: np.ndarray
    switch_offsets: np.ndarray
    switch_times: np.ndarray
    switch_modes: np.ndarray
    slip_onset: np.ndarray
    peak_friction_use: np.ndarray
    peak_friction_use_t: np.ndarray
    critical_mu: np.ndarray
    final_pose: np.ndarray
    kinetic_energy: np.ndarray
    work_torque: np.ndarray
    work_friction: np.ndarray
    energy_resets: np.ndarray
    energy_error: np.ndarray
    trajectories: dict | None = None

    SCALARS = ("t_final", "slip_onset", "peak_friction_use", "peak_friction_use_t", "critical_mu", "kinetic_energy",
               "work_torque", "work_friction", "energy_resets", "energy_error")

    def check(self, inp: ChunkInput) -> None:
        """Shapes and dtypes against the input; raises ContractError naming the field."""
        n, M = len(inp), len(inp.modes)

        def need(name, arr, dtype, shape):
            a = np.asarray(arr)
            if a.dtype != np.dtype(dtype) or a.shape != shape:
                raise ContractError(f"chunk output {name}: expected {np.dtype(dtype)} {shape}, got {a.dtype} {a.shape}")

        need("run", self.run, np.int64, (n,))
        if not np.array_equal(self.run, inp.run):
            raise ContractError("chunk output run: not the input's run numbers in order")
        need("status", self.status, np.int8, (n,))
        if n and (self.status.min() < 0 or self.status.max() >= len(STATUS)):
            raise ContractError("chunk output status: a code outside STATUS")
        if not (isinstance(self.message, list) and len(self.message) == n and all(isinstance(s, str)
                                                                                   for s in self.message)):
            raise ContractError(f"chunk output message: expected a list of {n} str")
        for name in self.SCALARS:
            need(name, getattr(self, name), np.float64, (n,))
        need("time_in_mode", self.time_in_mode, np.float64, (n, M))
        need("final_pose", self.final_pose, np.float64, (n, len(FINAL_POSE)))
        need("n_switches", self.n_switches, np.int32, (n,))
        need("switch_offsets", self.switch_offsets, np.int64, (n + 1,))
        S = int(self.switch_offsets[-1]) if n else 0
        if n and (self.switch_offsets[0] != 0 or np.any(np.diff(self.switch_offsets) != self.n_switches)):
            raise ContractError("chunk output switch_offsets: not the running sum of n_switches from 0")
        need("switch_times", self.switch_times, np.float64, (S,))
        need("switch_modes", self.switch_modes, np.int8, (S,))
        if self.trajectories is not None:
            cols = self.trajectories
            if not isinstance(cols, dict) or "run" not in cols or "t" not in cols or "mode" not in cols:
                raise ContractError("chunk output trajectories: a dict of columns with run, t, mode")
            m = len(cols["run"])
            for k, v in cols.items():
                if np.asarray(v).shape != (m,):
                    raise ContractError(f"chunk output trajectories[{k!r}]: expected shape ({m},)")
            want = set(inp.run[inp.trajectory].tolist())
            if set(np.unique(cols["run"]).tolist()) - want:
                raise ContractError("chunk output trajectories: samples of runs that were not asked for")


def empty_output(inp: ChunkInput, status: int, messages: list[str]) -> ChunkOutput:
    """Rows for runs that have no results (failed or crashed): NaN numbers, no switches."""
    n, M = len(inp), len(inp.modes)
    nan = np.full(n, np.nan)
    return ChunkOutput(np.asarray(inp.run, np.int64), np.full(n, status, np.int8), list(messages), nan.copy(),
                       np.full((n, M), np.nan), np.zeros(n, np.int32), np.zeros(n + 1, np.int64), np.zeros(0),
                       np.zeros(0, np.int8), slip_onset=nan.copy(), peak_friction_use=nan.copy(),
                       peak_friction_use_t=nan.copy(), critical_mu=nan.copy(),
                       final_pose=np.full((n, len(FINAL_POSE)), np.nan), kinetic_energy=nan.copy(),
                       work_torque=nan.copy(), work_friction=nan.copy(), energy_resets=nan.copy(),
                       energy_error=nan.copy())


def concat_outputs(parts: list[ChunkOutput]) -> ChunkOutput:
    """Pieces of one chunk (in run order) as one output."""
    if len(parts) == 1:
        return parts[0]
    offsets, base = [np.zeros(1, np.int64)], 0
    for o in parts:
        offsets.append(o.switch_offsets[1:] + base)
        base += int(o.switch_offsets[-1])
    traj = [o.trajectories for o in parts if o.trajectories]
    cat = lambda name: np.concatenate([getattr(o, name) for o in parts])  # noqa: E731
    return ChunkOutput(cat("run"), cat("status"), [s for o in parts for s in o.message], cat("t_final"),
                       cat("time_in_mode"), cat("n_switches"), np.concatenate(offsets), cat("switch_times"),
                       cat("switch_modes"), cat("slip_onset"), cat("peak_friction_use"), cat("peak_friction_use_t"),
                       cat("critical_mu"), cat("final_pose"), cat("kinetic_energy"), cat("work_torque"),
                       cat("work_friction"), cat("energy_resets"), cat("energy_error"),
                       {k: np.concatenate([t[k] for t in traj]) for k in traj[0]} if traj else None)


# --------------------------------------------------------------------------------------
# The stored tables
# --------------------------------------------------------------------------------------
# result column -> (unit, description); time_<mode> columns are added per model
COLUMNS: dict[str, tuple[str, str]] = {
    "run": ("", "run number (0 .. n-1); the inputs of run k are fixed by the sweep, whatever the chunking"),
    "status": ("", "completed | tipped | switch_limit | failed | crashed"),
    "message": ("", "why a run stopped early or failed; empty when completed"),
    "t_final": ("s", "simulated time reached"),
    "n_switches": ("", "contact-mode switches"),
    "switch_times": ("s", "time of each switch"),
    "switch_modes": ("", "mode entered at each switch"),
    "slipped": ("", "a wheel slid at some time"),
    "slip_onset": ("s", "first time a wheel slides; null if none did"),
    "peak_friction_use": ("", "max over samples and wheels of friction demand / limit"),
    "peak_friction_use_t": ("s", "time of peak_friction_use"),
    "critical_mu": ("", "rolling runs only: smallest common friction coefficient for which the motion still rolls"),
    "final_x": ("m", "final x of C"), "final_y": ("m", "final y of C"), "final_phi": ("rad", "final heading"),
    "final_speed": ("m/s", "final speed along the heading"), "final_phidot": ("rad/s", "final yaw rate"),
    "distance": ("m", "path length of C"),
    "kinetic_energy": ("J", "kinetic energy at the end"),
    "work_torque": ("J", "work of the wheel torques"),
    "work_friction": ("J", "work of the ground forces (<= 0)"),
    "energy_resets": ("J", "kinetic energy changed by velocity resets at switches"),
    "energy_error": ("J", "energy-balance residual: (KE + PE)(end) - (KE + PE)(0) - work_torque - work_friction "
                          "- energy_resets, PE the potential energy of gravity"),
}


def column_name(axis: str) -> str:
    """The summary column of an axis: dots become underscores (x0.thetadot_r -> x0_thetadot_r)."""
    return axis.replace(".", "_")


def result_columns(modes) -> list[str]:
    cols = list(COLUMNS)
    i = cols.index("n_switches")
    return cols[:i] + [f"time_{m}" for m in modes] + cols[i:]


def to_table(out: ChunkOutput, inputs: dict[str, np.ndarray], modes, metadata: dict[bytes, bytes] | None = None):
    """The summary rows as a pyarrow Table: run, the swept inputs, then the results.
    NaN in a float result column becomes null."""
    import pyarrow as pa

    n = len(out.run)
    modes = list(modes)
    arrays: dict[str, Any] = {"run": pa.array(out.run, pa.int64())}
    fields_meta: dict[str, tuple[str, str]] = {}
    for axis, v in inputs.items():
        arrays[column_name(axis)] = pa.array(np.asarray(v, float), pa.float64())
        fields_meta[column_name(axis)] = ("", f"input: {axis}")
    status = np.asarray(STATUS, dtype=object)[out.status]
    arrays["status"] = pa.array(status.tolist(), pa.string())
    arrays["message"] = pa.array(out.message, pa.string())
    f8 = lambda a: pa.array(np.asarray(a, float), pa.float64(), from_pandas=True)  # noqa: E731 (NaN -> null)
    arrays["t_final"] = f8(out.t_final)
    for k, mname in enumerate(modes):
        arrays[f"time_{mname}"] = f8(out.time_in_mode[:, k])
        fields_meta[f"time_{mname}"] = ("s", f"time spent in mode {mname}")
    arrays["n_switches"] = pa.array(out.n_switches, pa.int32())
    offs = pa.array(out.switch_offsets.astype(np.int32), pa.int32())
    arrays["switch_times"] = pa.ListArray.from_arrays(offs, pa.array(out.switch_times, pa.float64()))
    names = np.asarray(modes, dtype=object)[out.switch_modes] if len(out.switch_modes) else np.zeros(0, object)
    arrays["switch_modes"] = pa.ListArray.from_arrays(offs, pa.array(names.tolist(), pa.string()))
    arrays["slipped"] = pa.array(np.isfinite(out.slip_onset), pa.bool_())
    for name in ("slip_onset", "peak_friction_use", "peak_friction_use_t", "critical_mu"):
        arrays[name] = f8(getattr(out, name))
    for k, name in enumerate(FINAL_POSE):
        arrays["distance" if name == "distance" else f"final_{name}"] = f8(out.final_pose[:, k])
    for name in ("kinetic_energy", "work_torque", "work_friction", "energy_resets", "energy_error"):
        arrays[name] = f8(getattr(out, name))
    fields = []
    for name, arr in arrays.items():
        unit, desc = COLUMNS.get(name) or fields_meta.get(name, ("", ""))
        fields.append(pa.field(name, arr.type, metadata={b"unit": unit.encode(), b"description": desc.encode()}))
    table = pa.Table.from_arrays(list(arrays.values()), schema=pa.schema(fields, metadata=metadata))
    assert table.num_rows == n
    return table


def trajectory_table(cols: dict, modes, metadata: dict[bytes, bytes] | None = None):
    """A chunk's trajectory columns as a pyarrow Table (mode codes become names)."""
    import pyarrow as pa
    arrays, fields = [], []
    for name, v in cols.items():
        if name == "mode":
            arr = pa.array(np.asarray(list(modes), dtype=object)[np.asarray(v, np.int64)].tolist(), pa.string())
        elif name == "run":
            arr = pa.array(np.asarray(v, np.int64), pa.int64())
        else:
            arr = pa.array(np.asarray(v, float), pa.float64())
        arrays.append(arr)
        fields.append(pa.field(name, arr.type))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=metadata))
