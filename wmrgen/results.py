"""The record of a hybrid simulation: samples, modes, forces and switches.

Results hold the samples' times, states and modes, the work integrals and the
switches.  The forces, loads, slip velocities, friction use and powers of the samples
are computed when first asked for (``res.data[...]``, ``res.normal_load``, ...), from
the states by the generated functions, so a run costs only its integration.
Column labels come from the model's manifest (any wheel list).
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

PEAK_TIE = 1e-9  # relative: values this close to the peak are the peak (the tie rule of first_at_peak)


def first_at_peak(values) -> int:
    """The index of the first value within PEAK_TIE (relative) of the largest, NaN skipped: a
    peak held over an interval (a sliding wheel's friction use, exactly 1 up to rounding) is
    reported at its first sample on every machine, not wherever the last bit is largest."""
    v = np.asarray(values, float)
    peak = np.nanmax(v)
    return int(np.flatnonzero(v >= peak - PEAK_TIE * abs(peak))[0])


@dataclass(frozen=True)
class Switch:
    """One mode switch of a run: at time [s] from_mode ended (reason: the label of the
    crossing that ended it) and to_mode began; energy_jump: the kinetic energy change of the
    velocity reset [J] (<= 0)."""

    time: float
    from_mode: str
    to_mode: str
    reason: str  # the label of the crossing that ended from_mode
    energy_jump: float  # kinetic energy change of the velocity reset [J] (<= 0)

    def __str__(self) -> str:
        return f"t = {self.time:.9f} s: {self.from_mode} -> {self.to_mode} ({self.reason})"


class Fields(dict):
    """The per-sample fields, computed on first access by a callable (name -> array)."""

    def __init__(self, compute: Callable[[], dict[str, np.ndarray]], names: tuple[str, ...]):
        super().__init__()
        self._compute: Callable[[], dict[str, np.ndarray]] | None = compute  # None once computed
        self._names = names

    def _fill(self) -> None:
        if self._compute is not None:
            values = self._compute()
            self._compute = None
            super().update(values)

    def __getitem__(self, key: str) -> np.ndarray:
        self._fill()
        return super().__getitem__(key)

    def __contains__(self, key: object) -> bool:
        return key in self._names

    def __iter__(self):
        self._fill()
        return super().__iter__()

    def items(self):  # type: ignore[override]
        self._fill()
        return super().items()

    def keys(self):  # type: ignore[override]
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)


@dataclass
class Results:
    """Samples of a run.  Arrays have one row per sample; a switch appears as two samples
    at the same time (just before and just after the velocity reset).

    t: the sample times [s]; x: the states (one row per sample, ``state_labels``, SI units);
    mode: the mode name per sample; data: field name -> (N, k) array (forces [N], loads [N],
    slip velocities [m/s], friction use, powers [W], work [J]; computed from the states on
    first access; each field's column labels in ``labels``, and each field is an attribute
    too: ``res.normal_load``); switches: the Switch list; status: how the run ended
    ("completed", or what stopped it, explained in message; a completed run's message is empty
    or a notice, e.g. that it chattered: ChatteringWarning); parameters: the parameter
    values of the run by name; description: what was run (the torque law, the case);
    route: the route that ran it ("c", "cvodes", "scipy"); stats: counters and timings of
    the run (e.g. ``wall_time`` [s], ``build_time`` [s], the integrator's final state);
    all_roll: the model's mode in which every wheel rolls (None for a single-mode law)."""

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray  # mode name per sample
    data: Any  # field name -> (N, k) array (a Fields, computed on first access)
    switches: list = field(default_factory=list)
    status: str = "completed"  # completed | tipped | switch_limit | no_mode
    message: str = ""
    parameters: dict = field(default_factory=dict)
    description: str = ""
    labels: dict = field(default_factory=dict)  # field name -> column labels
    state_labels: tuple = ()
    route: str = ""
    stats: dict = field(default_factory=dict)
    all_roll: str | None = None  # the model's mode in which every wheel rolls (Model.all_roll)

    def __getattr__(self, name: str):
        data = self.__dict__.get("data")
        if data is not None and name in data:
            return data[name]
        raise AttributeError(name)  # the protocol of __getattr__ (hasattr, getattr's default, pickle)

    @property
    def slip_velocities(self) -> np.ndarray:
        """The contacts' slip velocities per sample [m/s] (``labels["slip_velocity"]``)."""
        return self.data["slip_velocity"]

    @property
    def constraint_forces(self) -> np.ndarray:
        """The row forces (a wheel's F_Lo, an axle's lateral force, ...) in every mode:
        constraint forces where a contact rolls, Coulomb traction where it slides."""
        return self.data["contact_force"]

    @property
    def friction_demand(self) -> np.ndarray:
        """Per wheel, then the whole vehicle: the friction force demanded, ``|F|`` [N]."""
        return self.data["friction"][:, 0::2]

    @property
    def friction_limit(self) -> np.ndarray:
        """Per wheel, then the whole vehicle: the friction limit mu N [N]."""
        return self.data["friction"][:, 1::2]

    def slipped(self) -> bool:
        """Whether any sample is in a mode other than the one in which every wheel rolls."""
        return bool(np.any(self.mode != self.all_roll))

    def time_in_mode(self) -> dict[str, float]:
        """The time spent in each mode [s], by mode name."""
        out: dict[str, float] = {}
        for k in range(len(self.t) - 1):
            out[self.mode[k]] = out.get(self.mode[k], 0.0) + float(self.t[k + 1] - self.t[k])
        return out

    def energy_balance(self) -> np.ndarray:
        """Per sample, the residual of the energy balance since the start [J]:
        (T + V)(t) - (T + V)(0) - W_torque(t) - W_ground(t) - (the resets' kinetic energy
        changes so far), with T the kinetic and V the potential energy of gravity (a slope's).
        Zero up to the integration error."""
        T = np.asarray(self.data["kinetic_energy"], float).reshape(len(self.t), -1)[:, 0]
        V = np.asarray(self.data["potential_energy"], float).reshape(len(self.t), -1)[:, 0]
        W = np.asarray(self.data["work"], float)
        resets = np.zeros(len(self.t))
        for s in self.switches:  # a switch's reset lies between its two samples: count it from the second
            after = np.nonzero(self.t >= s.time)[0]
            k = after[1] if len(after) > 1 and self.t[after[1]] == s.time else (after[0] if len(after) else None)
            if k is not None:
                resets[k:] += s.energy_jump
        return T + V - T[0] - V[0] - W[:, 0] - W[:, 1] - resets

    def columns(self) -> list[str]:
        """The CSV header: t, the state, the mode, then every field's labels (a label that
        an earlier field already used gets the field's name appended, e.g. F_LoR_contact_force)."""
        cols = ["t", *self.state_labels, "mode"]
        for name in self.data.keys():
            for label in self.labels[name]:
                cols.append(label if label not in cols else f"{label}_{name}")
        return cols

    def to_csv(self, path: str | Path) -> Path:
        """Write the samples to the CSV file at path (header: ``columns()``; SI units); returns
        the path."""
        path = Path(path)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns())
            arrays = [self.data[name] for name in self.data.keys()]
            for k in range(len(self.t)):
                row = [repr(float(self.t[k])), *(repr(float(v)) for v in self.x[k]), self.mode[k]]
                for a in arrays:
                    row += [repr(float(v)) for v in np.atleast_1d(a[k])]
                w.writerow(row)
        return path

    def final_pose(self) -> dict[str, float]:
        """Where the run ended: position of C [m], heading [rad], speed along the heading
        [m/s], yaw rate [rad/s], and the path length travelled by C [m]."""
        labels = list(self.state_labels)
        x = self.x[-1]
        i = {n: labels.index(n) for n in ("x_c", "y_c", "phi", "xdot_c", "ydot_c", "phidot")}
        v = float(np.cos(x[i["phi"]]) * x[i["xdot_c"]] + np.sin(x[i["phi"]]) * x[i["ydot_c"]])
        steps = np.hypot(np.diff(self.x[:, i["x_c"]]), np.diff(self.x[:, i["y_c"]]))
        return {"t": float(self.t[-1]), "x": float(x[i["x_c"]]), "y": float(x[i["y_c"]]), "phi": float(x[i["phi"]]),
                "speed": v, "phidot": float(x[i["phidot"]]), "distance": float(steps.sum())}

    def summary(self) -> str:
        """A few lines on the run: its status, the final pose, the time in each mode, the peak
        friction use and slip speed, the energy balance and the switches."""
        lines = [self.description] if self.description else []
        lines.append(f"{len(self.t)} samples, t = {self.t[0]:g} .. {self.t[-1]:g} s, status {self.status}"
                     + (f": {self.message}" if self.message else ""))
        f = self.final_pose()
        lines.append(f"final pose at t = {f['t']:g} s: x = {f['x']:.4g} m, y = {f['y']:.4g} m, heading "
                     f"{np.degrees(f['phi']):.4g} deg; speed {f['speed']:.4g} m/s, yaw rate {f['phidot']:.4g} rad/s; "
                     f"path length {f['distance']:.4g} m")
        lines.append("time in mode: " + ", ".join(f"{m} {v:.4g} s" for m, v in self.time_in_mode().items()))
        dem, lim = self.friction_demand[:, :-1], self.friction_limit[:, :-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.nanmax(np.where(lim > 0, dem / lim, np.nan), axis=1)
        if np.all(np.isnan(ratio)):
            lines.append("peak per-wheel friction demand / limit: no friction available (mu N = 0)")
        else:
            k = first_at_peak(ratio)
            lines.append(f"peak per-wheel friction demand / limit: {ratio[k]:.4g} at t = {self.t[k]:.4g} s")
        lines.append(f"peak |slip velocity|: {np.abs(self.slip_velocities).max():.4g} m/s")
        V, W = np.asarray(self.data["potential_energy"], float)[:, 0], np.asarray(self.data["work"], float)
        lines.append(f"energy: kinetic {float(self.data['kinetic_energy'][-1, 0]):.6g} J, potential "
                     f"{float(V[-1] - V[0]):+.6g} J since the start, work of the torques {float(W[-1, 0]):.6g} J "
                     f"and of the ground {float(W[-1, 1]):.6g} J; balance residual "
                     f"{float(self.energy_balance()[-1]):.3g} J")
        lines.append(f"{len(self.switches)} switches" + (":" if self.switches else ""))
        lines += [f"  {s}" for s in self.switches[:20]]
        if len(self.switches) > 20:
            lines.append(f"  ... and {len(self.switches) - 20} more")
        return "\n".join(lines)
