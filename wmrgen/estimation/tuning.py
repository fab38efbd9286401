"""The IMM filter's tuning (noise levels, rates, prior): one frozen dataclass, checked."""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..validate import scalar


@dataclass(frozen=True)
class Tuning:
    """What the filter assumes beyond the sensors' data sheet (process noise per second,
    switching rates).  Sensor noise variances follow from the SensorSpec; r_scale
    inflates them (quantization is not white at low speed, vibration not Gaussian)."""

    q_position: float = 1e-8        # m^2/s, rad^2/s: x_c, y_c, phi, wheel angles
    q_velocity: float = 4e-3        # (m/s)^2/s: xdot_c, ydot_c (unmodelled forces, parameter mismatch)
    q_yaw_rate: float = 4e-3        # (rad/s)^2/s
    q_wheel_rate: float = 0.4       # (rad/s)^2/s: wheel speeds (unmodelled torques, inertia mismatch)
    q_friction: float = 1e-3        # 1/s: random walk of mu (it changes along the path)
    q_other: float = 1e-10          # relative^2/s: other estimated parameters (e.g. radii), nearly constant
    rate_on: float = 0.5            # 1/s: a rolling wheel starts to slide (prior rate)
    rate_off: float = 2.0           # 1/s: a sliding wheel sticks (prior rate)
    v_seed: float = 1e-3            # m/s: seed slip of a hypothesis whose sliding wheels are at rest
    r_scale: float = 1.0            # factor on the sensor noise variances
    encoder_floor: float = 0.0      # rad^2 added to the encoder variance (LSB^2/12 from the spec)
    threshold: float = 0.97         # slip alarm when P(a wheel slides) exceeds this (chosen on the ROC)
    rate_jump: float = 0.05         # 1/s: the friction jumps to a fresh draw from its prior (new ground)
    friction_length: float = 2.0    # m: what is known of the friction fades towards the prior over this distance
    accel_model_error: float = 0.05  # relative error of the accelerations the model predicts (parameter mismatch)

    def checked(self) -> Tuning:
        for name in ("q_position", "q_velocity", "q_yaw_rate", "q_wheel_rate", "q_friction", "q_other",
                     "rate_on", "rate_off", "v_seed", "r_scale", "rate_jump", "friction_length"):
            scalar(getattr(self, name), f"tuning.{name}", minimum=0, exclusive=True)
        scalar(self.encoder_floor, "tuning.encoder_floor", minimum=0)
        scalar(self.accel_model_error, "tuning.accel_model_error", minimum=0)
        scalar(self.threshold, "tuning.threshold", minimum=0, exclusive=True, maximum=1)
        return self


def with_tuning(tuning: Tuning, **changes) -> Tuning:
    return replace(tuning, **changes).checked()
