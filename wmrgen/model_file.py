"""Load and validate a robot model file (TOML) into typed objects.

This module does not need SymPy: it only reads the file, checks every field
before any derivation starts, and says which symbols the derivation will use.

A model file has the sections [model], [platform], [wheels], [geometry] and
[environment].  Each physical entry is a number, or an inline table
``{ value = ..., source = "..." }``.  In [wheels] an entry may instead be
``{ right = ..., left = ..., source = "..." }``: that property then differs per
wheel, which changes the structure of the model (one parameter per wheel).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from wmrgen.errors import ModelFileError

WHEELS = ("right", "left")
WHEEL_SUFFIX = {"right": "r", "left": "l"}


@dataclass(frozen=True)
class FieldSpec:
    """What one physical entry of the model file means."""

    section: str
    key: str
    symbol: str  # base symbol name in the parameter vector
    unit: str
    rule: str  # "positive", "nonnegative" or "finite"
    meaning: str

    @property
    def path(self) -> str:
        return f"{self.section}.{self.key}"


# The schema.  Order here is the order of the parameter vector p.
SCHEMA: tuple[FieldSpec, ...] = (
    FieldSpec("platform", "mass", "m_p", "kg", "positive", "platform mass without wheels"),
    FieldSpec("platform", "yaw_inertia", "I_p", "kg m^2", "positive",
              "platform yaw inertia about the vertical axis through its own mass centre C_p"),
    FieldSpec("platform", "com_offset", "Delta", "m", "finite",
              "offset of the platform mass centre C_p ahead of the reference point C"),
    FieldSpec("wheels", "mass", "m_w", "kg", "positive", "mass of a wheel with motor and gearbox rotor"),
    FieldSpec("wheels", "spin_inertia", "I_w", "kg m^2", "positive",
              "equivalent wheel inertia about the axle"),
    FieldSpec("wheels", "yaw_inertia", "I_m", "kg m^2", "positive",
              "wheel inertia about a vertical diameter"),
    FieldSpec("wheels", "radius", "r", "m", "positive", "wheel radius"),
    FieldSpec("wheels", "friction", "mu", "1", "nonnegative",
              "Coulomb friction coefficient at the contact (static = dynamic, as in the paper)"),
    FieldSpec("geometry", "half_track", "b", "m", "positive",
              "half the distance between the wheel contact points"),
    FieldSpec("geometry", "axle_offset", "d", "m", "finite",
              "distance of the reference point C ahead of the axle midpoint O_1"),
    FieldSpec("geometry", "com_height", "h", "m", "nonnegative", "height of the system mass centre"),
    FieldSpec("environment", "gravity", "g", "m/s^2", "positive", "gravitational acceleration"),
)

SECTIONS = ("model", "platform", "wheels", "geometry", "environment")
MODEL_KEYS = {"name": str, "description": str}


@dataclass(frozen=True)
class Parameter:
    """One entry of the parameter vector p."""

    symbol: str
    field: str
    wheel: str | None
    value: float
    unit: str
    source: str
    meaning: str
    rule: str = "finite"

    def as_dict(self) -> dict:
        return {
            "symbol": self.symbol,
            "field": self.field,
            "wheel": self.wheel,
            "value": self.value,
            "unit": self.unit,
            "rule": self.rule,
            "source": self.source,
            "meaning": self.meaning,
        }


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file."""

    path: str
    name: str
    description: str
    per_wheel: tuple[str, ...]  # base symbols that differ per wheel, in schema order
    parameters: tuple[Parameter, ...]

    @property
    def source_name(self) -> str:
        """The model file as written into generated files: relative to the
        repository when inside it, else its bare name (never an absolute path)."""
        path = Path(self.path).resolve()
        root = Path(__file__).resolve().parent.parent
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

    def wheel_symbol(self, base: str, wheel: str) -> str:
        """The parameter-vector name of wheel property ``base`` for ``wheel``."""
        if base in self.per_wheel:
            return f"{base}_{WHEEL_SUFFIX[wheel]}"
        return base

    def structure(self) -> dict:
        """Everything that decides the form of the derived equations (no values)."""
        return {"name": self.name, "per_wheel": list(self.per_wheel), "parameters": list(self.symbols)}

    def structure_hash(self) -> str:
        text = json.dumps(self.structure(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _number(path: Path, field: str, value, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(path, field, f"must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ModelFileError(path, field, f"must be finite, got {value!r}")
    if rule == "positive" and value <= 0.0:
        raise ModelFileError(path, field, f"must be > 0 (non-physical value {value!r})")
    if rule == "nonnegative" and value < 0.0:
        raise ModelFileError(path, field, f"must be >= 0 (non-physical value {value!r})")
    return value


def _entry(path: Path, spec: FieldSpec, raw) -> tuple[dict[str | None, float], str]:
    """Return ({wheel or None: value}, source) for one model-file entry."""
    field = spec.path
    if not isinstance(raw, dict):
        return {None: _number(path, field, raw, spec.rule)}, ""
    allowed = {"value", "source"} | ({"right", "left"} if spec.section == "wheels" else set())
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ModelFileError(path, field, f"unknown key {unknown[0]!r} (expected one of {sorted(allowed)})")
    source = raw.get("source", "")
    if not isinstance(source, str):
        raise ModelFileError(path, f"{field}.source", f"must be a string, got {type(source).__name__}")
    has_value = "value" in raw
    wheel_keys = [w for w in WHEELS if w in raw]
    if has_value and wheel_keys:
        raise ModelFileError(path, field, "give either 'value' or 'right'/'left', not both")
    if has_value:
        return {None: _number(path, f"{field}.value", raw["value"], spec.rule)}, source
    if len(wheel_keys) == 2:
        return {w: _number(path, f"{field}.{w}", raw[w], spec.rule) for w in WHEELS}, source
    if len(wheel_keys) == 1:
        missing = [w for w in WHEELS if w not in raw][0]
        raise ModelFileError(path, field, f"missing field '{missing}' (per-wheel entries need right and left)")
    raise ModelFileError(path, field, "missing field 'value'")


def load_model(path: str | Path) -> ModelSpec:
    """Read and validate a model file.  Raises ModelFileError naming file and field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelFileError(path, "", f"cannot read model file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(path, "", f"not valid TOML: {exc}") from None

    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ModelFileError(path, f"[{unknown[0]}]", f"unknown section (expected {list(SECTIONS)})")
    for section in SECTIONS:
        if section not in data:
            raise ModelFileError(path, f"[{section}]", "missing section")
        if not isinstance(data[section], dict):
            raise ModelFileError(path, f"[{section}]", "must be a table")

    model = data["model"]
    for key in sorted(set(model) - set(MODEL_KEYS)):
        raise ModelFileError(path, f"model.{key}", f"unknown field (expected {sorted(MODEL_KEYS)})")
    for key, typ in MODEL_KEYS.items():
        if key not in model:
            raise ModelFileError(path, f"model.{key}", "missing field")
        if not isinstance(model[key], typ):
            raise ModelFileError(path, f"model.{key}", f"must be a string, got {type(model[key]).__name__}")
    name = model["name"]
    if not name.isidentifier() or not name.isascii() or name != name.lower():
        raise ModelFileError(path, "model.name",
                             f"must be a lower-case identifier (it names generated files), got {name!r}")

    known = {(s.section, s.key) for s in SCHEMA}
    for section in SECTIONS[1:]:
        for key in data[section]:
            if (section, key) not in known:
                expected = sorted(s.key for s in SCHEMA if s.section == section)
                raise ModelFileError(path, f"{section}.{key}", f"unknown field (expected one of {expected})")

    parameters: list[Parameter] = []
    per_wheel: list[str] = []
    for spec in SCHEMA:
        if spec.key not in data[spec.section]:
            raise ModelFileError(path, spec.path, "missing field")
        values, source = _entry(path, spec, data[spec.section][spec.key])
        if None in values:
            parameters.append(Parameter(spec.symbol, spec.path, None, values[None], spec.unit, source, spec.meaning,
                                        spec.rule))
        else:
            per_wheel.append(spec.symbol)
            for wheel in WHEELS:
                parameters.append(Parameter(f"{spec.symbol}_{WHEEL_SUFFIX[wheel]}", spec.path, wheel,
                                            values[wheel], spec.unit, source, f"{spec.meaning} ({wheel} wheel)",
                                            spec.rule))
    return ModelSpec(str(path), name, model["description"], tuple(per_wheel), tuple(parameters))
