"""Whether a run's inputs are physically absurd for the model (one warning, not a refusal).

The scale comes from the model itself: the most friction the ground can give the whole
robot is F_max = mu_max W, with W the sum of the normal loads at rest (the generated
outputs: the weight, or its part normal to a slope) and mu_max the largest friction
coefficient among the parameters.  An input is absurd when the ground force a wheel would
need to roll under its peak exceeds ``MULTIPLE`` F_max: an order of magnitude beyond what
any wheel of the robot can ever transmit, so that all of it goes into spinning the wheel
(``--torques 1e8`` on the paper model: slip speeds of 1e9 m/s).  Merely slipping inputs
(the paper's Case II needs at most 1.9 times its wheel's limit at mu 0.1) stay far below.

The force a wheel needs: where the model has a mode in which every contact rolls, its
generated friction demand at rest under the peak inputs (this covers motor voltages as
well as torques); in a model with a single sliding mode (smooth, magic friction), whose
inputs are wheel torques, the torque over the smallest wheel radius.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..torques import TorqueLaw
    from .simulator import Simulator

MULTIPLE = 10.0  # how far beyond the whole robot's friction limit an input counts as absurd


def peak_inputs(law: TorqueLaw, x0: np.ndarray) -> np.ndarray:
    """An upper bound of |u_i| over the run: a time law's knots plus its sinusoid's amplitude;
    a state-feedback law at the start only."""
    prof = law.profile()
    if prof is None:
        peaks: np.ndarray = np.abs(np.asarray(law(0.0, x0), float).ravel())
        return peaks
    return np.array([max(abs(v) for v in w.values) + abs(w.amplitude) for w in prof], float)


def absurd_input(sim: Simulator, law: TorqueLaw, x0: np.ndarray, p: np.ndarray) -> str | None:
    """The warning text when the law's peak inputs are absurd for the model at p, else None."""
    model, spec = sim.model, sim.spec
    peaks = peak_inputs(law, x0)
    if not np.all(np.isfinite(peaks)) or not peaks.any():
        return None
    values = dict(zip(model.parameter_names, map(float, p)))
    mus = [values[n] for n in model.friction_parameters()]
    if not mus or max(mus) <= 0:
        return None  # no friction at all: nothing for an input to be measured against
    mu_max = max(mus)
    rest = np.zeros(len(model.state_labels))
    rolling = [m.name for m in spec.modes if spec.rows and len(m.held) == len(spec.rows)]  # every row held
    mode = rolling[0] if rolling else spec.modes[0].name
    weight = float(np.sum(model.outputs(mode, rest, np.zeros(len(peaks)), p)["normal_load"]))
    f_max = mu_max * weight
    if not (math.isfinite(f_max) and f_max > 0):
        return None
    if rolling:
        out = model.outputs(mode, rest, peaks, p)["friction"]
        demand = np.asarray(out, float).ravel()[0:-2:2]  # per wheel demand (the vehicle's pair is last)
        need, how = float(np.max(demand)), "rolling needs a ground force of"
    elif all(u == "N m" for u in model.input_units):
        radii = [float(values[i.symbol]) for i in model.info if any(f.endswith(".radius") for f in i.used_in)]
        if not radii:
            return None
        need, how = float(np.max(peaks)) / min(radii), "that is a wheel force of"
    else:
        return None
    if not (need > MULTIPLE * f_max):
        return None
    k = int(np.argmax(peaks))
    return (f"the input {model.input_labels[k]} reaches {peaks[k]:g} {model.input_units[k]}: {how} {need:.3g} N, "
            f"more than {MULTIPLE:g} times the most friction the ground can give the whole robot "
            f"(mu {mu_max:g} x its weight on the ground {weight:.4g} N = {f_max:.4g} N); the wheels only spin, "
            f"and the rigid-contact model is far outside its range")
