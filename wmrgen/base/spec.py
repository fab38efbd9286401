"""What a validated model file gives: the parameters, the bodies, axles, wheels (with their
friction laws), castors, motors and drives, the ground and the assumptions, gathered in
``ModelSpec`` -- with the names derived from them (states, inputs, units) and the structure
and its hash (everything that decides the form of the derived equations, no numbers).
``reader.load_model`` builds one.  Pure Python."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .expressions import Quantity
from .friction import law as friction_law


@dataclass(frozen=True)
class Parameter:
    """One entry of the parameter vector p."""

    symbol: str
    value: float
    unit: str
    rule: str
    source: str
    meaning: str
    field: str  # where it is declared (parameters.<name>) or the structure field that created it
    used_in: tuple[str, ...] = ()  # structure fields that refer to it by name

    @property
    def wheel(self) -> str | None:  # kept for the manifest's readers
        return None

    def as_dict(self) -> dict[str, Any]:
        return {"symbol": self.symbol, "field": self.field, "wheel": None, "value": self.value, "unit": self.unit,
                "rule": self.rule, "source": self.source, "meaning": self.meaning, "used_in": list(self.used_in)}


@dataclass(frozen=True)
class Body:
    name: str
    mass: Quantity
    com: tuple[Quantity, Quantity, Quantity | None]
    yaw_inertia: Quantity


@dataclass(frozen=True)
class Axle:
    name: str
    x: Quantity


@dataclass(frozen=True)
class Friction:
    """A wheel's friction: its law (friction/), mu the static coefficient (the limit of a rolling
    contact), mu_k the kinetic one (what a sliding contact feels; None: mu_k = mu, the paper),
    and the law's own fields by key (the smooth law's eps, the magic formula's B, C, ...)."""

    law: str
    mu: Quantity
    mu_k: Quantity | None = None
    fields: tuple[tuple[str, Quantity], ...] = ()
    # the file's keys of mu and mu_k ("": a bare coefficient, friction = "mu"), for messages
    coefficient_keys: tuple[str, ...] = ("mu",)

    def shape(self, key: str) -> Quantity:
        """One of the law's own fields (friction/<law>.py)."""
        return dict(self.fields)[key]

    @property
    def single_mode(self) -> bool:
        """A law without a stick phase (smooth, magic): the wheel always slides, no slip-speed guard."""
        return friction_law(self.law).single_mode

    @property
    def kinetic(self) -> Quantity:
        return self.mu if self.mu_k is None else self.mu_k


@dataclass(frozen=True)
class Wheel:
    name: str
    axle: str
    y: Quantity
    radius: Quantity
    mass: Quantity
    spin_inertia: Quantity
    yaw_inertia: Quantity
    drive: str
    friction: Friction

    @property
    def driven(self) -> bool:
        return self.drive != "passive"


@dataclass(frozen=True)
class Motor:
    """A DC motor with a gearbox on a driven wheel (quasi-static current)."""

    name: str
    wheel: str
    torque_constant: Quantity
    back_emf_constant: Quantity
    resistance: Quantity
    gear_ratio: Quantity
    efficiency: Quantity
    rotor_inertia: Quantity
    inductance: Quantity | None = None  # None: the quasi-static current; else the current is a state


@dataclass(frozen=True)
class Drive:
    """Driven wheels sharing one input (a skid-steer side): a torque split equally, or one
    voltage feeding every wheel's motor."""

    name: str
    wheels: tuple[str, ...]


@dataclass(frozen=True)
class Castor:
    name: str
    x: Quantity
    y: Quantity
    rolling_resistance: Quantity
    resistance_speed: Quantity


@dataclass(frozen=True)
class Ground:
    gravity: Quantity
    slope: Quantity | None
    slope_direction: Quantity | None


