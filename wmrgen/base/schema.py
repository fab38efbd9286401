"""The model-file schema: every table and field, as data, and the reference written from it.

The reader (``reader.py``) checks a file against ``SCHEMA`` and ``reference_markdown()``
writes the model-file reference (generated/model_file.md) from the same tables, so the
documentation cannot drift from the parser.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .fields import REQUIRED, FieldSpec
from .friction import laws


@dataclass(frozen=True)
class TableSpec:
    name: str
    array: bool  # [[name]] (a list of objects) or [name]
    fields: tuple[FieldSpec, ...]
    meaning: str
    required: bool = True

    def field(self, key: str) -> FieldSpec:
        return next(f for f in self.fields if f.key == key)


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
                  "the wheel-ground friction law (the laws and their fields: Friction laws, below): a bare "
                  "coefficient is the coulomb law's mu (static = kinetic); a table names its law and gives its "
                  "coefficient and fields.  A law without a stick phase (smooth, magic) gives a single-mode model: "
                  "every wheel has it, or none"),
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
NAME = re.compile(r"[a-z][a-z0-9_]*\Z")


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
    "friction": "number, parameter name or expression (the coulomb law's mu), or a table { law = \"...\", ... } "
                "(Friction laws, below)",
}


def _friction_reference() -> list[str]:
    """A section per friction law: what it is, its own fields and their conditions (friction/)."""
    lines = ["## Friction laws", "", "A wheel's `friction` names its law (`law = \"...\"`, default `coulomb`); "
             "each law is a module of `wmrgen/base/friction/`.", ""]
    for law in laws().values():
        form = " or ".join(f"`{x}`" for x in law.forms()) + (f" (optional: {', '.join(law.optional)})"
                                                              if law.optional else "")
        lines += [f"### `{law.name}`", "", f"{law.doc[0].upper()}{law.doc[1:]}.  Form: {form}.", ""]
        if law.fields:
            lines += ["| field | unit | rule | default | meaning |", "|---|---|---|---|---|"]
            for f in law.fields:
                default = f"`{law.defaults[f.key]}`" if f.key in law.defaults else "required"
                lines.append(f"| `{f.key}` | {f.unit} | {f.rule} | {default} | {f.meaning} |")
            lines.append("")
        if law.conditions:
            lines += ["Conditions (each strict, checked at the file's numbers and at run time): "
                      + "; ".join(f"{c.text} (else: {c.why})" for c in law.conditions) + ".", ""]
    return lines


def reference_markdown() -> str:
    """The model-file reference: every table and field, its type, unit, default and
    allowed values (written from SCHEMA, the parser's own table)."""
    lines = ["# The model file", "",
             "Written by `wmrgen derive` from the schema in `wmrgen/base/schema.py` (do not edit: it is the "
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
            kind = _KIND_TEXT[f.kind]
            kind += ": " + ", ".join(f"`{c}`" for c in f.choices if c) if f.choices else ""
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
    lines += _friction_reference()
    lines += ["## Checks before any derivation", "",
              "Besides the types, units and ranges above, a model file is refused (with the file, the table and the "
              "field) when: a name is used twice, a wheel refers to an unknown axle or an axle has no wheel, two "
              "axles stand at the same x, two contact points coincide, no wheel is driven, a declared parameter is "
              "used nowhere, the normal loads cannot be found (fewer independent balance equations than unknowns "
              "without `indeterminate_loads`, or contacts that cannot carry the moments), or the robot tips over "
              "standing at rest (on a slope: at any heading).", ""]
    return "\n".join(lines)
