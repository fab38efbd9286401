"""Every public name in ``wmrgen.__all__`` is documented: a docstring of its own (a class's with
its ``__init__``'s, as the API reference shows them: ``autoclass_content = "both"`` in
docs/site/conf.py), naming every parameter, with the unit of every parameter that is a physical
quantity; the public methods of the public classes alike.  The constants have a ``#:`` doc
comment where they are defined (what autodoc shows)."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re

import pytest

import wmrgen

# parameter name -> its unit, as the docstrings write it in brackets ("t_end [s]", "[s, N m]").
# Only names that mean the same quantity wherever they appear in the public API.
UNITS = {
    "t_end": "s", "t_start": "s", "dt_output": "s", "event_tol": "s", "time": "s", "times": "s", "dt": "s",
    "omega": "rad/s", "phase": "rad", "amplitude": "N m", "offset": "N m", "T_r": "N m", "T_l": "N m",
    "gamma": "1/s", "v_seed": "m/s", "eps": "m/s", "cone_delta": "N", "torque_max": "N m",
}
# exported values that are not callables: documented by a ``#:`` comment in the module that
# assigns them (the API reference documents them there)
VALUES = {"CASES": "wmrgen.cases", "MODES": "wmrgen.model", "MEASUREMENT_LABELS": "wmrgen.estimation.baseline"}


def _own_doc(obj) -> str:
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj) and doc and doc.startswith(f"{obj.__name__}("):
        doc = None  # the signature dataclasses write when a class has no docstring
    if inspect.isclass(obj) and "__init__" in obj.__dict__ and obj.__init__.__doc__:
        doc = (doc or "") + "\n" + obj.__init__.__doc__
    return inspect.cleandoc(doc) if doc else ""


def _parameters(obj) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    if inspect.isclass(obj) and issubclass(obj, BaseException) and "__init__" not in obj.__dict__:
        return []  # the exception's own (*args)
    return [n for n, p in sig.parameters.items()
            if n not in ("self", "cls") and not (p.kind is p.VAR_POSITIONAL and n == "args")]


def _units(doc: str) -> set[str]:
    return {u.strip() for group in re.findall(r"\[([^\]]*)\]", doc) for u in group.split(",")}


def _problems(label: str, obj, doc: str) -> list[str]:
    if not doc.strip():
        return [f"{label}: no docstring"]
    out = []
    for name in _parameters(obj):
        if not re.search(rf"(?<![\w.]){re.escape(name)}(?!\w)", doc):
            out.append(f"{label}: parameter {name!r} is not in the docstring")
        elif name in UNITS and UNITS[name] not in _units(doc):
            out.append(f"{label}: parameter {name!r} has no unit [{UNITS[name]}] in the docstring")
    return out


def _public_methods(cls):
    """(name, function, takes parameters, docstring) of the public methods and properties a
    class defines; the docstring may come from the base class it overrides (as autodoc shows it)."""
    for name, member in cls.__dict__.items():
        if name.startswith("_"):
            continue
        if isinstance(member, (staticmethod, classmethod)):
            member = member.__func__
        if not (isinstance(member, property) or inspect.isfunction(member)):
            continue
        doc = next((inspect.getdoc(k.__dict__[name]) for k in cls.__mro__
                    if name in k.__dict__ and inspect.getdoc(k.__dict__[name])), "")
        if isinstance(member, property):
            yield name, member.fget, False, doc
        else:
            yield name, member, True, doc


def _all_problems() -> list[str]:
    out = []
    for name in wmrgen.__all__:
        obj = getattr(wmrgen, name)
        if name in VALUES:
            continue
        out += _problems(name, obj, _own_doc(obj))
        if inspect.isclass(obj) and not issubclass(obj, BaseException):
            for mname, fn, takes_parameters, doc in _public_methods(obj):
                if takes_parameters:
                    out += _problems(f"{name}.{mname}", fn, doc)
                elif not doc.strip():
                    out.append(f"{name}.{mname}: no docstring")
    return out


def test_every_public_name_documents_its_parameters_and_units():
    problems = _all_problems()
    assert not problems, f"{len(problems)} documentation gaps:\n" + "\n".join(problems)


def test_every_exported_value_is_listed():
    values = {n for n in wmrgen.__all__ if not (inspect.isclass(getattr(wmrgen, n)) or callable(getattr(wmrgen, n)))}
    assert values == set(VALUES)


@pytest.mark.parametrize("name", sorted(VALUES))
def test_exported_values_have_a_doc_comment(name):
    pycode = pytest.importorskip("sphinx.pycode")
    module = importlib.import_module(VALUES[name])
    assert getattr(module, name) is getattr(wmrgen, name), f"{name} is not the one {module.__name__} assigns"
    docs = pycode.ModuleAnalyzer.for_module(module.__name__).find_attr_docs()
    assert any("".join(lines).strip() for (_, attr), lines in docs.items() if attr == name), \
        f"{name} has no #: doc comment in {module.__name__}"


def test_the_checker_finds_gaps():
    """The check itself: an undocumented parameter, a missing unit, a missing docstring."""
    def f(t_end, mu):
        """Runs for t_end; mu: the friction coefficient."""

    def g(x):
        pass

    def h(t_end):
        """t_end [s]: the end."""

    assert _problems("f", f, _own_doc(f)) == ["f: parameter 't_end' has no unit [s] in the docstring"]
    assert _problems("g", g, _own_doc(g)) == ["g: no docstring"]
    assert _problems("h", h, _own_doc(h)) == []
    assert _problems("f2", f, "mu only") == ["f2: parameter 't_end' is not in the docstring"]
