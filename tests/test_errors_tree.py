"""Every error wmrgen raises is a class of the tree in wmrgen/base/errors.py (issue 21).

The source of wmrgen/ and derive/ is read with ``ast``: a ``raise`` of a built-in exception
(ValueError, KeyError, bare Exception ...) or an exception class defined outside errors.py
fails, unless ALLOWED lists it with its reason.  An entry is (file, enclosing function, class)
with the number of such raises there, so a new raise in the same function fails too, and an
entry nothing matches any more fails (the list stays what the code is).
"""

from __future__ import annotations

import ast
import builtins
import inspect
from pathlib import Path

import casadi as ca
import pytest

from wmrgen.base import c_emit, errors

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("wmrgen", "derive")
ERRORS_FILE = "wmrgen/base/errors.py"
BUILTIN = frozenset(n for n, v in vars(builtins).items() if isinstance(v, type) and issubclass(v, BaseException))
TREE = frozenset(n for n, v in vars(errors).items() if isinstance(v, type) and issubclass(v, BaseException)
                 and v.__module__ == errors.__name__)

# (file, function, class) -> (how many raises, why a built-in exception is right there)
ALLOWED: dict[tuple[str, str, str], tuple[int, str]] = {
    ("wmrgen/__init__.py", "__getattr__", "AttributeError"):
        (1, "a module __getattr__ must raise AttributeError (hasattr, from-imports)"),
    ("wmrgen/sweep/__init__.py", "__getattr__", "AttributeError"):
        (1, "a module __getattr__ must raise AttributeError (hasattr, from-imports)"),
    ("wmrgen/results.py", "Results.__getattr__", "AttributeError"):
        (1, "__getattr__ must raise AttributeError (hasattr, getattr's default, pickle, copy)"),
    ("wmrgen/base/owned.py", "exchange", "OSError"):
        (1, "the errno of a failed renameat2 system call, as os.rename raises it (the CLI prints OSErrors)"),
    ("wmrgen/base/owned.py", "write_new", "FileExistsError"):
        (1, "write_new's contract, the same as os.link's: its callers catch FileExistsError"),
    ("wmrgen/base/owned.py", "write_owned", "ValueError"):
        (1, "control flow: the except just below it turns it into OwnershipError"),
    ("wmrgen/model.py", "_loaded_manifest", "TypeError"):
        (1, "control flow: Model.__init__ turns it into GeneratedMismatch"),
    ("wmrgen/sim/spec.py", "load_spec", "ValueError"):
        (1, "control flow: the except just below it turns it into GeneratedMismatch"),
    ("wmrgen/torques.py", "Expression.expression", "ValueError"):
        (1, "control flow: the except just below it turns it into InputError"),
    ("wmrgen/validate.py", "vector", "TypeError"):
        (1, "control flow: the except just below it turns it into InputError"),
    ("wmrgen/torques.py", "TorqueLaw.expression", "NotImplementedError"):
        (1, "an abstract method: only a subclass that forgets to define it reaches it"),
    ("wmrgen/cli/sweep.py", "_one_interrupt.handler", "KeyboardInterrupt"):
        (1, "a SIGINT handler standing in for Python's own: the first Ctrl-C is KeyboardInterrupt, caught by "
            "the CLI's clean stop"),
    ("wmrgen/base/reader.py", "_Reader.value", "AssertionError"):
        (1, "unreachable: every friction field kind is handled above it (a bug if reached)"),
    ("derive/backends/casadi.py", "runtime_signature", "ValueError"):
        (1, "a bug: derive/catalogue.py names a recipe kind that is not built (no model file reaches it)"),
}
# exception classes defined outside errors.py -> why
ALLOWED_CLASSES: dict[tuple[str, str], str] = {
    ("derive/tree.py", "_CannotStage"): "control flow inside derive/tree.py: caught there, never raised further",
}


def _name(node: ast.expr | None) -> str | None:
    """The class a ``raise`` names: ``X``, ``X(...)``, ``builtins.X(...)``."""
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "builtins":
        return node.attr
    return None


