"""Straight-line programs: the closed forms of the explicit dynamics.

An explicit right-hand side is kept as an ordered list of small assignments
(intermediate symbol = expression in inputs and earlier intermediates) plus
named outputs.  This is the structure the derivation exploits (body-frame
velocities, contact slip velocities, normal loads, a few small solves) and
it is what the emitters turn into CasADi graphs and C code.  Substituting the
assignments gives the full SymPy expression when one is wanted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp


class SafeSqrt(sp.Function):
    """sqrt(a) for a >= 0, but 1 at a == 0 exactly.

    Used only as the denominator of a Coulomb slip direction w/|w|: at zero slip
    velocity the direction (and the slip-mode friction) is then 0 instead of 0/0.
    The slip model is not valid there (the hybrid simulator switches to a stick
    mode first); this convention only guarantees that no NaN is ever produced.
    Emitted as sqrt(a + (a == 0)), whose derivative is also finite at a == 0.
    """

    nargs = 1

    def _eval_derivative(self, s):
        (a,) = self.args
        return sp.diff(a, s) / (2 * SafeSqrt(a))

    def _latex(self, printer):
        return r"\left\lVert %s \right\rVert" % printer._print(sp.sqrt(self.args[0]))

    def as_plain(self):
        return sp.sqrt(self.args[0])


class IsZero(sp.Function):
    """1 where the argument is exactly 0, else 0 (an indicator, not a regularization)."""

    nargs = 1

    def _eval_derivative(self, s):
        return sp.Integer(0)


class Sign(sp.Function):
    """sign(a) (0 at a == 0), kept unevaluated: SymPy's own sign() queries the
    assumptions of its argument, which on large arguments can take minutes."""

    nargs = 1

    def _eval_derivative(self, s):
        return sp.Integer(0)

    def _latex(self, printer):
        return r"\operatorname{sign}\left(%s\right)" % printer._print(self.args[0])


def plain(expr):
    """Replace SafeSqrt by sqrt (for symbolic comparison)."""
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(plain)
    return expr.replace(SafeSqrt, sp.sqrt) if isinstance(expr, sp.Basic) else expr


@dataclass
class Program:
    name: str
    doc: str
    inputs: dict[str, list[sp.Symbol]]
    steps: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    outputs: dict[str, sp.Matrix] = field(default_factory=dict)
    output_labels: dict[str, list[str]] = field(default_factory=dict)
    output_docs: dict[str, str] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)  # structured facts about the outputs (e.g. guard roles)
    _names: dict[str, int] = field(default_factory=dict, repr=False)

    def let(self, name: str, expr, real=True) -> sp.Symbol:
        """Append an assignment; constants and plain symbols are inlined."""
        expr = sp.sympify(expr)
        if expr.is_Atom:
            return expr
        base = f"_{self.name}_{name}"
        count = self._names.get(base, 0)
        self._names[base] = count + 1
        sym = sp.Symbol(base if count == 0 else f"{base}_{count}", real=real)
        self.steps.append((sym, expr))
        return sym

    def const(self, name: str, expr):
        """A parameter-only quantity, bound once (identical expressions share one step)."""
        expr = sp.sympify(expr)
        if expr.is_Atom:
            return expr
        cache = self.__dict__.setdefault("_consts", {})
        key = sp.factor(expr)
        if key not in cache:
            cache[key] = self.let(name, key)
        return cache[key]

    def collect_consts(self, name: str, expr, variables):
        """Write expr as sum(coefficient * monomial in ``variables``) with every
        parameter-only coefficient bound once by const()."""
        expr = sp.expand(expr)
        if expr == 0:
            return sp.Integer(0)
        poly = sp.Poly(expr, *variables)
        out = sp.Integer(0)
        for monom, coeff in sorted(poly.terms(), key=lambda t: t[0], reverse=True):
            term = sp.Integer(1)
            for v, k in zip(variables, monom):
                term *= v ** k
            out += self.const(f"{name}c", coeff) * term
        return out

    def output(self, name: str, value, labels=None, doc: str = ""):
        value = sp.Matrix(value)  # a list becomes a column; a Matrix keeps its shape
        self.outputs[name] = value
        if labels is None:
            labels = [f"{name}[{i}]" for i in range(len(value))]
        self.output_labels[name] = list(labels)
        self.output_docs[name] = doc

    def pruned(self, names=None) -> Program:
        """A copy keeping only the outputs ``names`` and the steps they need."""
        names = list(self.outputs) if names is None else list(names)
        needed = set()
        for n in names:
            needed |= self.outputs[n].free_symbols
        kept = []
        for sym, expr in reversed(self.steps):
            if sym in needed:
                kept.append((sym, expr))
                needed |= expr.free_symbols
        out = Program(self.name, self.doc, self.inputs, list(reversed(kept)), meta=dict(self.meta))
        for n in names:
            out.outputs[n] = self.outputs[n]
            out.output_labels[n] = self.output_labels[n]
            out.output_docs[n] = self.output_docs.get(n, "")
        return out

    def inputs_of(self, name: str) -> set[str]:
        """The inputs (by name) an output depends on, through the steps (no expansion); a
        symbol that is neither an input nor a step counts by its own name."""
        of = {s: {k} for k, syms in self.inputs.items() for s in syms}
        for sym, expr in self.steps:
            of[sym] = set().union(*(of.get(s, {s.name}) for s in expr.free_symbols))
        return set().union(*(of.get(s, {s.name}) for s in self.outputs[name].free_symbols))

    def substitution(self) -> dict:
        """Map each intermediate symbol to its full expression in the inputs."""
        full: dict = {}
        for sym, expr in self.steps:
            full[sym] = expr.xreplace(full)
        return full

    def expanded(self, name: str) -> sp.Matrix:
        return self.outputs[name].xreplace(self.substitution())

    def op_count(self) -> int:
        """Operations in the straight-line program (SymPy count_ops)."""
        total = sum(sp.count_ops(expr) for _, expr in self.steps)
        total += sum(sp.count_ops(e) for m in self.outputs.values() for e in m)
        return int(total)


def solve_small(prog: Program, name: str, A: sp.Matrix, rhs: sp.Matrix) -> sp.Matrix:
    """Solve A z = rhs for a small dense system as program steps (Gaussian
    elimination without pivoting over the symbolic entries; structural zeros
    are skipped).  The caller guarantees A is non-singular with non-zero
    leading minors, which holds for the positive-definite Schur complements
    met here."""
    n = A.shape[0]
    A = sp.Matrix(A)
    rhs = sp.Matrix(rhs)
    if n == 0:
        return sp.Matrix([])
    for k in range(n):
        pivot_inv = prog.let(f"{name}_piv{k}", 1 / A[k, k])
        for i in range(k + 1, n):
            if A[i, k] == 0:
                continue
            factor = prog.let(f"{name}_f{i}{k}", A[i, k] * pivot_inv)
            for j in range(k + 1, n):
                if A[k, j] != 0:
                    A[i, j] = prog.let(f"{name}_a{i}{j}_{k}", A[i, j] - factor * A[k, j])
            if rhs[k] != 0:
                rhs[i] = prog.let(f"{name}_b{i}_{k}", rhs[i] - factor * rhs[k])
            A[i, k] = 0
        A[k, k] = pivot_inv  # store the inverse pivot for back substitution
    z = [None] * n
    for k in reversed(range(n)):
        acc = rhs[k] - sum((A[k, j] * z[j] for j in range(k + 1, n) if A[k, j] != 0), sp.Integer(0))
        z[k] = prog.let(f"{name}_z{k}", acc * A[k, k])
    return sp.Matrix(z)


def _safe_sqrt_numpy(a):
    import numpy as np
    a = np.asarray(a, dtype=float)
    return np.sqrt(a + (a == 0))


def _safe_sqrt_math(a):
    import math
    return math.sqrt(a + (a == 0))


def lambdify_program(prog: Program, outputs=None, module: str = "numpy"):
    """A plain-Python/numpy function of the program's inputs (flattened, in input
    order) returning the chosen outputs, evaluated step by step (SymPy lambdify
    with the program's assignments as its common subexpressions)."""
    outputs = list(prog.outputs) if outputs is None else list(outputs)
    pruned = prog.pruned(outputs)
    args = [s for syms in prog.inputs.values() for s in syms]
    exprs = [list(pruned.outputs[o]) for o in outputs]
    safe = _safe_sqrt_numpy if module == "numpy" else _safe_sqrt_math
    mods = [{"SafeSqrt": safe, "IsZero": lambda a: 1.0 * (a == 0), "Sign": _sign}, module]
    fn = sp.lambdify(args, exprs, modules=mods, cse=lambda e: (pruned.steps, e))
    shapes = [pruned.outputs[o].shape for o in outputs]

    def call(*values):
        raw = fn(*values)
        return [_shaped(r, shape) for r, shape in zip(raw, shapes)]
    return call


def _sign(a):
    return (a > 0) * 1.0 - (a < 0) * 1.0


def _shaped(values, shape):
    import numpy as np
    arr = np.array(values, dtype=float)
    return arr.reshape(shape) if shape[1] > 1 else arr.reshape(shape[0])
