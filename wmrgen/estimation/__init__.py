"""State and friction estimation, and slip detection, from a field robot's sensors.

- ``SlipIMM`` (``imm``): the interacting-multiple-model filter on the model's generated
  mode set (one EKF per contact mode, mode probabilities with a Markov transition
  model and mixing), with sensor biases and friction bounds; ``Tuning``.
- ``SensorSpec``, ``simulate_sensors`` (``sensors``): encoders with quantization, gyro
  and accelerometer with noise, bias and bias drift, optional position fixes.
- ``SlipEKF`` (``baseline``): the hard-selection EKF kept as the baseline, with its
  sensor model ``measurement``/``MEASUREMENT_LABELS`` and ``friction_lower_bound``.
- ``scenarios``, ``evaluate``: truth scenarios (paper cases and variants, low-friction
  patches, stick-slip) and the Monte-Carlo evaluation (detection delay, false alarms,
  missed detections, friction error, NEES/NIS, coverage, ROC).
- ``cexport``: the filter step as C (double and float, no heap).
"""

from .baseline import (
                       MEASUREMENT_LABELS,
                       Sampled,
                       SlipEKF,
                       StepInfo,
                       friction_lower_bound,
                       measurement,
                       resample,
                       sensor_values,
)
from .imm import SlipIMM
from .records import IMMRun, IMMStep
from .sensors import SensorData, SensorSpec, baseline_measurements, measurement_labels, simulate_sensors
from .spec import HybridSpec
from .tuning import Tuning

__all__ = [
                       "MEASUREMENT_LABELS",
                       "HybridSpec",
                       "IMMRun",
                       "IMMStep",
                       "Sampled",
                       "SensorData",
                       "SensorSpec",
                       "SlipEKF",
                       "SlipIMM",
                       "StepInfo",
                       "Tuning",
                       "baseline_measurements",
                       "friction_lower_bound",
                       "measurement",
                       "measurement_labels",
                       "resample",
                       "sensor_values",
                       "simulate_sensors",
]
