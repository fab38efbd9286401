"""The paper's three simulation cases (Sec. IV) as named presets.

The paper states mu and the torques of each case, and says only that "suitable
initial conditions" were used: every preset starts at rest at the origin, heading
along x, unless an initial state is given.  It gives no simulated time span: the
presets run 10 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .hybrid import Options, Simulator
from .model import Model
from .results import Results
from .torques import Constant, Sinusoid, TorqueLaw, as_torque_law


@dataclass(frozen=True)
class Case:
    name: str
    title: str
    mu: float
    torques: TorqueLaw
    paper_claim: str
    t_end: float = 10.0
    figures: str = ""
    overrides: dict = field(default_factory=dict)


CASES = {
    "I": Case("I", "Equal wheel torques", 0.7, Sinusoid(4.0, 1.0),
              "moves in a straight line with no slip; slip velocities zero (Figs. 3, 4)", figures="Figs. 3-4"),
    "II": Case("II", "Equal wheel torques with reduced friction", 0.3, Sinusoid(4.0, 1.0),
               "due to low traction the robot slips; the system switches gradually from no-slip to slip "
               "(Figs. 5, 6)", figures="Figs. 5-6"),
    "III": Case("III", "Differential wheel torques", 0.7, Constant(3.0, 5.0),
                "turns right with slip and gradually switches from slip to no-slip 'with reduction of wheel "
                "torques' (Figs. 7, 8)", figures="Figs. 7-8"),
}


def get_case(name: str) -> Case:
    key = str(name).strip().upper()
    if key not in CASES:
        raise InputError(f"unknown case {name!r}; cases: {', '.join(CASES)}")
    return CASES[key]


def run_case(name: str, model: Model | str = "paper", t_end: float | None = None, mu: float | None = None,
             torques=None, x0=None, options: Options | None = None, simulator: Simulator | None = None,
             **overrides) -> Results:
    """Simulate a paper case; mu, torques, x0, t_end and any parameter can be overridden."""
    case = get_case(name)
    sim = simulator or Simulator(model, options)
    law = case.torques if torques is None else as_torque_law(torques)
    params = {"mu": case.mu if mu is None else mu, **case.overrides, **overrides}
    desc = f"Case {case.name} ({case.title}): mu = {params['mu']:g}, {law.description}"
    if x0 is not None:
        desc += ", given initial state"
    else:
        desc += ", from rest"
    return sim.run(x0=None if x0 is None else np.asarray(x0, float), torques=law,
                   t_end=case.t_end if t_end is None else t_end, description=desc, **params)
