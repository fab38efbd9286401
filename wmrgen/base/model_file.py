"""The model file: a robot's structure and its default numbers (TOML), read and checked.

Pure Python (no SymPy): the derivation (``derive/``) builds its symbols from what this
module returns, the runtime uses it to notice an edited model file, and
``reference_markdown()`` writes the model-file reference from the same schema, so
the documentation cannot drift from the parser.

A model file says *structure* -- bodies, axles, wheels, castors, the ground, which of
the paper's simplifications apply -- and *numbers*.  Every number stays a symbol of
the parameter vector p: the table ``[parameters]`` names them (in the order of p), a
structure field refers to one by name or by a small expression (``"-d"``,
``"0.5 * b"``), and a plain number in a structure field becomes a parameter of its
own, named ``<object>_<field>`` (e.g. ``front_x``); a number written as a string
(``"0"``) is a constant of the structure instead.  Changing a number never needs a
regeneration; changing the structure does.

Every error names the file, the table and the field, before any derivation starts.
"""

from __future__ import annotations

import ast
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ModelFileError

# ---------------------------------------------------------------------------------------
# Expressions: a number, a parameter name, or arithmetic on them
# ---------------------------------------------------------------------------------------
Tree = tuple[Any, ...]  # ("num", v) | ("par", name) | ("neg", t) | (op, a, b) for op in + - * / ** | ("sqrt", t)
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_FUNCS = ("sqrt",)


@dataclass(frozen=True)
class Quantity:
    """A structure field's value: an expression in the parameters (as written, and parsed)."""

    text: str
    tree: Tree

    def names(self) -> set[str]:
        return _names(self.tree)

    def value(self, params: dict[str, float]) -> float:
        return _evaluate(self.tree, params)

    @property
    def parameter(self) -> str | None:
        """The parameter's name if the quantity is exactly one parameter."""
        return self.tree[1] if self.tree[0] == "par" else None


def _names(t: Tree) -> set[str]:
    if t[0] == "par":
        return {t[1]}
    if t[0] == "num":
        return set()
    return set().union(*(_names(a) for a in t[1:] if isinstance(a, tuple)))


def _evaluate(t: Tree, p: dict[str, float]) -> float:
    kind = t[0]
    if kind == "num":
        return float(t[1])
    if kind == "par":
        return float(p[t[1]])
    if kind == "neg":
        return -_evaluate(t[1], p)
    if kind == "sqrt":
        return math.sqrt(_evaluate(t[1], p))
    a, b = _evaluate(t[1], p), _evaluate(t[2], p)
    out: float = {"+": a + b, "-": a - b, "*": a * b, "/": a / b if b != 0 else math.inf, "**": a ** b}[kind]
    return out  # (a ** b is complex for a < 0 and a fractional b: not converted here)