@dataclass(frozen=True)
class Assumptions:
    castors_unloaded: bool = False
    pitch_ignored: bool = False
    lumped_height: Quantity | None = None
    no_wheel_gyroscopics: bool = False
    indeterminate_loads: str = ""


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file."""

    path: str
    name: str
    description: str
    check_against_paper: bool
    parameters: tuple[Parameter, ...]
    platform: Body
    payloads: tuple[Body, ...]
    axles: tuple[Axle, ...]
    wheels: tuple[Wheel, ...]
    castors: tuple[Castor, ...]
    ground: Ground
    assumptions: Assumptions
    motors: tuple[Motor, ...] = ()
    drives: tuple[Drive, ...] = ()
    text_sha256: str = ""

    # --- names ---------------------------------------------------------------------
    @property
    def source_name(self) -> str:
        """The model file as written into generated files: relative to the repository when
        inside it, else its bare name (never an absolute path)."""
        path = Path(self.path).resolve()
        root = Path(__file__).resolve().parents[2]  # the repository (wmrgen/base/spec.py)
        try:
            return path.relative_to(root).as_posix()
        except ValueError:
            return path.name

    @property
    def symbols(self) -> tuple[str, ...]:
        return tuple(p.symbol for p in self.parameters)

    @property
    def defaults(self) -> dict[str, float]:
        return {p.symbol: p.value for p in self.parameters}

    @property
    def bodies(self) -> tuple[Body, ...]:
        return (self.platform, *self.payloads)

    @property
    def driven(self) -> tuple[Wheel, ...]:
        return tuple(w for w in self.wheels if w.driven)

    def friction_coefficients(self) -> dict[str, dict[str, Any]]:
        """The parameters that are a wheel's friction coefficient: symbol -> {"kind": "mu" (one
        coefficient), "mu_s" or "mu_k" (static and kinetic), "wheels": [...]}, in parameter order.
        The one rule: a parameter written as a wheel's ``friction`` (or its ``mu``, ``mu_s``,
        ``mu_k`` field); the manifest's ``roles`` carry it to the runtime."""
        out: dict[str, dict[str, Any]] = {}
        for prm in self.parameters:
            for use in prm.used_in:
                m = re.fullmatch(r"wheels\[(\w+)\]\.friction(?:\.(mu|mu_s|mu_k))?", use)
                if m:
                    entry = out.setdefault(prm.symbol, {"kind": m.group(2) or "mu", "wheels": []})
                    entry["wheels"].append(m.group(1))
        return out

    @property
    def loaded_castors(self) -> tuple[Castor, ...]:
        return () if self.assumptions.castors_unloaded else self.castors

    def lateral_label(self, axle: str) -> str:
        """The lateral slip coordinate of an axle: the paper's zeta with one axle."""
        return "zeta" if len(self.axles) == 1 else f"zeta_{axle}"

    @property
    def coordinates(self) -> tuple[str, ...]:
        return ("x_c", "y_c", "phi", *(f"theta_{w.name}" for w in self.wheels),
                *(f"rho_{w.name}" for w in self.wheels), *(self.lateral_label(a.name) for a in self.axles))

    @property
    def velocities(self) -> tuple[str, ...]:
        return ("xdot_c", "ydot_c", "phidot", *(f"thetadot_{w.name}" for w in self.wheels))

    @property
    def inductive_motors(self) -> tuple[Motor, ...]:
        """The motors whose current is a state (an inductance given)."""
        return tuple(m for m in self.motors if m.inductance is not None)

    @property
    def currents(self) -> tuple[str, ...]:
        return tuple(self.current_label(m) for m in self.inductive_motors)

    @property
    def state_labels(self) -> tuple[str, ...]:
        """x = (q, v, i): the coordinates, the velocities, then the currents of the motors with
        an inductance."""
        return self.coordinates + self.velocities + self.currents

    @property
    def state_units(self) -> tuple[str, ...]:
        """The unit of each state (state_labels' order), from what it is: the reference point's
        position [m], the heading and the wheel angles [rad], the slip displacements along each
        wheel and across each axle [m], their rates per second, the motor currents [A]."""
        nw, na = len(self.wheels), len(self.axles)
        return (("m", "m", "rad") + ("rad",) * nw + ("m",) * nw + ("m",) * na
                + ("m/s", "m/s", "rad/s") + ("rad/s",) * nw + ("A",) * len(self.currents))

    @property
    def single_mode(self) -> bool:
        """Every wheel has a law without a stick phase (smooth or magic): one contact mode, slip."""
        return all(w.friction.single_mode for w in self.wheels)

    @property
    def single_mode_wheels(self) -> frozenset[str]:
        """The wheels whose law has no stick phase (smooth, magic): no slip-speed guard, no seed."""
        return frozenset(w.name for w in self.wheels if w.friction.single_mode)

    def current_label(self, motor: Motor) -> str:
        """The state of a motor's current (with an inductance): i_<motor>."""
        return f"i_{motor.name}"

    def motor(self, wheel: str) -> Motor | None:
        return next((m for m in self.motors if m.wheel == wheel), None)

    def drive_of(self, wheel: str) -> Drive | None:
        return next((d for d in self.drives if wheel in d.wheels), None)

    @property
    def inputs(self) -> tuple[tuple[str, str, tuple[str, ...]], ...]:
        """(label, unit, wheels) of every input, in the order of the driven wheels: one per
        driven wheel -- its torque T_<w> [N m] or its motor's voltage V_<w> [V] -- except that
        the wheels of a [[drives]] entry share one, T_<drive> or V_<drive>, at the place of
        its first wheel."""
        out, seen = [], set()
        for w in self.driven:
            d = self.drive_of(w.name)
            name, wheels = (d.name, d.wheels) if d is not None else (w.name, (w.name,))
            if name in seen:
                continue
            seen.add(name)
            volts = self.motor(w.name) is not None
            out.append((f"{'V' if volts else 'T'}_{name}", "V" if volts else "N m", wheels))
        return tuple(out)

    @property
    def input_labels(self) -> tuple[str, ...]:
        return tuple(label for label, _, _ in self.inputs)

    @property
    def input_units(self) -> tuple[str, ...]:
        """The unit of each input (input_labels' order): V for a motor's voltage, N m for a torque."""
        return tuple(unit for _, unit, _ in self.inputs)

    @property
    def input_kind(self) -> str:
        """What the inputs are, with their unit (for generated documentation)."""
        if not self.motors:
            return "wheel torques [N m]"
        if len(self.motors) == len(self.driven):
            return "motor voltages [V]"
        return "motor voltages V_ [V] and wheel torques T_ [N m]"

    # --- structure ---------------------------------------------------------------------
    def structure(self) -> dict[str, Any]:
        """Everything that decides the form of the derived equations (no numbers)."""
        def q(v: Quantity | None) -> str | None:
            return None if v is None else v.text

        def body(b: Body) -> dict[str, Any]:
            return {"name": b.name, "mass": q(b.mass), "com": [q(c) for c in b.com], "yaw_inertia": q(b.yaw_inertia)}
        a = self.assumptions
        out = {
            "name": self.name, "check_against_paper": self.check_against_paper,
            "parameters": list(self.symbols), "platform": body(self.platform),
            "payloads": [body(b) for b in self.payloads],
            "axles": [{"name": x.name, "x": q(x.x)} for x in self.axles],
            "wheels": [{"name": w.name, "axle": w.axle, "y": q(w.y), "radius": q(w.radius), "mass": q(w.mass),
                        "spin_inertia": q(w.spin_inertia), "yaw_inertia": q(w.yaw_inertia), "drive": w.drive,
                        "friction": _friction_structure(w.friction)} for w in self.wheels],
            "castors": [{"name": c.name, "x": q(c.x), "y": q(c.y), "rolling_resistance": q(c.rolling_resistance),
                         "resistance_speed": q(c.resistance_speed)}
                        for c in self.loaded_castors],
            "ground": {"gravity": q(self.ground.gravity), "slope": q(self.ground.slope),
                       "slope_direction": q(self.ground.slope_direction)},
            "assumptions": {"castors_unloaded": a.castors_unloaded, "pitch_ignored": a.pitch_ignored,
                            "lumped_height": q(a.lumped_height), "no_wheel_gyroscopics": a.no_wheel_gyroscopics,
                            "indeterminate_loads": a.indeterminate_loads},
        }
        if self.motors:  # (absent without motors: the other models keep their structure hash)
            out["motors"] = [{"name": m.name, "wheel": m.wheel, "torque_constant": q(m.torque_constant),
                              "back_emf_constant": q(m.back_emf_constant), "resistance": q(m.resistance),
                              "gear_ratio": q(m.gear_ratio), "efficiency": q(m.efficiency),
                              "rotor_inertia": q(m.rotor_inertia),
                              # (absent for the quasi-static current: dc_motor keeps its structure hash)
                              **({"inductance": q(m.inductance)} if m.inductance is not None else {})}
                             for m in self.motors]
        if self.drives:  # (absent without shared drives: the other models keep their structure hash)
            out["drives"] = [{"name": d.name, "wheels": list(d.wheels)} for d in self.drives]
        return out

    def structure_hash(self) -> str:
        text = json.dumps(self.structure(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _friction_structure(f: Friction) -> dict[str, Any]:
    out = {"law": f.law, "mu": f.mu.text}
    if f.mu_k is not None:  # (absent for mu_s = mu_k: the paper's models keep their structure hash)
        out["mu_k"] = f.mu_k.text
    for key, q in f.fields:  # the law's own fields (eps; the magic formula's B, C, ...) are structure too
        out[key] = q.text
    return out
