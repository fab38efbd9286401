"""The friction laws of a wheel-ground contact: one module per law, found here.

A law is a :class:`FrictionLaw`, data and one function: its fields in the model file (beyond
the coefficient mu), whether it takes a static and a kinetic coefficient, whether it has a
stick phase (a law without one gives a single-mode model: every wheel always slides), the
conditions its fields must meet, and its force.  Everything that depends on the law asks
this registry: the model-file reader and its reference (schema.py), the structure hash
(spec.py), the checks at the file's numbers (model_checks.py), the derivation (derive/
contacts/dynamics.py: the force; derive/contacts/conditions.py: the conditions at run time)
and the optimal-control export (wmrgen/ocp/export.py).

The force is written once, over a small math namespace (:class:`LawOps`) that the caller
supplies: the derivation passes SymPy's (derive/friction/__init__.py), so the law's module imports no
SymPy and the runtime can read the rest of it.

Adding a law: a module in this folder that defines ``LAW = FrictionLaw(...)`` (found by its
place; CONTRIBUTING.md has the recipe).  A law of your own outside the package: a module that
defines LAW, named in the environment variable WMRGEN_FRICTION_LAWS (so that every process of a
derivation knows it), or ``register(FrictionLaw(...))`` in the process that derives.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from ..errors import InputError
from ..fields import FieldSpec

DEFAULT = "coulomb"  # the law of a bare coefficient (friction = "mu")


class LawOps(Protocol):
    """The math a law's force is written in (the derivation gives SymPy's)."""

    def let(self, name: str, value: Any) -> Any: ...  # a named intermediate (a program step)
    def sqrt(self, value: Any) -> Any: ...
    def safe_sqrt(self, value: Any) -> Any: ...  # sqrt whose derivative at 0 is 0, not 0/0
    def sign(self, value: Any) -> Any: ...  # sign(0) = 0
    def atan(self, value: Any) -> Any: ...
    def sin(self, value: Any) -> Any: ...
    def max(self, a: Any, b: Any) -> Any: ...
    def below(self, a: Any, b: Any, then: Any, otherwise: Any) -> Any: ...  # then where a < b
    def number(self, value: float) -> Any: ...  # a floating-point constant
    def zero(self) -> Any: ...


@dataclass(frozen=True)
class Contact:
    """What a law's force sees of one sliding contact (body frame).  w_lon, w_lat: the contact
    point's velocity (w_lat None: the contact slides longitudinally only, its axle's lateral row
    held by another wheel); mu: the coefficient a sliding contact feels (the kinetic one);
    shape: the law's own fields by key; rolling_speed: r theta_dot of the wheel."""

    tag: str  # names the law's intermediates
    mu: Any
    w_lon: Any
    w_lat: Any | None
    shape: dict[str, Any] = field(default_factory=dict)
    rolling_speed: Any = None


@dataclass(frozen=True)
class Sliding:
    """A law's answer: the ground force F_Lo = -N dir_lon, F_La = -N dir_lat (N the normal load),
    and the slip speed |w| (the guard a switch to rolling watches, for a law with a stick phase)."""

    speed: Any
    dir_lon: Any
    dir_lat: Any


@dataclass(frozen=True)
class Condition:
    """A strict bound on one of a law's fields: lower < field (upper None) or field < upper."""

    label: str  # the generated condition's label (per wheel: <label>_<wheel>)
    key: str
    lower: float | None
    upper: float | None
    why: str  # what goes wrong when it fails

    def margin(self, value: Any) -> Any:
        """> 0 when it holds (a number, or an expression of the derivation)."""
        if self.lower is not None:
            return value - self.lower
        assert self.upper is not None, "a condition has a lower or an upper bound"
        return self.upper - value

    @property
    def text(self) -> str:
        return f"{self.key} > {self.lower:g}" if self.lower is not None else f"{self.key} < {self.upper:g}"