def parse_expression(text: str, where: str, path: Path) -> Tree:
    """A tree for an expression in parameter names, numbers, + - * / **, sqrt() and parentheses."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise ModelFileError(path, where, f"{text!r} is not an expression (parameter names, numbers, "
                                          f"+ - * / ** and sqrt())") from None

    def walk(n: ast.AST) -> Tree:
        if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) and not isinstance(n.value, bool):
            return ("num", float(n.value))
        if isinstance(n, ast.Name):
            return ("par", n.id)
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            inner = walk(n.operand)
            return ("neg", inner) if isinstance(n.op, ast.USub) else inner
        if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
            return (_BINOPS[type(n.op)], walk(n.left), walk(n.right))
        if (isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in _FUNCS and len(n.args) == 1
                and not n.keywords):
            return (n.func.id, walk(n.args[0]))
        raise ModelFileError(path, where, f"{text!r}: {ast.unparse(n)!r} is not allowed in an expression "
                                          f"(parameter names, numbers, + - * / ** and sqrt())")
    return walk(node)


# ---------------------------------------------------------------------------------------
# The schema: every table and field, as data (the parser and the reference both read it)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldSpec:
    key: str
    kind: str  # "quantity", "vector2", "vector3", "name", "names", "text", "bool", "choice", "friction"
    unit: str = ""
    rule: str = "finite"  # for quantities: "positive", "nonnegative", "finite"
    default: Any = None  # REQUIRED, or the value when absent (None: absent means "none")
    meaning: str = ""
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class TableSpec:
    name: str
    array: bool  # [[name]] (a list of objects) or [name]
    fields: tuple[FieldSpec, ...]
    meaning: str
    required: bool = True

    def field(self, key: str) -> FieldSpec:
        return next(f for f in self.fields if f.key == key)


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()  # a field's default when it must be given
SCHEMA: tuple[TableSpec, ...] = (
    TableSpec("model", False, (
        FieldSpec("name", "name", default=REQUIRED,
                  meaning="the model's name: a lower-case identifier; it names the generated folder and the C "
                          "prefix wmrgen_<name>"),
        FieldSpec("description", "text", default=REQUIRED, meaning="one line shown in listings and generated headers"),
        FieldSpec("check_against_paper", "bool", default=False,
                  meaning="compare the derivation entry by entry with the paper's printed equations (needs the "
                          "paper's structure and parameter names)"),
    ), "what the model is called"),
    TableSpec("parameters", False, (), "the named parameters, in the order of the parameter vector p: "
              "`name = number` or `name = { value = ..., unit = \"...\", meaning = \"...\", source = \"...\", "
              "rule = \"positive\" | \"nonnegative\" | \"finite\" }`.  The rule defaults to the strictest rule of "
              "the fields that use the parameter by name.", required=False),
    TableSpec("assumptions", False, (
        FieldSpec("castors_unloaded", "bool", default=False,
                  meaning="the paper's eq. (26): castors carry no load (and so no rolling resistance); they take "
                          "no part in the model"),
        FieldSpec("pitch_ignored", "bool", default=False,
                  meaning="the paper: no pitch-moment balance; the normal loads follow from the vertical force and "
                          "the roll moment only"),
        FieldSpec("lumped_height", "quantity", "m", "nonnegative", default=False,
                  meaning="the paper: the inertial (d'Alembert) forces of the whole robot act at this height (the "
                          "mass-centre height h); otherwise every body's force acts at its own height"),
        FieldSpec("no_wheel_gyroscopics", "bool", default=False,
                  meaning="the paper: leave the gyroscopic moment of the spinning wheels, -I_w thetadot phidot per "
                          "wheel, out of the roll balance"),
        FieldSpec("indeterminate_loads", "choice", default="", choices=("", "equal_stiffness"),
                  meaning="how to share the loads when more contacts carry load than there are balance equations: "
                          "equal_stiffness (a rigid body on equal springs: the least-squares loads)"),
    ), "which simplifications apply; absent keys mean the full physics", required=False),
    TableSpec("ground", False, (
        FieldSpec("gravity", "quantity", "m/s^2", "positive", REQUIRED, "gravitational acceleration"),
        FieldSpec("slope", "quantity", "rad", "finite", default=None,
                  meaning="inclination of the ground plane; given (even 0), the model is on an inclined plane"),
        FieldSpec("slope_direction", "quantity", "rad", "finite", default=None,
                  meaning="direction of steepest descent in the plane, from the plane's x axis (with slope only; "
                          "default 0)"),
    ), "the ground the robot moves on: level unless a slope is given"),
    TableSpec("platform", False, (
        FieldSpec("mass", "quantity", "kg", "positive", REQUIRED, "mass of the platform (without the wheels)"),
        FieldSpec("com", "vector3", "m", "finite", REQUIRED,
                  "its mass centre [x, y, z] in the body frame: x forward of the reference point C, y to the left, "
                  "z above the ground (z may be left out with lumped_height)"),
        FieldSpec("yaw_inertia", "quantity", "kg m^2", "positive", REQUIRED,
                  "inertia about the vertical axis through its own mass centre"),
    ), "the main body; its frame (x forward, y left, z up, origin C on the ground) is the body frame"),
    TableSpec("payloads", True, (
        FieldSpec("name", "name", default=REQUIRED, meaning="an identifier"),
        FieldSpec("mass", "quantity", "kg", "positive", REQUIRED, "mass of the payload"),
        FieldSpec("com", "vector3", "m", "finite", REQUIRED, "its mass centre [x, y, z] in the body frame"),
        FieldSpec("yaw_inertia", "quantity", "kg m^2", "nonnegative", 0.0,
                  "inertia about the vertical axis through its mass centre"),
    ), "rigid bodies fixed to the platform", required=False),
    TableSpec("axles", True, (
        FieldSpec("name", "name", default=REQUIRED,
                  meaning="an identifier; with more than one axle the lateral slip states are zeta_<name>"),
        FieldSpec("x", "quantity", "m", "finite", REQUIRED, "position along the body x axis"),
    ), "rigid axles: the wheels on one axle share one lateral slip velocity (the paper's zeta)"),
    TableSpec("wheels", True, (
        FieldSpec("name", "name", default=REQUIRED, meaning="an identifier: names the states theta_<name>, rho_<name>, "
                                          "thetadot_<name> and the input T_<name>"),
        FieldSpec("axle", "name", default=REQUIRED, meaning="the axle the wheel turns on"),
        FieldSpec("y", "quantity", "m", "finite", REQUIRED, "position of its contact point along the body y axis"),
        FieldSpec("radius", "quantity", "m", "positive", REQUIRED, "wheel radius (the centre is this high)"),
        FieldSpec("mass", "quantity", "kg", "positive", REQUIRED, "mass of the wheel with its motor and gearbox "
                                                                    "rotor"),
        FieldSpec("spin_inertia", "quantity", "kg m^2", "positive", REQUIRED, "inertia about the axle"),
        FieldSpec("yaw_inertia", "quantity", "kg m^2", "positive", REQUIRED, "inertia about a vertical diameter"),
        FieldSpec("drive", "choice", default="torque", choices=("torque", "passive"),
                  meaning="torque: a motor torque T_<name> acts between the wheel and the platform (an input); "
                          "passive: it turns freely"),
        FieldSpec("friction", "friction", "1", "nonnegative", REQUIRED,
                  "the wheel-ground friction law: a Coulomb coefficient mu (a number or a parameter; static = "
                  "kinetic), or { law = \"coulomb\", mu = ... }, or { law = \"coulomb\", mu_s = ..., mu_k = ... } "
                  "with a static coefficient mu_s (a rolling contact starts to slide when its friction demand "
                  "exceeds mu_s N; a sliding wheel sticks again only if rolling needs at most mu_s N) and a kinetic "
                  "one mu_k <= mu_s (a sliding contact feels mu_k N; default mu_s); or { law = \"smooth\", "
                  "mu = ..., eps = ... }: regularized Coulomb F = -mu N w / sqrt(|w|^2 + eps^2) with eps > 0 a "
                  "speed [m/s] -- no stick phase, a single-mode model for optimal control (every wheel or none); "
                  "or { law = \"magic\", mu = ..., B = ..., C = ..., E = ..., v_low = ... } with an optional "
                  "B_lat (default B): a Pacejka-style magic-formula tyre, combined slip s = (B kappa, B_lat tan "
                  "alpha), lam = |s|, |F| = mu N sin(C atan(lam - E (lam - atan lam))) along s (peak mu N); the "
                  "practical slips kappa = -w_lon / V_ref, tan alpha = -w_lat / V_ref with the reference speed "
                  "V_ref = sqrt(V_x^2 + v_low^2) (V_x the wheel centre's forward speed; below about v_low [m/s] "
                  "the law is a linear damper, so the robot at rest is well defined); needs B > 0, B_lat > 0, "
                  "1 < C < 2, E < 1, v_low > 0 -- like the smooth law a single-mode model (every wheel or none)"),
    ), "the wheels: each rolls or slides on the ground (Coulomb friction), driven or passive"),
    TableSpec("castors", True, (
        FieldSpec("name", "name", default=REQUIRED, meaning="an identifier"),
        FieldSpec("x", "quantity", "m", "finite", REQUIRED, "contact point along the body x axis"),
        FieldSpec("y", "quantity", "m", "finite", 0.0, "contact point along the body y axis"),
        FieldSpec("rolling_resistance", "quantity", "1", "nonnegative", 0.0,
                  "rolling-resistance coefficient: a force c N opposing the castor's velocity (the swivel is "
                  "frictionless and the castor massless)"),
        FieldSpec("resistance_speed", "quantity", "m/s", "positive", 0.001,
                  "below about this speed the rolling resistance fades out: F = -c N v / sqrt(|v|^2 + v_r^2) "
                  "(a regularized law: the castor has no stick phase, and a robot at rest stays well defined)"),
    ), "passive castors: they carry load (unless castors_unloaded) and roll with a rolling resistance",
        required=False),
    TableSpec("motors", True, (
        FieldSpec("name", "name", default=REQUIRED, meaning="an identifier"),
        FieldSpec("wheel", "name", default=REQUIRED,
                  meaning="the driven wheel it turns (drive = \"torque\"); the wheel's input T_<wheel> becomes the "
                          "motor voltage V_<wheel>"),
        FieldSpec("torque_constant", "quantity", "N m/A", "positive", REQUIRED, "k_t: motor torque per ampere"),
        FieldSpec("back_emf_constant", "quantity", "V s/rad", "positive", REQUIRED,
                  "k_e: back-EMF per rotor speed (equal to k_t in SI units for an ideal machine)"),
        FieldSpec("resistance", "quantity", "Ohm", "positive", REQUIRED, "R: winding resistance"),
        FieldSpec("inductance", "quantity", "H", "positive", None,
                  "L: winding inductance; absent (or 0): the quasi-static current i = (V - k_e n thetadot) / R; "
                  "given (> 0): the current i_<motor> is a state, L di/dt = V - R i - k_e n thetadot"),
        FieldSpec("gear_ratio", "quantity", "1", "positive", REQUIRED,
                  "n: rotor speed / wheel speed (relative to the platform)"),
        FieldSpec("efficiency", "quantity", "1", "positive", 1.0,
                  "eta (0 < eta <= 1): the gearbox passes eta n k_t i to the wheel, a constant factor in every "
                  "quadrant (so when the wheel drives the motor, the model's gearbox loss (1 - eta) n k_t i "
                  "thetadot is negative: the factor is a driving-mode efficiency, not a loss model for "
                  "regeneration)"),
        FieldSpec("rotor_inertia", "quantity", "kg m^2", "nonnegative", 0.0,
                  "J_r: rotor inertia about its axis (parallel to the axle, turning with the wheel at n thetadot): "
                  "n^2 J_r adds to the wheel's spin inertia, n J_r thetadot to its angular momentum"),
    ), "DC motors with a gearbox, one per driven wheel: voltage V in, torque eta n k_t (V - k_e n thetadot) / R "
       "on the wheel (and its reaction on the platform)", required=False),
    TableSpec("drives", True, (
        FieldSpec("name", "name", default=REQUIRED,
                  meaning="an identifier; the drive's input is T_<name> (or V_<name> when its wheels have motors)"),
        FieldSpec("wheels", "names", default=REQUIRED,
                  meaning="the driven wheels that share the input (e.g. one side of a skid-steer robot): a torque "
                          "T_<name> is the side's total, shared equally (T / n on each of its n wheels); with a "
                          "motor on every wheel of the drive, one voltage V_<name> feeds them all (motors in "
                          "parallel); the wheels keep their own spin (no chain couples them)"),
    ), "shared drives: wheels that take one input between them (without this table every driven wheel has its "
       "own input).  The inputs follow the driven wheels' order in the file, a shared drive at the place of its "
       "first wheel; the simulator's torque laws give (right, left) pairs, so list a right-side wheel first (as "
       "models/skid_steer.toml does)", required=False),
)
TABLES = {t.name: t for t in SCHEMA}
PARAMETER_KEYS = ("value", "unit", "meaning", "source", "rule")
RULES = ("positive", "nonnegative", "finite")
FRICTION_LAWS = ("coulomb", "smooth", "magic")
SINGLE_MODE_LAWS = ("smooth", "magic")  # no stick phase: every wheel always slides, one contact mode
# the magic law's shape fields (law = "magic"; derive/friction/magic.py); their bounds are
# conditions.MAGIC_CONDITIONS, checked at the file's numbers (model_checks.py) and at run time (the
# generated magic_shape, contacts/conditions.py)
MAGIC_FIELDS = {
    "B": FieldSpec("B", "quantity", "1", "positive", meaning="stiffness factor of the magic-formula law "
                                                             "(longitudinal)"),
    "B_lat": FieldSpec("B_lat", "quantity", "1", "positive", meaning="lateral stiffness factor of the "
                                                                     "magic-formula law"),
    "C": FieldSpec("C", "quantity", "1", "positive", meaning="shape factor of the magic-formula law (1 < C < 2)"),
    "E": FieldSpec("E", "quantity", "1", "finite", meaning="curvature factor of the magic-formula law (E < 1)"),
    "v_low": FieldSpec("v_low", "quantity", "m/s", "positive", meaning="low-speed reference speed of the "
                                                                       "magic-formula law"),
}
NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_STRICT = {"finite": 0, "nonnegative": 1, "positive": 2}

# ---------------------------------------------------------------------------------------
# What a model file gives
# ---------------------------------------------------------------------------------------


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
    """A wheel's Coulomb law: mu the static coefficient (the limit of a rolling contact),
    mu_k the kinetic one (what a sliding contact feels); None: mu_k = mu (the paper)."""

    law: str
    mu: Quantity
    mu_k: Quantity | None = None
    eps: Quantity | None = None  # law "smooth": the regularization speed
    magic: tuple[tuple[str, Quantity], ...] = ()  # law "magic": (B, B_lat, C, E, v_low) by name

    def shape(self, key: str) -> Quantity:
        """A magic-law field (B, B_lat, C, E, v_low; derive/friction/magic.py)."""
        return dict(self.magic)[key]

    @property
    def smooth(self) -> bool:
        return self.law == "smooth"

    @property
    def single_mode(self) -> bool:
        """A law without a stick phase (smooth, magic): the wheel always slides, no slip-speed guard."""
        return self.law in SINGLE_MODE_LAWS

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
        root = Path(__file__).resolve().parents[2]  # the repository (wmrgen/base/model_file.py)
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
    def smooth(self) -> bool:
        """Every wheel has the smooth (regularized) law: a single contact mode, slip."""
        return all(w.friction.smooth for w in self.wheels)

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
    if f.eps is not None:
        out["eps"] = f.eps.text
    for key, q in f.magic:  # the magic formula's factors (B, B_lat, C, E, v_low) are structure too
        out[key] = q.text
    return out


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------
def _number(path: Path, where: str, value: Any, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(path, where, f"must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    _check_rule(path, where, v, rule)
    return v


def _check_rule(path: Path, where: str, v: float, rule: str, what: str = "") -> None:
    if not math.isfinite(v):
        raise ModelFileError(path, where, f"must be finite, got {v!r}{what}")
    if rule == "positive" and v <= 0.0:
        raise ModelFileError(path, where, f"must be > 0 (non-physical value {v!r}{what})")
    if rule == "nonnegative" and v < 0.0:
        raise ModelFileError(path, where, f"must be >= 0 (non-physical value {v!r}{what})")


class _Reader:
    """Builds a ModelSpec from TOML data, collecting the parameters as it goes."""

    def __init__(self, path: Path, data: dict[str, Any]):
        self.path, self.data = path, data
        self.declared: dict[str, dict[str, Any]] = {}  # name -> {value, unit, meaning, source, rule, where}
        self.auto: list[Parameter] = []
        self.uses: dict[str, list[tuple[str, str, str]]] = {}  # name -> [(where, rule, unit)]
        self.expression_names: set[str] = set()  # every parameter some quantity refers to

    def fail(self, where: str, message: str) -> ModelFileError:
        return ModelFileError(self.path, where, message)

    # ---- parameters -------------------------------------------------------------------
    def read_parameters(self) -> None:
        table = self.data.get("parameters", {})
        if not isinstance(table, dict):
            raise self.fail("[parameters]", "must be a table")
        for name, entry in table.items():
            where = f"parameters.{name}"
            if not name.isidentifier() or not name.isascii():
                raise self.fail(where, f"{name!r} is not a parameter name (letters, digits and _)")
            if isinstance(entry, dict):
                unknown = sorted(set(entry) - set(PARAMETER_KEYS))
                if unknown:
                    raise self.fail(where, f"unknown key {unknown[0]!r} (expected one of {list(PARAMETER_KEYS)})")
                if "value" not in entry:
                    raise self.fail(where, "missing field 'value'")
                for key in ("unit", "meaning", "source", "rule"):
                    if key in entry and not isinstance(entry[key], str):
                        raise self.fail(f"{where}.{key}", f"must be a string, got {type(entry[key]).__name__}")
                rule = entry.get("rule", "")
                if rule and rule not in RULES:
                    raise self.fail(f"{where}.rule", f"must be one of {list(RULES)}, got {rule!r}")
                value = _number(self.path, f"{where}.value", entry["value"], "finite")
                self.declared[name] = {"value": value, "unit": entry.get("unit", ""), "rule": rule,
                                       "meaning": entry.get("meaning", ""), "source": entry.get("source", ""),
                                       "where": f"{where}.value"}
            else:
                value = _number(self.path, where, entry, "finite")
                self.declared[name] = {"value": value, "unit": "", "rule": "", "meaning": "", "source": "",
                                       "where": where}

    def quantity(self, raw: Any, where: str, owner: str, key: str, spec: FieldSpec) -> Quantity:
        """A structure field's value: a number (a parameter of its own), a parameter name or
        an expression."""
        if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
            raise self.fail(where, f"must be a number, a parameter name or an expression, got "
                                   f"{type(raw).__name__} {raw!r}")
        if isinstance(raw, str):
            tree = parse_expression(raw, where, self.path)
            for name in sorted(_names(tree)):
                if name not in self.declared:
                    known = ", ".join(self.declared) or "none"
                    raise self.fail(where, f"unknown parameter {name!r} (declared in [parameters]: {known})")
            self.expression_names |= _names(tree)
            if tree[0] == "par":
                self.uses.setdefault(tree[1], []).append((where, spec.rule, spec.unit))
            return Quantity(raw.strip(), tree)
        value = _number(self.path, where, raw, spec.rule)
        symbol = f"{owner}_{key}" if owner else key
        if symbol in self.declared or any(p.symbol == symbol for p in self.auto):
            raise self.fail(where, f"the number here would become the parameter {symbol!r}, which exists already; "
                                   f"declare it in [parameters] and refer to it by name")
        self.auto.append(Parameter(symbol, value, spec.unit, spec.rule, "model file", spec.meaning, where))
        return Quantity(symbol, ("par", symbol))

    def parameters(self) -> tuple[Parameter, ...]:
        out = []
        for name, d in self.declared.items():
            uses = self.uses.get(name, [])
            rule = d["rule"] or max((u[1] for u in uses), key=lambda r: _STRICT[r], default="finite")
            _check_rule(self.path, d["where"], d["value"], rule,
                        f"; {name} is used as {uses[0][0]}" if uses and not d["rule"] else "")
            unit = d["unit"] or next((u[2] for u in uses), "")
            meaning = d["meaning"] or (f"{uses[0][0]}" if uses else "")
            out.append(Parameter(name, d["value"], unit, rule, d["source"], meaning, f"parameters.{name}",
                                 tuple(u[0] for u in uses)))
        unused = [p.symbol for p in out if not p.used_in and not self._used_in_expression(p.symbol)]
        if unused:
            raise self.fail(f"parameters.{unused[0]}", "declared but used by no structure field (remove it, "
                                                        "or refer to it)")
        return tuple(out) + tuple(self.auto)

    def _used_in_expression(self, name: str) -> bool:
        return name in self.expression_names

    # ---- tables -------------------------------------------------------------------------
    def table(self, spec: TableSpec, raw: Any, where: str, owner: str) -> dict[str, Any]:
        if not isinstance(raw, dict):
            raise self.fail(where, "must be a table")
        known = {f.key for f in spec.fields}
        for key in raw:
            if key not in known:
                raise self.fail(f"{where}.{key}", f"unknown field (expected one of {sorted(known)})")
        out: dict[str, Any] = {}
        for f in spec.fields:
            fw = f"{where}.{f.key}"
            if f.key not in raw:
                if f.default is REQUIRED and f.kind not in ("bool",):
                    raise self.fail(fw, "missing field")
                out[f.key] = self.default(f, fw, owner)
                continue
            out[f.key] = self.value(f, raw[f.key], fw, owner)
        return out

    def default(self, f: FieldSpec, where: str, owner: str) -> Any:
        if f.kind in ("bool",):
            return bool(f.default)
        if f.kind in ("choice", "text"):
            return f.default
        if f.kind == "quantity":
            if f.default is None or f.default is False:
                return None
            # a default is a constant of the structure (a quoted number), not a parameter: the
            # file gave no number to tune
            return self.quantity(repr(float(f.default)), where, owner, where.rsplit(".", 1)[-1], f)
        return f.default

    def value(self, f: FieldSpec, raw: Any, where: str, owner: str) -> Any:
        key = where.rsplit(".", 1)[-1]
        if f.kind == "name":
            if not isinstance(raw, str) or not NAME.match(raw):
                raise self.fail(where, f"must be a lower-case identifier (letters, digits, _), got {raw!r}")
            return raw
        if f.kind == "names":
            if not isinstance(raw, list) or not raw:
                raise self.fail(where, f"must be a non-empty list of names, got {raw!r}")
            for k, item in enumerate(raw):
                if not isinstance(item, str) or not NAME.match(item):
                    raise self.fail(f"{where}[{k}]", f"must be a lower-case identifier (letters, digits, _), "
                                                     f"got {item!r}")
            if len(set(raw)) != len(raw):
                dup = next(x for x in raw if raw.count(x) > 1)
                raise self.fail(where, f"names {dup!r} twice")
            return tuple(raw)
        if f.kind == "text":
            if not isinstance(raw, str):
                raise self.fail(where, f"must be a string, got {type(raw).__name__}")
            return raw
        if f.kind == "bool":
            if not isinstance(raw, bool):
                raise self.fail(where, f"must be true or false, got {raw!r}")
            return raw
        if f.kind == "choice":
            if raw not in f.choices or not isinstance(raw, str):
                raise self.fail(where, f"must be one of {[c for c in f.choices if c]}, got {raw!r}")
            return raw
        if f.kind == "quantity":
            if raw is False:
                return None
            return self.quantity(raw, where, owner, key, f)
        if f.kind == "vector3":
            if not isinstance(raw, list) or len(raw) not in (2, 3):
                raise self.fail(where, f"must be [x, y, z] (or [x, y] with lumped_height), got {raw!r}")
            comps = [self.quantity(v, f"{where}[{i}]", owner, f"{key}_{'xyz'[i]}", f) for i, v in enumerate(raw)]
            return (comps[0], comps[1], comps[2] if len(comps) == 3 else None)
        if f.kind == "friction":
            if isinstance(raw, dict):
                law = raw.get("law", "coulomb")
                if law not in FRICTION_LAWS:
                    raise self.fail(f"{where}.law", f"must be one of {list(FRICTION_LAWS)}, got {law!r}")
                if law == "magic":
                    return self.magic_friction(raw, where, owner, f)
                unknown = sorted(set(raw) - {"law", "mu", "mu_s", "mu_k", "eps"})
                if unknown:
                    key = unknown[0]
                    hint = " (B, B_lat, C, E and v_low belong to the magic law)" if key in MAGIC_FIELDS else ""
                    raise self.fail(f"{where}.{key}", f"unknown field (expected law, mu or mu_s and mu_k, "
                                                      f"eps){hint}")
                if law == "smooth":
                    for key in ("mu_s", "mu_k"):
                        if key in raw:
                            raise self.fail(f"{where}.{key}", "the smooth law has one coefficient mu (it has no "
                                                              "stick phase)")
                    for key in ("mu", "eps"):
                        if key not in raw:
                            raise self.fail(f"{where}.{key}", "missing field (law = \"smooth\" needs mu and eps)")
                    eps_spec = FieldSpec("eps", "quantity", "m/s", "positive", meaning="regularization speed of the "
                                                                                        "smooth friction law")
                    return Friction(law, self.quantity(raw["mu"], f"{where}.mu", owner, "mu", f),
                                    eps=self.quantity(raw["eps"], f"{where}.eps", owner, "eps", eps_spec))
                if "eps" in raw:
                    raise self.fail(f"{where}.eps", "only the smooth law (law = \"smooth\") has eps")
                if "mu" in raw and ("mu_s" in raw or "mu_k" in raw):
                    key = "mu_s" if "mu_s" in raw else "mu_k"
                    raise self.fail(f"{where}.{key}", "give either mu (static = kinetic) or mu_s and mu_k, not both")
                if "mu" in raw:
                    return Friction(law, self.quantity(raw["mu"], f"{where}.mu", owner, "mu", f))
                if "mu_s" not in raw:
                    raise self.fail(f"{where}.mu_s" if "mu_k" in raw else f"{where}.mu", "missing field")
                mu_s = self.quantity(raw["mu_s"], f"{where}.mu_s", owner, "mu_s", f)
                mu_k = self.quantity(raw["mu_k"], f"{where}.mu_k", owner, "mu_k", f) if "mu_k" in raw else None
                return Friction(law, mu_s, mu_k)
            return Friction("coulomb", self.quantity(raw, where, owner, "mu", f))
        raise AssertionError(f.kind)  # pragma: no cover

    def magic_friction(self, raw: dict[str, Any], where: str, owner: str, f: FieldSpec) -> Friction:
        """{ law = "magic", mu, B, C, E, v_low[, B_lat] }: the magic-formula tyre law."""
        for key in ("mu_s", "mu_k", "eps"):
            if key in raw:
                raise self.fail(f"{where}.{key}", "the magic law has one coefficient mu (its peak mu N) and no "
                                                  "eps (its low-speed reference is v_low)")
        unknown = sorted(set(raw) - {"law", "mu", *MAGIC_FIELDS})
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}", "unknown field (law = \"magic\" takes mu, B, B_lat, C, E, "
                                                     "v_low)")
        for key in ("mu", "B", "C", "E", "v_low"):
            if key not in raw:
                raise self.fail(f"{where}.{key}", "missing field (law = \"magic\" needs mu, B, C, E and v_low; "
                                                  "B_lat is optional)")
        mu = self.quantity(raw["mu"], f"{where}.mu", owner, "mu", f)
        shape = {key: self.quantity(raw[key], f"{where}.{key}", owner, key, spec)
                 for key, spec in MAGIC_FIELDS.items() if key in raw}
        shape.setdefault("B_lat", shape["B"])
        return Friction("magic", mu, magic=tuple((key, shape[key]) for key in MAGIC_FIELDS))


def load_model(path: str | Path) -> ModelSpec:
    """Read and validate a model file.  Raises ModelFileError naming file, table and field."""
    path = Path(path)
    try:
        raw_bytes = path.read_bytes()
        text = raw_bytes.decode("utf-8")
    except OSError as exc:
        raise ModelFileError(path, "", f"cannot read model file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ModelFileError(path, "", "not a text (UTF-8) file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(path, "", f"not valid TOML: {exc}") from None
    spec = _build(path, data)
    # the states, the inputs and the wheels' torques are symbols too: a parameter of the same name
    # would merge with one of them
    taken = set(spec.state_labels) | set(spec.input_labels) | {f"T_{w.name}" for w in spec.driven}
    for prm in spec.parameters:
        if prm.symbol in taken:
            raise ModelFileError(path, prm.field, f"the name {prm.symbol!r} is taken by a state or an input of this "
                                                  f"model: rename the parameter")
    object.__setattr__(spec, "text_sha256", hashlib.sha256(raw_bytes).hexdigest())
    from .model_checks import check_physics
    check_physics(spec)
    return spec


def _build(path: Path, data: dict[str, Any]) -> ModelSpec:
    for key in data:
        if key not in TABLES:
            raise ModelFileError(path, f"[{key}]", f"unknown table (expected {list(TABLES)})")
    for t in SCHEMA:
        if t.required and t.name not in data:
            raise ModelFileError(path, f"[{'[' + t.name + ']' if t.array else t.name}]", "missing table")
        if t.name in data and t.name != "parameters":
            is_array = isinstance(data[t.name], list)
            if t.array != is_array:
                form = f"[[{t.name}]] entries (a list)" if t.array else f"one [{t.name}] table"
                raise ModelFileError(path, f"[{t.name}]", f"must be {form}")
    r = _Reader(path, data)
    r.read_parameters()

    model = r.table(TABLES["model"], data["model"], "model", "")
    assumptions = r.table(TABLES["assumptions"], data.get("assumptions", {}), "assumptions", "")
    ground = r.table(TABLES["ground"], data["ground"], "ground", "")
    if ground["slope"] is None and ground["slope_direction"] is not None:
        raise ModelFileError(path, "ground.slope_direction", "given without ground.slope")
    if ground["slope"] is not None and ground["slope_direction"] is None:
        ground["slope_direction"] = r.quantity(0.0, "ground.slope_direction", "", "slope_direction",
                                               TABLES["ground"].field("slope_direction"))
    platform = r.table(TABLES["platform"], data["platform"], "platform", "platform")

    def objects(name: str) -> list[dict[str, Any]]:
        spec = TABLES[name]
        out, seen = [], set()
        entries = data.get(name, [])
        if spec.required and not entries:
            raise ModelFileError(path, f"[[{name}]]", "needs at least one entry")
        for k, raw in enumerate(entries):
            nm = raw.get("name") if isinstance(raw, dict) else None
            where = f"{name}[{nm}]" if isinstance(nm, str) else f"{name}[{k}]"
            if not isinstance(raw, dict) or "name" not in raw:
                raise ModelFileError(path, where, "missing field 'name'")
            obj = r.table(spec, raw, where, str(raw["name"]))
            if obj["name"] in seen:
                raise ModelFileError(path, f"{where}.name", f"two {name} are named {obj['name']!r}")
            seen.add(obj["name"])
            obj["_where"] = where
            out.append(obj)
        return out

    for raw in data.get("motors", []) if isinstance(data.get("motors"), list) else []:
        # an inductance of exactly 0 is the quasi-static current (no state): taken out before it
        # could become a parameter; any other value makes the current a state (L > 0)
        if isinstance(raw, dict) and "inductance" in raw:
            ind = raw["inductance"]
            if not isinstance(ind, bool) and ind in (0, 0.0, "0", "0.0"):
                raw.pop("inductance")
    payloads = objects("payloads")
    axles = objects("axles")
    wheels = objects("wheels")
    castors = objects("castors") if not assumptions["castors_unloaded"] else []
    motors = objects("motors")
    by_wheel = {w["name"]: w for w in wheels}
    driven_by: dict[str, str] = {}
    for mo in motors:
        w = by_wheel.get(mo["wheel"])
        if w is None:
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"unknown wheel {mo['wheel']!r} (wheels: "
                                                                f"{', '.join(by_wheel)})")
        if w["drive"] == "passive":
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"wheel {mo['wheel']!r} is passive "
                                                                f"(drive = \"passive\"): a motor needs a driven wheel")
        if mo["wheel"] in driven_by:
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"wheel {mo['wheel']!r} has a motor already "
                                                                f"({driven_by[mo['wheel']]!r})")
        driven_by[mo["wheel"]] = mo["name"]
    drives = objects("drives")
    in_drive: dict[str, str] = {}
    for dr in drives:
        where = f"{dr['_where']}.wheels"
        for k, wn in enumerate(dr["wheels"]):
            if wn not in by_wheel:
                raise ModelFileError(path, f"{where}[{k}]", f"unknown wheel {wn!r} (wheels: {', '.join(by_wheel)})")
            if wn in in_drive:
                raise ModelFileError(path, f"{where}[{k}]", f"wheel {wn!r} is in drive {in_drive[wn]!r} already")
            in_drive[wn] = dr["name"]
        passive = [wn for wn in dr["wheels"] if by_wheel[wn]["drive"] == "passive"]
        if len(passive) == len(dr["wheels"]):
            raise ModelFileError(path, where, f"no driven wheel on this drive ({', '.join(passive)} "
                                              f"{'is' if len(passive) == 1 else 'are'} passive): a shared drive needs "
                                              f"driven wheels (drive = \"torque\")")
        if passive:
            raise ModelFileError(path, where, f"wheel {passive[0]!r} is passive (drive = \"passive\"): every wheel "
                                              f"of a shared drive takes its input")
        with_motor = [wn for wn in dr["wheels"] if wn in driven_by]
        if with_motor and len(with_motor) != len(dr["wheels"]):
            bare = next(wn for wn in dr["wheels"] if wn not in driven_by)
            raise ModelFileError(path, where, f"wheel {with_motor[0]!r} has a motor and {bare!r} has none: a drive "
                                              f"shares one voltage among motors or one torque among wheels")
    unloaded = data.get("castors", []) if assumptions["castors_unloaded"] else []
    for k, raw in enumerate(unloaded):  # castors that take no part: checked for form, create no parameters
        where = f"castors[{raw.get('name', k) if isinstance(raw, dict) else k}]"
        if not isinstance(raw, dict):
            raise ModelFileError(path, where, "must be a table")
        for key in raw:
            if key not in {f.key for f in TABLES["castors"].fields}:
                raise ModelFileError(path, f"{where}.{key}", "unknown field")

    names: dict[str, str] = {}
    for kind, objs in (("payload", payloads), ("axle", axles), ("wheel", wheels), ("castor", castors),
                       ("motor", motors), ("drive", drives)):
        for o in objs:
            if o["name"] in names and kind != "axle" and names[o["name"]] != "axle":
                raise ModelFileError(path, f"{o['_where']}.name", f"{o['name']!r} names a {names[o['name']]} "
                                                                  f"already")
            names.setdefault(o["name"], kind)
    axle_names = [a["name"] for a in axles]
    for w in wheels:
        if w["axle"] not in axle_names:
            raise ModelFileError(path, f"{w['_where']}.axle", f"unknown axle {w['axle']!r} (axles: "
                                                              f"{', '.join(axle_names)})")
    laws = [w["friction"].law for w in wheels]
    single = [w["friction"].single_mode for w in wheels]
    if any(single) and len(set(laws)) > 1:
        odd = next(w for w in wheels if w["friction"].law != laws[0])
        first = next(law for law in laws if law in SINGLE_MODE_LAWS)
        raise ModelFileError(path, f"{odd['_where']}.friction.law",
                             f"the {first} law gives a single-mode model: every wheel needs it (or none; the laws "
                             f"cannot be mixed across wheels), got {laws[0]!r} and {odd['friction'].law!r}")
    for a in axles:
        if not any(w["axle"] == a["name"] for w in wheels):
            raise ModelFileError(path, f"{a['_where']}", "no wheel turns on this axle")

    lumped = assumptions["lumped_height"]
    for b, where in [(platform, "platform")] + [(p, p["_where"]) for p in payloads]:
        if b["com"][2] is None and lumped is None:
            raise ModelFileError(path, f"{where}.com", "needs [x, y, z]: the height z of the mass centre "
                                                       "(or set assumptions.lumped_height)")
    params = r.parameters()

    def body(d: dict[str, Any], name: str) -> Body:
        return Body(name, d["mass"], d["com"], d["yaw_inertia"])

    return ModelSpec(
        path=str(path), name=_model_name(path, model["name"]), description=model["description"],
        check_against_paper=model["check_against_paper"], parameters=params,
        platform=body(platform, "platform"), payloads=tuple(body(p, p["name"]) for p in payloads),
        axles=tuple(Axle(a["name"], a["x"]) for a in axles),
        wheels=tuple(Wheel(w["name"], w["axle"], w["y"], w["radius"], w["mass"], w["spin_inertia"],
                           w["yaw_inertia"], w["drive"], w["friction"]) for w in wheels),
        castors=tuple(Castor(c["name"], c["x"], c["y"], c["rolling_resistance"], c["resistance_speed"])
                      for c in castors),
        ground=Ground(ground["gravity"], ground["slope"], ground["slope_direction"]),
        assumptions=Assumptions(assumptions["castors_unloaded"], assumptions["pitch_ignored"], lumped,
                                assumptions["no_wheel_gyroscopics"], assumptions["indeterminate_loads"]),
        motors=tuple(Motor(mo["name"], mo["wheel"], mo["torque_constant"], mo["back_emf_constant"],
                           mo["resistance"], mo["gear_ratio"], mo["efficiency"], mo["rotor_inertia"],
                           mo["inductance"])
                     for mo in motors),
        drives=tuple(Drive(dr["name"], dr["wheels"]) for dr in drives),
    )


def _model_name(path: Path, name: str | None) -> str:
    if not isinstance(name, str) or not NAME.match(name):
        raise ModelFileError(path, "model.name", f"must be a lower-case identifier (it names generated files), "
                                                 f"got {name!r}")
    return name


# ---------------------------------------------------------------------------------------
# The reference, written from the schema
# ---------------------------------------------------------------------------------------
_KIND_TEXT = {
    "quantity": "number, parameter name or expression",
    "vector3": "[x, y, z] of numbers, names or expressions",
    "name": "identifier",
    "names": "list of identifiers",
    "text": "string",
    "bool": "true / false",
    "choice": "one of",
    "friction": "number, parameter name or expression; or { law = \"coulomb\", mu = ... }; or "
                "{ law = \"coulomb\", mu_s = ..., mu_k = ... }; or { law = \"smooth\", mu = ..., eps = ... }; or "
                "{ law = \"magic\", mu = ..., B = ..., C = ..., E = ..., v_low = ... } (optional B_lat)",
}


def reference_markdown() -> str:
    """The model-file reference: every table and field, its type, unit, default and
    allowed values (written from SCHEMA, the parser's own table)."""
    lines = ["# The model file", "",
             "Written by `wmrgen derive` from the schema in `wmrgen/base/model_file.py` (do not edit: it is the "
             "parser's own table).", "",
             "A model file (TOML) says a robot's structure and its default numbers.  Every number stays a symbol "
             "of the parameter vector p: name it in `[parameters]` and refer to it by name or in an expression "
             "(`\"-d\"`, `\"0.5 * b\"`, `\"sqrt(b**2 + d**2)\"`), or write a number in a structure field, which "
             "then becomes a parameter of its own, named `<object>_<field>` (a number in quotes, `\"0\"`, is a "
             "constant of the structure instead).  Changing a number needs no "
             "regeneration (parameters are run-time inputs); changing the structure does (`wmrgen derive`).", "",
             "The body frame: origin C on the ground, x forward, y to the left, z up.  Units are SI.  Examples: "
             "`models/*.toml`.", ""]
    for t in SCHEMA:
        head = f"[[{t.name}]]" if t.array else f"[{t.name}]"
        lines += [f"## `{head}`" + ("" if t.required else " (optional)"), "", t.meaning[0].upper() + t.meaning[1:]
                  + ".", ""]
        if not t.fields:
            continue
        lines += ["| field | type | unit | default | meaning |", "|---|---|---|---|---|"]
        for f in t.fields:
            kind = _KIND_TEXT[f.kind] + (": " + ", ".join(f"`{c}`" for c in f.choices if c) if f.choices else "")
            if f.kind in ("quantity", "vector3", "friction") and f.rule != "finite":
                kind += f" ({'> 0' if f.rule == 'positive' else '>= 0'})"
            if f.default is REQUIRED and f.kind not in ("bool",):
                default = "required"
            elif f.default is False or f.default == "":
                default = "off" if f.kind != "choice" else "none"
            else:
                default = f"`{str(f.default).lower() if isinstance(f.default, bool) else f.default}`"
            lines.append(f"| `{f.key}` | {kind} | {f.unit} | {default} | {f.meaning} |")
        lines.append("")
    lines += ["## Checks before any derivation", "",
              "Besides the types, units and ranges above, a model file is refused (with the file, the table and the "
              "field) when: a name is used twice, a wheel refers to an unknown axle or an axle has no wheel, two "
              "axles stand at the same x, two contact points coincide, no wheel is driven, a declared parameter is "
              "used nowhere, the normal loads cannot be found (fewer independent balance equations than unknowns "
              "without `indeterminate_loads`, or contacts that cannot carry the moments), or the robot tips over "
              "standing at rest (on a slope: at any heading).", ""]
    return "\n".join(lines)
