"""Emit C99 from a CasADi MX function that calls other generated functions.

The hybrid automaton's ``select`` (derive/hybrid/functions.py) is an MX graph whose
heavy parts are calls of generated SX functions (slip velocities, the velocity reset,
each mode's crossing values and right-hand side).  Inlining them would multiply the
code size by the number of modes; here each call becomes a call of the function's own
generated C (``<prefix>_<name><suffix>``), and the glue -- comparisons, if-else, index
picks, concatenations -- becomes straight-line C over scalar constants (SSA: one
``const`` local per computed value; picks and concatenations only rename), so the
compiler keeps the glue in registers.  A call's vector arguments are gathered into a
small local array just before it.

Supported: INPUT, OUTPUT, CONST, CALL, GETNONZEROS, VERTCAT and the elementwise
operations below, on dense vectors (a scalar operand is broadcast).  Anything else
raises CodegenError (a NotImplementedError) naming the operation, so a new construct in the graph
cannot be emitted wrongly.
"""

from __future__ import annotations

import collections
import re

import casadi as ca

from wmrgen.base.c_emit import CFunction, Precision
from wmrgen.base.errors import CodegenError

OPS = {getattr(ca, k): k[3:] for k in dir(ca) if k.startswith("OP_")}
UNARY = {"NEG": "-{a}", "SQ": "{a} * {a}", "TWICE": "{a} + {a}", "INV": "{one} / {a}",
         "SQRT": "@sqrt({a})", "FABS": "@fabs({a})", "SIN": "@sin({a})", "COS": "@cos({a})",
         "NOT": "({r})({a} == {zero})"}
BINARY = {"ADD": "{a} + {b}", "SUB": "{a} - {b}", "MUL": "{a} * {b}", "DIV": "{a} / {b}",
          "LT": "({r})({a} < {b})", "LE": "({r})({a} <= {b})", "EQ": "({r})({a} == {b})",
          "NE": "({r})({a} != {b})", "AND": "({r})({a} != {zero} && {b} != {zero})",
          "OR": "({r})({a} != {zero} || {b} != {zero})",
          "FMIN": "@fmin({a}, {b})", "FMAX": "@fmax({a}, {b})", "IF_ELSE_ZERO": "({a} != {zero}) ? {b} : {zero}",
          "COPYSIGN": "@copysign({a}, {b})"}
MATH = ("sqrt", "fabs", "sin", "cos", "fmin", "fmax", "copysign")


