"""The friction laws (wmrgen/base/friction/, one module per law) evaluated in SymPy: the math
namespace a law's force is written in, with each intermediate a step of the program."""

from __future__ import annotations

from typing import Any

import sympy as sp

from wmrgen.base.friction import Contact, Sliding
from wmrgen.base.friction import law as friction_law

from ..program import Program, SafeSqrt, Sign


class SympyOps:
    """LawOps over SymPy: let() names an intermediate in the program (its CSE and the C code)."""

    def __init__(self, prog: Program):
        self.prog = prog

    def let(self, name: str, value: Any) -> Any:
        return self.prog.let(name, value)

    def sqrt(self, value: Any) -> Any:
        return sp.sqrt(value)

    def safe_sqrt(self, value: Any) -> Any:
        return SafeSqrt(value)

    def sign(self, value: Any) -> Any:
        return Sign(value)

    def atan(self, value: Any) -> Any:
        return sp.atan(value)

    def sin(self, value: Any) -> Any:
        return sp.sin(value)

    def max(self, a: Any, b: Any) -> Any:
        return sp.Max(a, b)

    def below(self, a: Any, b: Any, then: Any, otherwise: Any) -> Any:
        return sp.Piecewise((then, a < b), (otherwise, True))

    def number(self, value: float) -> Any:
        return sp.Float(value)

    def zero(self) -> Any:
        return sp.Integer(0)


def law_force(prog: Program, law: str, contact: Contact) -> Sliding:
    """The force of one sliding contact under the named law, as program steps."""
    return friction_law(law).force(SympyOps(prog), contact)
