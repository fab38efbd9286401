"""The contact modes of a model: every wheel rolls or slides.

Generic over the model's list of wheels: 2^n modes for n wheels.  A rolling wheel holds
its longitudinal contact row at zero slip and, with it, the lateral row of its axle (all
wheels on a rigid axle share the lateral slip).  A sliding wheel on an axle whose
lateral row is held slides longitudinally only; when every wheel of an axle slides,
they slide in two dimensions.  Castors never hold a row: they roll with a rolling
resistance.

Names: ``noslip`` (all roll), ``slip`` (all slide, the paper's eq. 18), and
``slip_<w1>_<w2>...`` naming the wheels that slide (the paper's robot: ``slip_r``,
``slip_l``).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

from wmrgen.base.friction import law as friction_law
from wmrgen.base.spec import ModelSpec

PAPER_DOC = {
    "slip": "both contacts slide: Coulomb traction at each wheel (paper, Sec. II-D)",
    "noslip": "both wheels roll without slipping (paper, Sec. II-E, eqs. 31-33)",
    "slip_r": "right wheel slides longitudinally, left wheel rolls and holds the lateral force "
              "(not in the paper: a single wheel spinning or skidding)",
    "slip_l": "left wheel slides longitudinally, right wheel rolls and holds the lateral force "
              "(not in the paper: a single wheel spinning or skidding)",
}


@dataclass(frozen=True)
class Mode:
    name: str
    rolling: tuple[str, ...]  # wheels that roll
    sliding: tuple[str, ...]  # wheels that slide
    held_axles: tuple[str, ...]  # axles whose lateral row is held (some wheel on it rolls)
    doc: str

    def slides_laterally(self, wheel_axle: str) -> bool:
        """Whether a sliding wheel on this axle slides in two dimensions."""
        return wheel_axle not in self.held_axles


def wheel_rows(spec: ModelSpec) -> list[str]:
    """The contact rows a mode can hold, in order: lon_<wheel>..., lat_<axle>...
    (the rows of velocity_reset's selection)."""
    return [f"lon_{w.name}" for w in spec.wheels] + [f"lat_{a.name}" for a in spec.axles]


def held_rows(spec: ModelSpec, mode: Mode) -> list[int]:
    rows = wheel_rows(spec)
    return [rows.index(f"lon_{w}") for w in mode.rolling] + [rows.index(f"lat_{a}") for a in mode.held_axles]


def mode_name(spec: ModelSpec, sliding: tuple[str, ...]) -> str:
    if not sliding:
        return "noslip"
    if len(sliding) == len(spec.wheels):
        return "slip"
    return "slip_" + "_".join(sliding)


def contact_modes(spec: ModelSpec) -> list[Mode]:
    """Every mode, in the order: slip, noslip, then the mixed modes by the number of
    sliding wheels and the wheel order (the paper's robot: slip, noslip, slip_r, slip_l).
    With a law without a stick phase at every wheel (smooth, magic): slip only."""
    names = [w.name for w in spec.wheels]
    if spec.single_mode:  # a law without a stick phase (every wheel has it): one mode, every wheel sliding
        return [Mode("slip", (), tuple(names), (), friction_law(spec.wheels[0].friction.law).mode_doc)]
    subsets = [tuple(names)] + [()] + [c for k in range(1, len(names)) for c in combinations(names, k)]
    out = []
    for sliding in subsets:
        rolling = tuple(n for n in names if n not in sliding)
        held = tuple(a.name for a in spec.axles if any(w.axle == a.name and w.name in rolling for w in spec.wheels))
        name = mode_name(spec, sliding)
        doc = PAPER_DOC.get(name) if len(names) == 2 and names == ["r", "l"] else None
        if doc is None:
            doc = ("every wheel rolls" if not sliding else "every wheel slides (Coulomb traction)"
                   if not rolling else f"wheels {', '.join(sliding)} slide, {', '.join(rolling)} roll")
        out.append(Mode(name, rolling, sliding, held, doc))
    return out
