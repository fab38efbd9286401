"""Emit C99 from CasADi SX functions by walking their instruction lists.

Why not CasADi's own CodeGenerator: its float mode (casadi_real=float) still
prints double literals and calls sin/sqrt, so a "float" build silently
promotes to double.  This emitter writes each function as straight-line code
over scalar locals with literals and math calls of the chosen precision:
no heap, no static state, no work arrays to pass in.  Outputs are dense and
row-major.  Every file opens with a do-not-modify preamble.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

OPS = {getattr(ca, k): k[3:] for k in dir(ca) if k.startswith("OP_")}


@dataclass(frozen=True)
class Precision:
    name: str  # "double" or "float"
    ctype: str
    suffix: str  # function-name suffix
    literal_digits: int
    literal_suffix: str
    math_suffix: str  # "" for double, "f" for float

    def lit(self, value: float) -> str:
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"non-finite constant {value!r} in a generated function")
        if value == int(value) and abs(value) < 1e15:
            text = f"{int(value)}.0"
        else:
            text = f"{value:.{self.literal_digits}g}"
            if "e" not in text and "." not in text:
                text += ".0"
        return text + self.literal_suffix

    def fn(self, name: str) -> str:
        return name + self.math_suffix


DOUBLE = Precision("double", "double", "", 17, "", "")
FLOAT = Precision("float", "float", "_f", 9, "F", "f")

UNARY = {
    "SQRT": "sqrt({a})", "SIN": "sin({a})", "COS": "cos({a})", "TAN": "tan({a})", "EXP": "exp({a})",
    "LOG": "log({a})", "FABS": "fabs({a})", "ATAN": "atan({a})", "ASIN": "asin({a})", "ACOS": "acos({a})",
    "TANH": "tanh({a})", "FLOOR": "floor({a})", "CEIL": "ceil({a})",
}
BINARY_FN = {"FMAX": "fmax({a}, {b})", "FMIN": "fmin({a}, {b})", "ATAN2": "atan2({a}, {b})",
             "POW": "pow({a}, {b})", "CONSTPOW": "pow({a}, {b})", "COPYSIGN": "copysign({a}, {b})",
             "HYPOT": "hypot({a}, {b})", "FMOD": "fmod({a}, {b})"}
BINARY_OP = {"ADD": "+", "SUB": "-", "MUL": "*", "DIV": "/"}
COMPARE = {"LT": "<", "LE": "<=", "EQ": "==", "NE": "!=", "AND": "&&", "OR": "||"}


def _math(template: str, prec: Precision, **kw) -> str:
    name, rest = template.split("(", 1)
    return f"{prec.fn(name)}({rest}".format(**kw)


@dataclass
class CFunction:
    name: str  # C name without model prefix and precision suffix
    doc: str
    inputs: list[tuple[str, int]]
    outputs: list[tuple[str, tuple[int, int]]]
    body: list[str]
    n_temporaries: int
    n_operations: int


@dataclass
class Node:
    op: str
    args: tuple  # SSA ids, or (input index, nonzero) for INPUT
    const: float = 0.0


def _ssa(f: ca.Function):
    """Turn CasADi's register-reusing instruction list into SSA form.

    Returns (nodes, outputs) with outputs a list of (output index, nonzero, node id)."""
    nodes: list[Node] = []
    current: dict[int, int] = {}  # register -> SSA id
    outputs = []
    for k in range(f.n_instructions()):
        op = OPS[f.instruction_id(k)]
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if op == "OUTPUT":
            outputs.append((outs[0], outs[1], current[ins[0]]))
            continue
        if op == "INPUT":
            node = Node(op, (ins[0], ins[1]))
        elif op == "CONST":
            node = Node(op, (), f.instruction_constant(k))
        else:
            arity = 1 if op in UNARY or op in ("NEG", "SQ", "TWICE", "INV", "NOT", "SIGN") else 2
            node = Node(op, tuple(current[i] for i in ins[:arity]))
        nodes.append(node)
        current[outs[0]] = len(nodes) - 1
    return nodes, outputs


def _share_reciprocals(nodes: list[Node]) -> tuple[list[Node], dict[int, int]]:
    """x/b, y/b, ... -> r = 1/b; x*r, y*r: one division per distinct denominator
    (division throughput, not arithmetic, bounds these functions)."""
    denominators: dict[int, int] = {}
    for n in nodes:
        if n.op == "DIV":
            denominators[n.args[1]] = denominators.get(n.args[1], 0) + 1
    shared = {d for d, count in denominators.items() if count > 1}
    out: list[Node] = []
    remap: dict[int, int] = {}
    recip: dict[int, int] = {}
    for i, n in enumerate(nodes):
        args = n.args if n.op == "INPUT" else tuple(remap[a] for a in n.args)
        if n.op == "DIV" and n.args[1] in shared:
            den = args[1]
            if den not in recip:
                out.append(Node("INV", (den,)))
                recip[den] = len(out) - 1
            out.append(Node("MUL", (args[0], recip[den])))
        else:
            out.append(Node(n.op, args, n.const))
        remap[i] = len(out) - 1
    return out, remap


def translate(f: ca.Function, name: str, doc: str, prec: Precision) -> CFunction:
    """Translate one SX function into C: one const local per SSA value."""
    n_in, n_out = f.n_in(), f.n_out()
    in_names = [f.name_in(i) for i in range(n_in)]
    out_names = [f.name_out(i) for i in range(n_out)]
    in_sizes = [f.nnz_in(i) for i in range(n_in)]
    for i in range(n_in):
        if not f.sparsity_in(i).is_dense() or f.size2_in(i) != 1:
            raise ValueError(f"{name}: input {in_names[i]} must be a dense column vector")
    out_shapes = []
    for i in range(n_out):
        if not f.sparsity_out(i).is_dense():
            raise ValueError(f"{name}: output {out_names[i]} must be dense")
        out_shapes.append((f.size1_out(i), f.size2_out(i)))
    nodes, outputs = _ssa(f)
    nodes, remap = _share_reciprocals(nodes)
    used_inputs = set()
    body, n_ops = [], 0
    r = prec.ctype
    t = lambda i: f"t{i}"  # noqa: E731
    for i, n in enumerate(nodes):
        op, a = n.op, n.args
        if op == "INPUT":
            used_inputs.add(a[0])
            expr = f"{in_names[a[0]]}[{a[1]}]"
        elif op == "CONST":
            expr = prec.lit(n.const)
        else:
            n_ops += 1
            if op in BINARY_OP:
                expr = f"{t(a[0])} {BINARY_OP[op]} {t(a[1])}"
            elif op == "NEG":
                expr = f"-{t(a[0])}"
            elif op == "SQ":
                expr = f"{t(a[0])} * {t(a[0])}"
            elif op == "TWICE":
                expr = f"{t(a[0])} + {t(a[0])}"
            elif op == "INV":
                expr = f"{prec.lit(1.0)} / {t(a[0])}"
            elif op in UNARY:
                expr = _math(UNARY[op], prec, a=t(a[0]))
            elif op in BINARY_FN:
                expr = _math(BINARY_FN[op], prec, a=t(a[0]), b=t(a[1]))
            elif op in COMPARE:
                expr = f"({r})({t(a[0])} {COMPARE[op]} {t(a[1])})"
            elif op == "NOT":
                expr = f"({r})(!{t(a[0])})"
            elif op == "IF_ELSE_ZERO":
                expr = f"{t(a[0])} ? {t(a[1])} : {prec.lit(0.0)}"
            elif op == "SIGN":
                z = prec.lit(0.0)
                expr = (f"({t(a[0])} > {z}) ? {prec.lit(1.0)} : "
                        f"(({t(a[0])} < {z}) ? {prec.lit(-1.0)} : {z})")
            else:
                raise NotImplementedError(f"{name}: CasADi operation {op} has no C translation")
        body.append(f"const {r} {t(i)} = {expr};")
    for out_index, nz, node in outputs:
        rows, cols = out_shapes[out_index]
        row, col = nz % rows, nz // rows  # CasADi stores column-major
        body.append(f"{out_names[out_index]}[{row * cols + col}] = {t(remap[node])};")
    unused = [in_names[i] for i in range(n_in) if i not in used_inputs]
    body = [f"(void){u};" for u in unused] + body
    return CFunction(name, doc, list(zip(in_names, in_sizes)), list(zip(out_names, out_shapes)), body,
                     len(nodes), n_ops)


def signature(prefix: str, fn: CFunction, prec: Precision) -> str:
    r = prec.ctype
    args = [f"const {r} {n}[{size}]" for n, size in fn.inputs]
    args += [f"{r} {n}[{rows * cols}]" for n, (rows, cols) in fn.outputs]
    return f"int {prefix}_{fn.name}{prec.suffix}({', '.join(args)})"


def render_source(prefix: str, fns: list[CFunction], prec: Precision, preamble: str, header_name: str) -> str:
    out = [preamble, f'#include "{header_name}"', "#include <math.h>", ""]
    for fn in fns:
        out.append(f"/* {fn.name}: {fn.n_operations} operations, {fn.n_temporaries} temporaries */")
        out.append(signature(prefix, fn, prec))
        out.append("{")
        out += [f"    {line}" for line in fn.body]
        out += ["    return 0;", "}", ""]
    return "\n".join(out)


def render_header(prefix: str, guard: str, fns: list[CFunction], prec: Precision, preamble: str,
                  defines: list[str], extra_doc: list[str]) -> str:
    out = [preamble, f"#ifndef {guard}", f"#define {guard}", "", *defines, ""]
    out += [f"/* {line} */" if line else "" for line in extra_doc]
    out.append("")
    out += ["#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    for fn in fns:
        ins = ", ".join(f"{n}[{s}]" for n, s in fn.inputs)
        outs = ", ".join(f"{n}[{a}x{b}]" if b > 1 else f"{n}[{a}]" for n, (a, b) in fn.outputs)
        out += [f"/* {fn.doc}", f" * inputs: {ins}; outputs: {outs} (matrices dense, row-major).",
                f" * Work arrays: none; {fn.n_temporaries} {prec.ctype} temporaries on the stack, "
                f"{fn.n_operations} operations.  Returns 0. */", signature(prefix, fn, prec) + ";", ""]
    out += ["#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {guard} */", ""]
    return "\n".join(out)
