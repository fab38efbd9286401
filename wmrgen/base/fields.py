"""A field of the model file, as data: its kind, unit, rule, default and meaning (the schema's
tables, schema.py, and the friction laws' own fields, friction/, are made of these)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class FieldSpec:
    key: str
    kind: str  # "quantity", "vector2", "vector3", "name", "names", "text", "bool", "choice", "friction"
    unit: str = ""
    rule: str = "finite"  # for quantities: "positive", "nonnegative", "finite"
    default: Any = None  # REQUIRED, or the value when absent (None: absent means "none")
    meaning: str = ""
    choices: tuple[str, ...] = ()


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()  # a field's default when it must be given
