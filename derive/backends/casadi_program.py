"""Turn derived SymPy programs into CasADi SX functions.

The conversion walks each expression tree once (memoized on the SymPy node),
so shared subexpressions become shared SX nodes.  Argument order follows
SymPy's canonical ordering, which makes the resulting graphs -- and the files
saved from them -- reproducible.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from wmrgen.base.errors import CodegenError

from ..program import IsZero, Program, SafeSqrt, Sign


class Converter:
    def __init__(self, env: dict):
        self.env = dict(env)  # SymPy symbol -> SX
        self.memo: dict = {}

    def __call__(self, expr):
        expr = sp.sympify(expr)
        hit = self.memo.get(expr)
        if hit is not None:
            return hit
        out = self._convert(expr)
        self.memo[expr] = out
        return out

    def reciprocal(self, base):
        """1/base, computed once per distinct base."""
        key = ("reciprocal", base)
        hit = self.memo.get(key)
        if hit is None:
            hit = 1 / self(base)
            self.memo[key] = hit
        return hit

    def _convert(self, e):
        if e.is_Symbol:
            if e not in self.env:
                raise CodegenError(f"the symbol {e} is neither an input nor an earlier assignment")
            return self.env[e]
        if e.is_Number:
            return ca.SX(float(e))
        if e is sp.true:
            return ca.SX(1.0)
        if e is sp.false:
            return ca.SX(0.0)
        if isinstance(e, sp.Add):
            terms = [self(a) for a in e.args]
            out = terms[0]
            for t in terms[1:]:
                out = out + t
            return out
        if isinstance(e, sp.Mul):
            # A product: numeric coefficient times factors; a negative integer power
            # uses the (shared) reciprocal of its base, so that every distinct
            # denominator costs one division however often it appears.
            coeff, factors = e.as_coeff_mul()
            out = None
            for a in factors:
                t = self(a)
                out = t if out is None else out * t
            if coeff != 1:
                c = ca.SX(float(coeff))
                out = c if out is None else c * out
            return out
        if isinstance(e, sp.Pow):
            base, ex = e.args
            if ex.is_Integer:
                n = int(ex)
                b = self.reciprocal(base) if n < 0 else self(base)
                n = abs(n)
                if n == 1:
                    return b
                if n == 2:
                    return b * b
                out = b
                for _ in range(n - 1):
                    out = out * b
                return out
            if ex == sp.Rational(1, 2):
                return ca.sqrt(self(base))
            if ex == sp.Rational(-1, 2):
                return self.reciprocal(sp.sqrt(base))
            return ca.power(self(base), self(ex))
        if isinstance(e, SafeSqrt):
            a = self(e.args[0])
            return ca.sqrt(a + (a == 0))
        if isinstance(e, IsZero):
            return self(e.args[0]) == 0
        if isinstance(e, sp.sin):
            return ca.sin(self(e.args[0]))
        if isinstance(e, sp.cos):
            return ca.cos(self(e.args[0]))
        if isinstance(e, sp.atan):
            return ca.atan(self(e.args[0]))
        if isinstance(e, sp.Abs):
            return ca.fabs(self(e.args[0]))
        if isinstance(e, (sp.sign, Sign)):
            return ca.sign(self(e.args[0]))
        if isinstance(e, sp.Max):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.fmax(out, a)
            return out
        if isinstance(e, sp.Min):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.fmin(out, a)
            return out
        if isinstance(e, sp.Piecewise):
            out = None
            for value, cond in reversed(e.args):
                v = self(value)
                out = v if (out is None or cond is sp.true) else ca.if_else(self(cond), v, out)
            return out
        if isinstance(e, sp.And):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.logic_and(out, a)
            return out
        if isinstance(e, sp.Or):
            args = [self(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = ca.logic_or(out, a)
            return out
        if isinstance(e, sp.Not):
            return ca.logic_not(self(e.args[0]))
        if isinstance(e, sp.StrictGreaterThan):
            return self(e.lhs) > self(e.rhs)
        if isinstance(e, sp.GreaterThan):
            return self(e.lhs) >= self(e.rhs)
        if isinstance(e, sp.StrictLessThan):
            return self(e.lhs) < self(e.rhs)
        if isinstance(e, sp.LessThan):
            return self(e.lhs) <= self(e.rhs)
        if isinstance(e, sp.Equality):
            return self(e.lhs) == self(e.rhs)
        raise CodegenError(f"{type(e).__name__} has no CasADi translation: {e}")


def program_function(prog: Program, name: str, outputs=None, extra_outputs=None) -> ca.Function:
    """A CasADi SX Function of the program's inputs returning the chosen outputs.

    extra_outputs: {name: callable(dict_of_SX_outputs, dict_of_SX_inputs) -> SX}
    for outputs built with CasADi itself (e.g. Jacobians by automatic differentiation).
    """
    outputs = list(prog.outputs) if outputs is None else list(outputs)
    sx_in = {k: ca.SX.sym(k, len(v)) for k, v in prog.inputs.items()}
    env = {}
    for k, syms in prog.inputs.items():
        for i, s in enumerate(syms):
            env[s] = sx_in[k][i]
    conv = Converter(env)
    needed = prog.pruned(outputs) if extra_outputs is None else prog
    sx_out = {}
    try:
        for sym, expr in needed.steps:
            conv.env[sym] = conv(expr)
        for o in (list(prog.outputs) if extra_outputs else outputs):
            mat = prog.outputs[o]
            sx_out[o] = ca.vertcat(*[ca.horzcat(*[conv(mat[i, j]) for j in range(mat.shape[1])])
                                     for i in range(mat.shape[0])])
    except CodegenError as exc:  # the Converter's message, with the function it was building
        raise CodegenError(f"{name}: {exc}") from None
    result = {o: sx_out[o] for o in outputs}
    for o, make in (extra_outputs or {}).items():
        result[o] = make(sx_out, sx_in)
    names_in = list(sx_in)
    names_out = list(result)
    return ca.Function(name, [sx_in[k] for k in names_in], [ca.densify(result[k]) for k in names_out],
                       names_in, names_out, {"cse": True})
