"""The expression language of a model file's structure fields: a number, a parameter name,
or arithmetic on them (``"-d"``, ``"0.5 * b"``, ``"sqrt(b**2 + d**2)"``), parsed into a small
tree and evaluated at the parameters' numbers.  Pure Python."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ModelFileError

Tree = tuple[Any, ...]  # ("num", v) | ("par", name) | ("neg", t) | (op, a, b) for op in + - * / ** | ("sqrt", t)
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_FUNCS = ("sqrt",)


@dataclass(frozen=True)
class Quantity:
    """A structure field's value: an expression in the parameters (as written, and parsed)."""

    text: str
    tree: Tree

    def names(self) -> set[str]:
        return tree_names(self.tree)

    def value(self, params: dict[str, float]) -> float:
        return _evaluate(self.tree, params)

    @property
    def parameter(self) -> str | None:
        """The parameter's name if the quantity is exactly one parameter."""
        return self.tree[1] if self.tree[0] == "par" else None


def tree_names(t: Tree) -> set[str]:
    if t[0] == "par":
        return {t[1]}
    if t[0] == "num":
        return set()
    return set().union(*(tree_names(a) for a in t[1:] if isinstance(a, tuple)))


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