def violations(source: str, path: str) -> tuple[list[tuple[str, str, str, int]], list[tuple[str, str, int]]]:
    """The raises of built-in exceptions in source, as (path, enclosing function, class, line),
    and the exception classes it defines, as (path, class, line) (none for errors.py itself)."""
    tree = ast.parse(source, path)
    raises: list[tuple[str, str, str, int]] = []
    classes: list[tuple[str, str, int]] = []

    def visit(node: ast.AST, scope: tuple[str, ...]) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                bases = {_name(b) for b in child.bases} | {getattr(b, "attr", None) for b in child.bases}
                if path != ERRORS_FILE and bases & (BUILTIN | TREE):
                    classes.append((path, child.name, child.lineno))
            if isinstance(child, ast.Raise):
                name = _name(child.exc)
                if name in BUILTIN:
                    raises.append((path, ".".join(scope) or "<module>", name, child.lineno))
            inner = (*scope, child.name) if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                               ast.ClassDef)) else scope
            visit(child, inner)

    visit(tree, ())
    return raises, classes


def _all() -> tuple[list[tuple[str, str, str, int]], list[tuple[str, str, int]]]:
    raises, classes = [], []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            r, c = violations(p.read_text(encoding="utf-8"), p.relative_to(ROOT).as_posix())
            raises += r
            classes += c
    return raises, classes


def test_the_reader_finds_a_planted_violation():
    source = '''
import builtins
from wmrgen.base.errors import InputError

class Local(RuntimeError):
    pass

class Fine:
    def check(self, x):
        if x < 0:
            raise InputError("x: negative")
        if x > 9:
            raise ValueError("x: too large")
        try:
            pass
        except OSError:
            raise
        raise builtins.KeyError
'''
    raises, classes = violations(source, "wmrgen/planted.py")
    assert [(r[1], r[2], r[3]) for r in raises] == [("Fine.check", "ValueError", 13), ("Fine.check", "KeyError", 18)]
    assert classes == [("wmrgen/planted.py", "Local", 5)]
    # errors.py itself defines the tree
    assert violations(source, ERRORS_FILE)[1] == []


def test_every_raise_of_a_builtin_exception_is_allowed_with_its_reason():
    raises, _ = _all()
    found: dict[tuple[str, str, str], list[int]] = {}
    for path, where, name, line in raises:
        found.setdefault((path, where, name), []).append(line)
    unlisted = [f"{k[0]}:{lines[0]} ({k[1]}): raise {k[2]}" for k, lines in sorted(found.items()) if k not in ALLOWED]
    assert not unlisted, "raise a class of wmrgen/base/errors.py instead (or list it in ALLOWED with its reason):\n" \
        + "\n".join(unlisted)
    counts = {k: len(v) for k, v in found.items() if k in ALLOWED}
    assert counts == {k: n for k, (n, _) in ALLOWED.items()}, "ALLOWED does not match the code"
    assert all(reason for _, reason in ALLOWED.values())


def test_no_exception_class_outside_the_tree():
    _, classes = _all()
    assert {(p, c) for p, c, _ in classes} == set(ALLOWED_CLASSES), \
        "define exception classes in wmrgen/base/errors.py"


def test_the_tree_has_one_root_and_its_docstring_draws_every_class():
    for name in TREE:
        cls = getattr(errors, name)
        assert issubclass(cls, (errors.WmrgenError, errors.WmrgenWarning)), name
        assert f" {name} " in errors.__doc__ or f"{name}\n" in errors.__doc__, f"{name} is not in the drawn tree"
        assert inspect.getdoc(cls), name


def test_the_classes_keep_their_built_in_bases():
    """Callers that caught the built-in exception before the tree still catch it."""
    from wmrgen.sweep import ContractError, SweepError, SweepRepairWarning
    from wmrgen.sweep.worker import WorkerMismatch
    assert ContractError is errors.ContractError and SweepRepairWarning is errors.SweepRepairWarning
    assert issubclass(ContractError, RuntimeError) and issubclass(WorkerMismatch, RuntimeError)
    assert issubclass(ContractError, SweepError) and issubclass(WorkerMismatch, SweepError)
    assert issubclass(errors.CodegenError, NotImplementedError)


def test_an_untranslatable_function_names_itself_and_the_operation():
    x = ca.SX.sym("x", 1)
    f = ca.Function("f", [x], [ca.erf(x)])
    with pytest.raises(errors.CodegenError, match=r"^wheel_force: the CasADi operation ERF has no C translation$"):
        c_emit.translate(f, "wheel_force", "", c_emit.DOUBLE)
    g = ca.Function("g", [x], [x + float("inf")])
    with pytest.raises(errors.CodegenError, match=r"^g_fn: a non-finite constant inf"):
        c_emit.translate(g, "g_fn", "", c_emit.DOUBLE)
