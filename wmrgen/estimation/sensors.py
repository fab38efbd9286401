"""Sensor models of a field robot: what the filters are given instead of the truth.

Sampled together at ``rate`` Hz (one clock, no latency):

- a wheel encoder per wheel: the wheel angle, counted in ``encoder_counts`` steps per
  revolution (the angle is quantized: LSB = 2 pi / counts; a random sub-count offset
  per wheel and run, so the quantization error is uniform in +- LSB / 2 and
  not zero at rest);
- a gyro: the yaw rate + bias + white noise; the bias starts at N(0, gyro_bias^2)
  and drifts as a random walk of gyro_bias_walk per sqrt(s);
- a two-axis accelerometer at the reference point C: the body-frame acceleration of
  C (the world acceleration of the mode's right-hand side, rotated into the body
  frame; planar motion, gravity vertical) + bias (N(0, accel_bias^2) per axis,
  random walk accel_bias_walk per sqrt(s)) + white noise;
- optionally, position fixes of C (x_c, y_c) at ``fix_rate`` Hz with white noise
  fix_noise per axis (e.g. RTK GNSS); fix_rate = 0: none.

The defaults are those of a consumer MEMS IMU on a vibrating platform (the white
noise includes vibration) and a 1024-line quadrature encoder on the wheel axle.
``baseline_measurements`` converts the same data into what the baseline SlipEKF
takes (wheel speeds from count differences, the gyro and the accelerometer as they
are: the baseline does not know about biases).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..base.errors import InputError
from ..model import Model
from ..validate import scalar


@dataclass(frozen=True)
class SensorSpec:
    rate: float = 100.0               # Hz: encoders and IMU
    encoder_counts: int = 4096        # counts per wheel revolution
    gyro_noise: float = 0.005         # rad/s, white, per sample
    gyro_bias: float = 0.01           # rad/s, initial bias (1 sigma)
    gyro_bias_walk: float = 2e-4      # rad/s per sqrt(s)
    accel_noise: float = 0.05         # m/s^2, white, per sample and axis
    accel_bias: float = 0.1           # m/s^2, initial bias (1 sigma) per axis
    accel_bias_walk: float = 2e-3     # m/s^2 per sqrt(s)
    fix_rate: float = 0.0             # Hz, position fixes (0: none)
    fix_noise: float = 0.05           # m per axis

    def checked(self) -> SensorSpec:
        scalar(self.rate, "sensors.rate", minimum=0, exclusive=True)
        if not (isinstance(self.encoder_counts, (int, np.integer)) and self.encoder_counts >= 4):
            raise InputError(f"sensors.encoder_counts must be an integer >= 4, got {self.encoder_counts!r}")
        for name in ("gyro_noise", "accel_noise", "fix_noise"):
            scalar(getattr(self, name), f"sensors.{name}", minimum=0, exclusive=True)
        for name in ("gyro_bias", "gyro_bias_walk", "accel_bias", "accel_bias_walk", "fix_rate"):
            scalar(getattr(self, name), f"sensors.{name}", minimum=0)
        if self.fix_rate > self.rate:
            raise InputError(f"sensors.fix_rate ({self.fix_rate} Hz) must not exceed sensors.rate ({self.rate} Hz)")
        return self

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def lsb(self) -> float:
        """One encoder count [rad]."""
        return 2 * math.pi / self.encoder_counts

    @property
    def has_fixes(self) -> bool:
        return self.fix_rate > 0

    def with_(self, **changes) -> SensorSpec:
        return replace(self, **changes).checked()


@dataclass
class SensorData:
    """Sensor values on the sample clock t (N,): y (N, ny) in the order of
    ``measurement_labels(model)``, fix (N, 2) with NaN where no fix arrived, u (N, nu) the
    torques at the sample times, and the true biases (N, 3: gyro, accel lon, accel lat)."""

    t: np.ndarray
    y: np.ndarray
    fix: np.ndarray
    u: np.ndarray
    bias: np.ndarray
    spec: SensorSpec

    @property
    def has_fix(self) -> np.ndarray:
        return np.isfinite(self.fix[:, 0])


def wheel_state(model: Model, kind: str, wheel: str) -> int:
    """Index of theta_<wheel> (kind "theta") or thetadot_<wheel> (kind "thetadot") in x."""
    name = f"{kind}_{wheel}"
    if name not in model.state_labels:
        raise InputError(f"model {model.name!r} has no state {name!r} (states: {', '.join(model.state_labels)})")
    return model.state_labels.index(name)


def state_index(model: Model, name: str) -> int:
    if name not in model.state_labels:
        raise InputError(f"model {model.name!r} has no state {name!r} (states: {', '.join(model.state_labels)})")
    return model.state_labels.index(name)


def measurement_labels(model: Model) -> tuple[str, ...]:
    """The labels of y: one encoder angle per wheel, the gyro, the two accelerometer axes."""
    return (*(f"encoder_{w}" for w in model.manifest["wheels"]), "gyro", "acc_lon", "acc_lat")


def body_acceleration(model: Model, x: np.ndarray, xdot: np.ndarray) -> np.ndarray:
    """Body-frame acceleration (lon, lat) of C from states and their derivatives, (N, 2)."""
    i_phi, i_x, i_y = (state_index(model, n) for n in ("phi", "xdot_c", "ydot_c"))
    c, s = np.cos(x[:, i_phi]), np.sin(x[:, i_phi])
    ax, ay = xdot[:, i_x], xdot[:, i_y]
    return np.column_stack([c * ax + s * ay, -s * ax + c * ay])


def simulate_sensors(model: Model, truth, spec: SensorSpec, rng: np.random.Generator) -> SensorData:
    """Noisy, biased, quantized sensor values of a resampled true run (``resample``)."""
    spec = spec.checked()
    t, x, xdot = truth.t, truth.x, truth.xdot
    n = len(t)
    if n < 2:
        raise InputError("truth must hold at least two samples")
    dt = np.diff(t)
    if np.any(np.abs(dt - spec.dt) > 1e-9):
        raise InputError(f"truth must be sampled on the sensor clock ({spec.dt:g} s)")
    wheels = model.manifest["wheels"]
    lsb = spec.lsb
    enc = []
    for w in wheels:
        theta = x[:, wheel_state(model, "theta", w)]
        offset = rng.uniform(-0.5, 0.5)
        enc.append(lsb * (np.round(theta / lsb + offset) - offset))
    walk = lambda s0, q: s0 * rng.normal() + np.r_[0.0, np.cumsum(q * np.sqrt(dt) * rng.normal(size=n - 1))]  # noqa: E731
    b_g = walk(spec.gyro_bias, spec.gyro_bias_walk)
    b_a = np.column_stack([walk(spec.accel_bias, spec.accel_bias_walk) for _ in range(2)])
    gyro = x[:, state_index(model, "phidot")] + b_g + spec.gyro_noise * rng.normal(size=n)
    acc = body_acceleration(model, x, xdot) + b_a + spec.accel_noise * rng.normal(size=(n, 2))
    y = np.column_stack([*enc, gyro, acc])
    fix = np.full((n, 2), np.nan)
    if spec.has_fixes:
        every = max(1, round(spec.rate / spec.fix_rate))
        k = np.arange(every, n, every)
        pos = x[k][:, [state_index(model, "x_c"), state_index(model, "y_c")]]
        fix[k] = pos + spec.fix_noise * rng.normal(size=(len(k), 2))
    return SensorData(t.copy(), y, fix, truth.u.copy(), np.column_stack([b_g, b_a]), spec)


def baseline_measurements(model: Model, data: SensorData) -> np.ndarray:
    """What the baseline SlipEKF reads (its MEASUREMENT_LABELS: thetadot_r, thetadot_l,
    phidot, a_lon, a_lat) from the same sensors: wheel speeds as count differences over
    one sample (the first sample repeats the second), gyro and accelerometer unchanged."""
    nw = len(model.manifest["wheels"])
    enc = data.y[:, :nw]
    speed = np.vstack([np.diff(enc[:2], axis=0), np.diff(enc, axis=0)]) / data.spec.dt
    return np.column_stack([speed, data.y[:, nw:]])
