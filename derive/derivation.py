"""From a validated model file to every derived program: the first-principles
mechanics, the contact modes with their explicit and implicit dynamics, the resets,
and (for the paper's robot) the check against the paper."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from wmrgen.base.errors import ModelFileError
from wmrgen.base.spec import ModelSpec

from .contacts.conditions import parameter_check_program
from .contacts.dynamics import crossing_post_program, implicit_program, mode_program
from .contacts.kernels import kernel_programs
from .contacts.modes import Mode, contact_modes
from .contacts.resets import energy_program, kinematics_program, potential_energy_program, velocity_reset_program
from .mechanics import Mechanics, derive_mechanics
from .model.symbols import Symbols
from .program import Program

if TYPE_CHECKING:
    from .check.compare import CheckResult

PAPER_PARAMETERS = ("m_p", "I_p", "Delta", "m_w", "I_w", "I_m", "r", "mu", "b", "d", "h", "g")


@dataclass
class Derivation:
    spec: ModelSpec
    S: Symbols
    mech: Mechanics
    modes: list[Mode]
    # <mode>, slip_smooth, energy, kinematics, velocity_reset, parameter_check, kernel, kernel_constants
    programs: dict[str, Program]
    implicit: dict[str, Program]
    # <mode>: its guards, their scales and the ground forces from a given N and Lambda (crossing_post_program)
    post: dict[str, Program]
    descriptors: dict[str, Program]
    check: CheckResult | None  # for the paper's robot
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def mode_names(self) -> list[str]:
        return [m.name for m in self.modes]

    @property
    def all_slide(self) -> Mode:
        return next(m for m in self.modes if not m.rolling)


def _paper_structure(spec: ModelSpec) -> None:
    """check_against_paper needs the paper's robot: its parameters, two wheels r and l on one
    axle, and the paper's assumptions."""
    a = spec.assumptions
    ok = (spec.symbols == PAPER_PARAMETERS and [w.name for w in spec.wheels] == ["r", "l"] and len(spec.axles) == 1
          and not spec.payloads and not spec.loaded_castors and spec.ground.slope is None and a.pitch_ignored
          and a.lumped_height is not None and a.lumped_height.text == "h" and a.no_wheel_gyroscopics)
    if not ok:
        raise ModelFileError(spec.path, "model.check_against_paper",
                             "the paper's equations can be checked only for the paper's structure (its parameters "
                             f"{', '.join(PAPER_PARAMETERS)}, wheels r and l on one axle, no payload or loaded castor, "
                             "level ground and the paper's assumptions)")


def derive_model(spec: ModelSpec, with_check: bool = True) -> Derivation:
    t = {}
    t0 = time.perf_counter()
    if spec.check_against_paper:
        _paper_structure(spec)
    S = Symbols(spec)
    mech = derive_mechanics(S)
    t["mechanics"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    modes = contact_modes(spec)
    programs = {m.name: mode_program(mech, m) for m in modes}
    slide = next(m for m in modes if not m.rolling)
    programs["slip_smooth"] = mode_program(mech, slide, traction="smooth")
    programs["energy"] = energy_program(mech)
    programs["potential_energy"] = potential_energy_program(mech)
    programs["kinematics"] = kinematics_program(mech)
    programs["velocity_reset"] = velocity_reset_program(mech)
    programs["parameter_check"] = parameter_check_program(mech)
    programs["kernel"], programs["kernel_constants"] = kernel_programs(mech)
    implicit = {m.name: implicit_program(mech, m) for m in modes}
    implicit["slip_smooth"] = implicit_program(mech, slide, traction="smooth")
    post = {m.name: crossing_post_program(mech, m) for m in modes}
    t["modes"] = time.perf_counter() - t0
    descriptors: dict[str, Program] = {}
    check = None
    if with_check and spec.check_against_paper:
        from .check.compare import run_check
        from .check.descriptor import derived_descriptor_program, paper_descriptor_program
        from .check.paper import transcribe
        t0 = time.perf_counter()
        descriptors = {m: derived_descriptor_program(mech, programs["slip"], m) for m in ("slip", "noslip")}
        paper = transcribe(S)
        check = run_check(mech, mech.bf, paper, programs["slip"], spec.defaults)
        for m in ("slip", "noslip"):
            descriptors[f"paper_{m}"] = paper_descriptor_program(mech, paper, m)
        t["paper_check"] = time.perf_counter() - t0
    return Derivation(spec, S, mech, modes, programs, implicit, post, descriptors, check, t)