@dataclass(frozen=True)
class FrictionLaw:
    name: str
    doc: str  # one sentence: what the law is (the model-file reference)
    force: Callable[[LawOps, Contact], Sliding]
    fields: tuple[FieldSpec, ...] = ()  # its fields beyond the coefficient(s), in the model file
    defaults: dict[str, str] = field(default_factory=dict)  # an optional field -> the field it copies when absent
    static_kinetic: bool = False  # mu_s and mu_k may replace mu (a rolling limit and a sliding coefficient)
    single_mode: bool = False  # no stick phase: every wheel always slides, one contact mode
    conditions: tuple[Condition, ...] = ()  # strict bounds on its fields, checked at the file's numbers and run time
    regularized_coulomb: bool = True  # the optimal-control export's regularized Coulomb law approximates it
    mode_doc: str = ""  # single_mode: what its one contact mode is (the mode's doc)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(f.key for f in self.fields)

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(k for k in self.keys if k not in self.defaults)

    @property
    def condition_output(self) -> str:
        """The name of the generated parameter condition of its fields (derive/contacts/conditions.py)."""
        return f"{self.name}_shape"

    @property
    def optional(self) -> tuple[str, ...]:
        return tuple(k for k in self.keys if k in self.defaults)

    def forms(self) -> list[str]:
        """Its model-file forms (the reference)."""
        coefficients = ["mu = ..."] + (["mu_s = ...[, mu_k = ...]"] if self.static_kinetic else [])
        rest = "".join(f", {k} = ..." for k in self.required)
        return [f"{{ law = \"{self.name}\", {c}{rest} }}" for c in coefficients]

    def syntax(self) -> str:
        return "; or ".join(self.forms()) + (f" (optional {', '.join(self.optional)})" if self.optional else "")


_LAWS: dict[str, FrictionLaw] = {}
PLUGINS = "WMRGEN_FRICTION_LAWS"  # environment: modules (comma-separated) that define or register laws
_plugins_loaded = False


def _check(law: FrictionLaw) -> None:
    """A law's data must hang together: a fault here would surface later, as a KeyError while a
    model file is read."""
    def bad(what: str) -> InputError:
        return InputError(f"friction law {law.name!r}: {what}")
    if not law.name.isidentifier() or law.name != law.name.lower():
        raise InputError(f"a friction law's name is a lower-case identifier, got {law.name!r}")
    keys = law.keys
    for f in law.fields:
        if f.kind != "quantity" or f.key in ("law", "mu", "mu_s", "mu_k") or keys.count(f.key) > 1:
            raise bad(f"field {f.key!r} must be a quantity with a name of its own (not law, mu, mu_s, mu_k)")
    for key, source in law.defaults.items():
        if key not in keys or source not in law.required:
            raise bad(f"default {key!r} -> {source!r} must name one of its fields and a required one")
    for c in law.conditions:
        if c.key not in keys or (c.lower is None) == (c.upper is None):
            raise bad(f"condition {c.label!r} must bound one of its fields from one side")
    if law.single_mode and (law.static_kinetic or not law.mode_doc):
        raise bad("a law without a stick phase takes one coefficient and says what its one mode is (mode_doc)")


def register(law: FrictionLaw) -> FrictionLaw:
    """Make a law known by its name (a module of this package is registered when found); its
    data is checked first (an InputError naming what does not fit)."""
    _check(law)
    known = _LAWS.get(law.name)
    if known is not None and known is not law:
        raise InputError(f"friction law {law.name!r} is registered already")
    _LAWS[law.name] = law
    return law


def _register_module(module: str) -> None:
    before = len(_LAWS)
    law = getattr(importlib.import_module(module), "LAW", None)
    if isinstance(law, FrictionLaw):
        register(law)
    elif len(_LAWS) == before:
        raise InputError(f"the friction-law module {module!r} defines no LAW and registers no law")


def _discover() -> None:
    """Register every module of this package that defines LAW: the default law first, then by name."""
    names = sorted((m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")),
                   key=lambda n: (n != DEFAULT, n))
    for name in names:
        _register_module(f"{__name__}.{name}")


def laws() -> dict[str, FrictionLaw]:
    """Every known law by name: this package's, then those of the modules named in the
    environment variable WMRGEN_FRICTION_LAWS (imported once, on first use: a law of your own
    outside the package, known to every process a derivation starts)."""
    global _plugins_loaded
    if not _plugins_loaded:
        for module in (m.strip() for m in os.environ.get(PLUGINS, "").split(",")):
            if not module:
                continue
            try:
                _register_module(module)
            except InputError:
                raise
            except Exception as exc:  # (any fault of the user's module: said in one line, every time)
                raise InputError(f"{PLUGINS} names the module {module!r}, which cannot be loaded "
                                 f"({type(exc).__name__}: {exc})") from None
        _plugins_loaded = True
    return _LAWS


def law(name: str) -> FrictionLaw:
    """The registered law of that name (an InputError naming the known ones if there is none)."""
    found = laws().get(name)
    if found is None:
        raise InputError(f"unknown friction law {name!r}; laws: {', '.join(laws())}")
    return found


_discover()