def translate_mx(f: ca.Function, name: str, doc: str, prec: Precision, prefix: str,
                 callees: dict[str, CFunction]) -> CFunction:
    """One MX function as C calling the generated C functions of its callees (looked up
    by their catalogue names in ``callees``)."""
    r = prec.ctype
    in_names = [f.name_in(i) for i in range(f.n_in())]
    out_names = [f.name_out(i) for i in range(f.n_out())]
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense() or f.size2_in(i) != 1:
            raise CodegenError(f"{name}: input {in_names[i]} is not a dense column vector")

    def math(text: str) -> str:
        for m in MATH:
            text = text.replace(f"@{m}", prec.fn(m))
        return text

    val: dict[int, list[str]] = {}  # work register -> the C expression of each of its values
    body: list[str] = []
    n_ops, n_temps = 0, 0
    for k in range(f.n_instructions()):
        op = OPS[f.instruction_id(k)]
        ins, outs = list(f.instruction_input(k)), list(f.instruction_output(k))
        mx = f.instruction_MX(k)
        if op == "INPUT":
            info = mx.info()
            val[outs[0]] = [f"{in_names[info['ind']]}[{info['offset'] + i}]" for i in range(mx.sparsity().nnz())]
        elif op == "OUTPUT":
            info = mx.info()
            body += [f"{out_names[info['ind']]}[{info['offset'] + i}] = {v};" for i, v in enumerate(val[ins[0]])]
        elif op == "CONST":
            if not mx.sparsity().is_dense():
                raise CodegenError(f"{name}: a sparse constant (only dense ones have a C translation)")
            val[outs[0]] = [prec.lit(float(v), name) for v in ca.evalf(mx).nonzeros()]
        elif op == "GETNONZEROS":
            info = mx.info()
            if "slice" in info:
                sl = info["slice"]
                idx = list(range(sl["start"], sl["stop"], sl["step"]))
            elif "nz" in info:
                idx = list(info["nz"])
            else:
                raise CodegenError(f"{name}: GETNONZEROS with neither a slice nor indices ({info})")
            src = val[ins[0]]
            val[outs[0]] = [src[j] for j in idx]
        elif op == "VERTCAT":
            val[outs[0]] = [v for a in ins for v in val[a]]
        elif op == "CALL":
            callee = mx.which_function()
            cfn = callees.get(callee.name())
            if cfn is None:
                raise CodegenError(f"{name}: calls {callee.name()}, which has no generated C function")
            args = []
            for j in range(callee.n_in()):
                vals = val[ins[j]]
                whole = _whole_array(vals)
                if whole is not None:  # an input or an earlier call's output, as it is
                    args.append(whole)
                    continue
                arr = f"a{k}_{j}"
                body.append(f"const {r} {arr}[{len(vals)}] = {{{', '.join(vals)}}};")
                args.append(arr)
            for j in range(callee.n_out()):
                arr = f"o{k}_{j}"
                body.append(f"{r} {arr}[{max(callee.nnz_out(j), 1)}];")
                args.append(arr)
                n_temps += callee.nnz_out(j)
            body.append(f"(void){prec.cname(prefix, cfn.name)}({', '.join(args)});")
            for j, o in enumerate(outs):
                if o >= 0:
                    val[o] = [f"o{k}_{j}[{i}]" for i in range(callee.nnz_out(j))]
            n_ops += 1
        elif op in UNARY or op in BINARY:
            if not mx.sparsity().is_dense():
                raise CodegenError(f"{name}: {op} on a sparse value (only dense ones have a C translation)")
            n = mx.sparsity().nnz()
            srcs = [val[a] for a in ins]
            tmpl = UNARY.get(op) or BINARY[op]
            names = []
            for i in range(n):
                refs = [s[i] if len(s) > 1 else s[0] for s in srcs]
                expr = math(tmpl.format(a=_paren(refs[0]), b=_paren(refs[1]) if len(refs) > 1 else "", r=r,
                                        one=prec.lit(1.0), zero=prec.lit(0.0)))
                if op == "IF_ELSE_ZERO" and refs[1] == prec.lit(0.0):
                    names.append(refs[1])  # c ? 0 : 0 is the literal (cppcheck's duplicateValueTernary)
                    continue
                t = f"t{k}_{i}"
                body.append(f"const {r} {t} = {expr};")
                names.append(t)
            val[outs[0]] = names
            n_ops += n
            n_temps += n
        else:
            raise CodegenError(f"{name}: the CasADi MX operation {op} has no C translation")
    body = _drop_unused(body, r)
    text = "\n".join(body)
    body = [f"(void){n};" for n in in_names if f"{n}[" not in text] + body
    shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
    return CFunction(name, doc, [(in_names[i], f.nnz_in(i)) for i in range(f.n_in())], list(zip(out_names, shapes)),
                     body, n_temps, n_ops)


def _whole_array(vals: list[str]) -> str | None:
    """The array name if vals are its elements 0..n-1 in order (so it can be passed as it is)."""
    if not vals or "[" not in vals[0]:
        return None
    base = vals[0].split("[", 1)[0]
    return base if vals == [f"{base}[{i}]" for i in range(len(vals))] else None


def _paren(expr: str) -> str:
    """Parenthesize an operand unless it is a plain name, array element or literal."""
    simple = expr.replace("_", "").replace("[", "").replace("]", "").replace(".", "").replace("-", "", 1)
    return expr if simple.isalnum() and not expr.startswith("-") else f"({expr})"


def _drop_unused(body: list[str], r: str) -> list[str]:
    """Without the temporaries nothing reads (a condition whose if-else folded to a literal
    zero): they are pure expressions."""
    decl = re.compile(rf"^const {r} (t\d+_\d+) = ")
    while True:
        words = collections.Counter(w for line in body for w in re.findall(r"\bt\d+_\d+\b", line))
        keep = [line for line in body if not ((m := decl.match(line)) and words[m.group(1)] == 1)]
        if len(keep) == len(body):
            return body
        body = keep
