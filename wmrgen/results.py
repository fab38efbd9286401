"""The record of a hybrid simulation: samples, modes, forces and switches."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

STATE_COLUMNS = ("x", "y", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta",
                 "xdot", "ydot", "phidot", "thetadot_r", "thetadot_l")

# Per-sample quantities kept besides the state (name -> column labels).
SAMPLE_FIELDS = {
    "u": ("T_r", "T_l"),
    "slip_velocity": ("delta_r_dot", "delta_l_dot", "zeta_dot"),
    "normal_load": ("N_r", "N_l"),
    "traction": ("F_LoR", "F_LaR", "F_LoL", "F_LaL"),
    "contact_force": ("F_LoR_total", "F_LoL_total", "F_La_total"),
    "friction": ("demand_r", "limit_r", "demand_l", "limit_l", "demand_vehicle", "limit_vehicle"),
    "power": ("P_torque", "P_friction"),
    "work": ("W_torque", "W_friction"),
    "kinetic_energy": ("kinetic_energy",),
}


@dataclass(frozen=True)
class Switch:
    time: float
    from_mode: str
    to_mode: str
    reason: str
    energy_jump: float  # kinetic energy change of the velocity reset [J] (<= 0 for a projection)

    def __str__(self):
        return f"t = {self.time:.9f} s: {self.from_mode} -> {self.to_mode} ({self.reason})"


@dataclass
class Results:
    """Samples of a run.  Arrays have one row per sample; a switch appears as two
    samples at the same time (just before and just after the velocity reset)."""

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray  # mode name per sample
    data: dict  # SAMPLE_FIELDS name -> (N, k) array
    switches: list = field(default_factory=list)
    status: str = "completed"  # completed | tipped | switch_limit
    message: str = ""
    parameters: dict = field(default_factory=dict)
    description: str = ""

    def __getattr__(self, name):
        data = self.__dict__.get("data", {})
        if name in data:
            return data[name]
        raise AttributeError(name)

    @property
    def slip_velocities(self) -> np.ndarray:
        return self.data["slip_velocity"]

    @property
    def constraint_forces(self) -> np.ndarray:
        """Ground forces (F_LoR, F_LoL, F_La) in every mode: constraint forces where a
        contact rolls, Coulomb traction where it slides."""
        return self.data["contact_force"]

    @property
    def friction_demand(self) -> np.ndarray:
        f = self.data["friction"]
        return f[:, [0, 2, 4]]

    @property
    def friction_limit(self) -> np.ndarray:
        f = self.data["friction"]
        return f[:, [1, 3, 5]]

    def slipped(self) -> bool:
        return bool(np.any(self.mode != "noslip"))

    def time_in_mode(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for k in range(len(self.t) - 1):
            out[self.mode[k]] = out.get(self.mode[k], 0.0) + float(self.t[k + 1] - self.t[k])
        return out

    def columns(self) -> list[str]:
        cols = ["t", *STATE_COLUMNS, "mode"]
        for name, labels in SAMPLE_FIELDS.items():
            cols += list(labels)
        return cols

    def to_csv(self, path: str | Path) -> Path:
        path = Path(path)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns())
            for k in range(len(self.t)):
                row = [repr(float(self.t[k])), *(repr(float(v)) for v in self.x[k]), self.mode[k]]
                for name in SAMPLE_FIELDS:
                    row += [repr(float(v)) for v in self.data[name][k]]
                w.writerow(row)
        return path

    def final_pose(self) -> dict[str, float]:
        """Where the run ended: position of C [m], heading [rad], speed along the heading
        [m/s], yaw rate [rad/s], and the path length travelled by C [m]."""
        x = self.x[-1]
        v = float(np.cos(x[2]) * x[8] + np.sin(x[2]) * x[9])
        steps = np.hypot(np.diff(self.x[:, 0]), np.diff(self.x[:, 1]))
        return {"t": float(self.t[-1]), "x": float(x[0]), "y": float(x[1]), "phi": float(x[2]), "speed": v,
                "phidot": float(x[10]), "distance": float(steps.sum())}

    def summary(self) -> str:
        lines = [self.description] if self.description else []
        lines.append(f"{len(self.t)} samples, t = {self.t[0]:g} .. {self.t[-1]:g} s, status {self.status}"
                     + (f": {self.message}" if self.message else ""))
        f = self.final_pose()
        lines.append(f"final pose at t = {f['t']:g} s: x = {f['x']:.4g} m, y = {f['y']:.4g} m, heading "
                     f"{np.degrees(f['phi']):.4g} deg; speed {f['speed']:.4g} m/s, yaw rate {f['phidot']:.4g} rad/s; "
                     f"path length {f['distance']:.4g} m")
        lines.append("time in mode: " + ", ".join(f"{m} {v:.4g} s" for m, v in self.time_in_mode().items()))
        dem, lim = self.friction_demand, self.friction_limit
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.nanmax(np.where(lim[:, :2] > 0, dem[:, :2] / lim[:, :2], np.nan), axis=1)
        if np.all(np.isnan(ratio)):
            lines.append("peak per-wheel friction demand / limit: no friction available (mu N = 0)")
        else:
            k = int(np.nanargmax(ratio))
            lines.append(f"peak per-wheel friction demand / limit: {ratio[k]:.4g} at t = {self.t[k]:.4g} s")
        lines.append(f"peak |slip velocity|: {np.abs(self.slip_velocities).max():.4g} m/s")
        lines.append(f"{len(self.switches)} switches" + (":" if self.switches else ""))
        lines += [f"  {s}" for s in self.switches[:20]]
        if len(self.switches) > 20:
            lines.append(f"  ... and {len(self.switches) - 20} more")
        return "\n".join(lines)
