"""The paper's three simulation cases (Sec. IV) as named presets.

The paper states mu and the torques of each case, and says only that "suitable
initial conditions" were used: every preset starts at rest at the origin, heading
along x, unless an initial state is given.  It gives no simulated time span: the
presets run 10 s.

A case's friction coefficient applies to a model with one friction coefficient shared by
every wheel (the paper's ``mu``; which parameter that is, the manifest's roles say).  A model
with a friction coefficient per wheel keeps its own values (they are the point of such a
model) unless ``mu`` is given, which then sets every wheel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base.errors import InputError
from .hybrid import Options, Simulator
from .model import Model
from .results import Results
from .torques import Constant, Sinusoid, TorqueLaw, as_torque_law, describe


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


#: The paper's simulation cases by name ("I", "II", "III"): friction coefficient, torque law
#: and the paper's claim of each (Sec. IV).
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


def scenario_parameters(model: Model, case: Case | None, mu: float | None = None,
                        overrides: dict[str, Any] | None = None) -> tuple[dict[str, float], list[str]]:
    """The parameter overrides of a run and the words that describe them.

    mu (or an override named mu) sets every friction coefficient; otherwise a case's
    mu applies to a model with one coefficient shared by every wheel; other overrides are
    applied as given."""
    overrides = dict(overrides or {})
    if "mu" in overrides:
        if mu is not None:
            raise InputError("mu is given twice (as mu and as the parameter override mu)")
        mu = overrides.pop("mu")
    params: dict[str, float] = {}
    words: list[str] = []
    friction = model.friction_parameters()
    # the one coefficient of every wheel (by the manifest's roles), which a case's mu sets
    shared = (friction[0] if len(friction) == 1 and model.friction_kind(friction[0]) == "mu"
              and set(model.friction_wheels(friction[0])) == set(model.manifest["wheels"]) else None)
    if mu is not None:
        params.update({n: mu for n in friction})
    elif case is not None and shared is not None:
        params[shared] = case.mu
    params.update(overrides)
    p = model.parameter_dict(model.parameters(**params))
    def source(n: str) -> str:
        if n in overrides or mu is not None:
            return "given"
        if case is not None and n == shared:
            return f"Case {case.name}"
        return f"model {model.name}"
    words.append(", ".join(f"{n} = {p[n]:g} ({source(n)})" for n in friction))
    for k in overrides:
        if k not in friction:
            words.append(f"{k} = {float(overrides[k]):g} (given)")
    return params, words


def run_case(name: str, model: Model | str = "paper", t_end: float | None = None, mu: float | None = None,
             torques=None, x0=None, options: Options | None = None, simulator: Simulator | None = None,
             **overrides) -> Results:
    """Simulate a paper case; mu, torques, x0, t_end and any parameter can be overridden.

    name: the case, "I", "II" or "III" (CASES); model: a Model or a model's name; t_end [s]:
    the end time (default: the case's, 10 s); mu: the friction coefficient (every wheel's;
    default: the case's for a model with one mu, else the model's own); torques: a torque
    law or a pair [N m] instead of the case's; x0: the initial state (default: at rest at the
    origin); options: the Options of a new Simulator; simulator: a Simulator to reuse
    (its model and options then apply); overrides: other parameters by name."""
    case = get_case(name)
    sim = simulator or Simulator(model, options)
    law = case.torques if torques is None else as_torque_law(torques)
    params, words = scenario_parameters(sim.model, case, mu, overrides)
    inputs = describe(law, sim.model.input_labels, sim.model.input_units)
    desc = (f"Case {case.name} ({case.title}) on model {sim.model.name}: " + ", ".join(words)
            + f"; {inputs}; " + ("given initial state" if x0 is not None else "from rest"))
    return sim.run(x0=None if x0 is None else np.asarray(x0, float), torques=law,
                   t_end=case.t_end if t_end is None else t_end, description=desc, p=sim.model.parameters(**params))
