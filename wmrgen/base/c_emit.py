"""Emit C99 from CasADi SX functions by walking their instruction lists.

Why not CasADi's own CodeGenerator: its float mode (casadi_real=float) still
prints double literals and calls sin/sqrt, so a "float" build silently
promotes to double.  This emitter writes each function as straight-line code
over scalar locals with literals and math calls of the chosen precision:
no heap, no static state, no work arrays to pass in.  Outputs are dense and
row-major.  Every file opens with a do-not-modify preamble.

translate_staged splits a function into a stage that depends on the parameters
only (<name>_prepare(p, c): the p-only values of the SX graph that the rest
needs) and a stage per state (<name>_eval(x, u, c)), for functions evaluated
many times with the same p.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Set
from dataclasses import dataclass, field

import casadi as ca

from .errors import CodegenError

OPS = {getattr(ca, k): k[3:] for k in dir(ca) if k.startswith("OP_")}
InputRef = Callable[[int, int], str]  # (input index, nonzero) -> the C expression that reads it


@dataclass(frozen=True)
class Precision:
    name: str  # "double", "float", or "generic" (one source for both: see GENERIC)
    ctype: str
    suffix: str  # function-name suffix
    literal_digits: int
    literal_suffix: str
    math_suffix: str  # "" for double, "f" for float

    def lit(self, value: float, where: str = "a generated function") -> str:
        """The C literal of value; where: the function it is for (named by the error)."""
        if value != value or value in (float("inf"), float("-inf")):
            raise CodegenError(f"{where}: a non-finite constant {value!r} (C has no literal for it)")
        if value == int(value) and abs(value) < 1e15:
            text = f"{int(value)}.0"
        else:
            text = f"{value:.{self.literal_digits}g}"
            if "e" not in text and "." not in text:
                text += ".0"
        if self is GENERIC:
            return f"WM_LIT({text})"
        return text + self.literal_suffix

    def fn(self, name: str) -> str:
        return f"WM_MATH({name})" if self is GENERIC else name + self.math_suffix

    def cname(self, prefix: str, name: str) -> str:
        """The C name of the generated function `name` (catalogue name) in this precision."""
        return f"WM_NAME({name})" if self is GENERIC else f"{prefix}_{name}{self.suffix}"


DOUBLE = Precision("double", "double", "", 17, "", "")
FLOAT = Precision("float", "float", "_f", 9, "F", "f")
# One source for both precisions: the type, literals, math functions and names are the macros
# WM_REAL, WM_LIT, WM_MATH and WM_NAME, which precision_macros() defines at the top of the file
# (double by default, float where <PREFIX>_FLOAT is defined).  Literals keep 17 digits: a float
# build rounds each once, from its decimal text, to the nearest float.
GENERIC = Precision("generic", "WM_REAL", "", 17, "", "")


def precision_macros(prefix: str) -> list[str]:
    """The block that makes a GENERIC source the double build, or the float build where
    <PREFIX>_FLOAT is defined (the _f.c wrapper defines it)."""
    flag = f"{prefix.upper()}_FLOAT"
    return [f"#ifdef {flag} /* the float build: float literals and math functions, names ending in _f */",
            "#define WM_REAL float",
            "#define WM_LIT(x) x##F",
            "#define WM_MATH(fn) fn##f",
            f"#define WM_NAME(name) {prefix}_##name##_f",
            "#else /* the double build */",
            "#define WM_REAL double",
            "#define WM_LIT(x) x",
            "#define WM_MATH(fn) fn",
            f"#define WM_NAME(name) {prefix}_##name",
            "#endif"]


PRECISION_UNDEFS = ["#undef WM_REAL", "#undef WM_LIT", "#undef WM_MATH", "#undef WM_NAME"]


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


def _math(template: str, prec: Precision, **kw: str) -> str:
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
    size_macros: dict[str, str] = field(default_factory=dict)  # argument name -> macro for its size


@dataclass
class Node:
    op: str
    args: tuple[int, ...]  # SSA ids, or (input index, nonzero) for INPUT
    const: float = 0.0


def _ssa(f: ca.Function) -> tuple[list[Node], list[tuple[int, int, int]]]:
    """Turn CasADi's register-reusing instruction list into SSA form.

    Returns (nodes, outputs) with outputs a list of (output index, nonzero, node id)."""
    nodes: list[Node] = []
    current: dict[int, int] = {}  # register -> SSA id
    outputs: list[tuple[int, int, int]] = []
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


def _check_io(f: ca.Function, name: str) -> list[tuple[int, int]]:
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense() or f.size2_in(i) != 1:
            raise CodegenError(f"{name}: input {f.name_in(i)} is not a dense column vector")
    shapes = []
    for i in range(f.n_out()):
        if not f.sparsity_out(i).is_dense():
            raise CodegenError(f"{name}: output {f.name_out(i)} is not dense")
        shapes.append((f.size1_out(i), f.size2_out(i)))
    return shapes


def _expression(name: str, n: Node, prec: Precision, input_ref: InputRef) -> tuple[str, bool]:
    """C expression of one SSA node; returns (text, counts as an operation)."""
    op, a = n.op, n.args
    r = prec.ctype

    def t(i: int) -> str:
        return f"t{i}"
    if op == "INPUT":
        return input_ref(a[0], a[1]), False
    if op == "CONST":
        return prec.lit(n.const, name), False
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
    elif op in ("AND", "OR"):  # CasADi's truth values are reals: the tests written out (-Wfloat-conversion)
        z = prec.lit(0.0)
        expr = f"({r})({t(a[0])} != {z} {COMPARE[op]} {t(a[1])} != {z})"
    elif op in COMPARE:
        expr = f"({r})({t(a[0])} {COMPARE[op]} {t(a[1])})"
    elif op == "NOT":
        expr = f"({r})({t(a[0])} == {prec.lit(0.0)})"
    elif op == "IF_ELSE_ZERO":
        expr = f"({t(a[0])} != {prec.lit(0.0)}) ? {t(a[1])} : {prec.lit(0.0)}"
    elif op == "SIGN":
        z = prec.lit(0.0)
        expr = (f"({t(a[0])} > {z}) ? {prec.lit(1.0)} : "
                f"(({t(a[0])} < {z}) ? {prec.lit(-1.0)} : {z})")
    else:
        raise CodegenError(f"{name}: the CasADi operation {op} has no C translation")
    return expr, True


def _needed(nodes: list[Node], roots: Iterable[int], stop: Set[int] = frozenset()) -> set[int]:
    """SSA ids the roots depend on (the roots included), not looking past `stop`."""
    seen: set[int] = set()
    stack = list(roots)
    while stack:
        i = stack.pop()
        if i in seen:
            continue
        seen.add(i)
        if i not in stop and nodes[i].op != "INPUT":
            stack.extend(nodes[i].args)
    return seen


def _body(name: str, nodes: list[Node], keep: set[int], prec: Precision, input_ref: InputRef,
          loads: dict[int, str] | None = None) -> tuple[list[str], int, set[int]]:
    """Straight-line C for the nodes in keep, in order; loads: SSA id -> C expression read instead."""
    body: list[str] = []
    n_ops = 0
    used: set[int] = set()
    for i, n in enumerate(nodes):
        if i not in keep:
            continue
        if loads and i in loads:
            expr, counted = loads[i], False
        else:
            if n.op == "INPUT":
                used.add(n.args[0])
            expr, counted = _expression(name, n, prec, input_ref)
        n_ops += counted
        body.append(f"const {prec.ctype} t{i} = {expr};")
    return body, n_ops, used


def _store(out_names: list[str], out_shapes: list[tuple[int, int]], out_index: int, nz: int, node: int) -> str:
    rows, cols = out_shapes[out_index]
    row, col = nz % rows, nz // rows  # CasADi stores column-major
    return f"{out_names[out_index]}[{row * cols + col}] = t{node};"


def translate(f: ca.Function, name: str, doc: str, prec: Precision) -> CFunction:
    """Translate one SX function into C: one const local per SSA value."""
    n_in, n_out = f.n_in(), f.n_out()
    in_names = [f.name_in(i) for i in range(n_in)]
    out_names = [f.name_out(i) for i in range(n_out)]
    in_sizes = [f.nnz_in(i) for i in range(n_in)]
    out_shapes = _check_io(f, name)
    nodes, outputs = _ssa(f)
    nodes, remap = _share_reciprocals(nodes)
    body, n_ops, used_inputs = _body(name, nodes, set(range(len(nodes))), prec,
                                     lambda k, nz: f"{in_names[k]}[{nz}]")
    for out_index, nz, node in outputs:
        body.append(_store(out_names, out_shapes, out_index, nz, remap[node]))
    unused = [in_names[i] for i in range(n_in) if i not in used_inputs]
    body = [f"(void){u};" for u in unused] + body
    return CFunction(name, doc, list(zip(in_names, in_sizes)), list(zip(out_names, out_shapes)), body,
                     len(nodes), n_ops)


@dataclass
class Staged:
    prepare: CFunction
    eval: CFunction
    n_constants: int  # NC: length of the constants array c
    n_hoisted: int  # operations moved into the prepare stage


def translate_staged(f: ca.Function, name: str, doc: str, prec: Precision, nc_macro: str,
                     stage_input: str = "p") -> Staged:
    """Split one SX function into a stage that depends on `stage_input` only and a stage for the rest.

    A node of the SX graph is hoisted if it depends on `stage_input` and on no other
    input (nodes that are constants stay in the evaluation stage).  The hoisted nodes
    that are used by a non-hoisted node or are outputs themselves form the constants
    array c (in graph order).  <name>_prepare(p, c) computes them; <name>_eval(..., c)
    computes the outputs from the other inputs and c, without p:
        f(x, u, p) == eval(x, u, prepare(p))
    with the same operations in the same order (equal up to the compiler's contraction
    of multiply-adds, which -O2 on x86-64 does not do)."""
    n_in, n_out = f.n_in(), f.n_out()
    in_names = [f.name_in(i) for i in range(n_in)]
    out_names = [f.name_out(i) for i in range(n_out)]
    in_sizes = [f.nnz_in(i) for i in range(n_in)]
    out_shapes = _check_io(f, name)
    k_stage = in_names.index(stage_input)
    nodes, outputs = _ssa(f)
    nodes, remap = _share_reciprocals(nodes)
    CONST_ONLY, STAGED, LATE = 0, 1, 2
    level = []
    for n in nodes:
        if n.op == "INPUT":
            level.append(STAGED if n.args[0] == k_stage else LATE)
        elif n.op == "CONST":
            level.append(CONST_ONLY)
        else:
            level.append(max((level[a] for a in n.args), default=CONST_ONLY))
    out_nodes = [remap[node] for _, _, node in outputs]
    frontier = set()
    for i, n in enumerate(nodes):
        if level[i] == LATE and n.op != "INPUT":
            frontier |= {a for a in n.args if level[a] == STAGED}
    frontier |= {i for i in out_nodes if level[i] == STAGED}
    order = sorted(frontier)
    slot = {i: k for k, i in enumerate(order)}
    nc = len(order)
    # prepare: the hoisted nodes the constants need
    keep_p = _needed(nodes, order)
    body_p, ops_p, used_p = _body(name, nodes, keep_p, prec, lambda k, nz: f"{in_names[k]}[{nz}]")
    body_p += [f"c[{slot[i]}] = t{i};" for i in order]
    if not used_p and nc:
        body_p = [f"(void){stage_input};"] + body_p
    if nc == 0:
        body_p = [f"(void){stage_input};", "(void)c;"]
    # eval: everything the outputs need, reading the constants instead of computing them
    keep_e = _needed(nodes, out_nodes, stop=frontier)
    eval_in = [k for k in range(n_in) if k != k_stage]
    body_e, ops_e, used_e = _body(name, nodes, keep_e, prec, lambda k, nz: f"{in_names[k]}[{nz}]",
                                  loads={i: f"c[{slot[i]}]" for i in order})
    for out_index, nz, node in outputs:
        body_e.append(_store(out_names, out_shapes, out_index, nz, remap[node]))
    unused = [in_names[k] for k in eval_in if k not in used_e] + ([] if nc else ["c"])
    body_e = [f"(void){u};" for u in unused] + body_e
    doc_p = (f"{doc}: stage 1 of 2, the part that depends on {stage_input} only.  Call once per "
             f"parameter set; pass c to {name}_eval.  c holds {nc_macro} = {nc} values")
    doc_e = (f"{doc}: stage 2 of 2, from c = {name}_prepare({stage_input}) and the other inputs "
             f"(per state: {ops_e} of the {ops_e + ops_p} operations; equals {name} with the same {stage_input})")
    size_c = (nc if nc else 1)
    prepare = CFunction(f"{name}_prepare", doc_p, [(stage_input, in_sizes[k_stage])], [("c", (size_c, 1))],
                        body_p, len(keep_p), ops_p, {"c": nc_macro})
    evaluate = CFunction(f"{name}_eval", doc_e, [(in_names[k], in_sizes[k]) for k in eval_in] + [("c", size_c)],
                         list(zip(out_names, out_shapes)), body_e, len(keep_e), ops_e, {"c": nc_macro})
    return Staged(prepare, evaluate, nc, ops_p)


def signature(prefix: str, fn: CFunction, prec: Precision) -> str:
    r = prec.ctype

    def size(n: str, k: int) -> str:
        return fn.size_macros.get(n, str(k))
    args = [f"const {r} {n}[{size(n, k)}]" for n, k in fn.inputs]
    args += [f"{r} {n}[{size(n, rows * cols)}]" for n, (rows, cols) in fn.outputs]
    return f"int {prec.cname(prefix, fn.name)}({', '.join(args)})"


def render_source(prefix: str, fns: list[CFunction], prec: Precision, preamble: str, header_name: str) -> str:
    """The functions' definitions.  A GENERIC source opens with the precision macros and
    undefines them at its end (so that several generated sources may share one translation unit)."""
    out = [preamble, f'#include "{header_name}"', "#include <math.h>", ""]
    if prec is GENERIC:
        out += [*precision_macros(prefix), ""]
    for fn in fns:
        out.append(f"/* {fn.name}: {fn.n_operations} operations, {fn.n_temporaries} temporaries */")
        out.append(signature(prefix, fn, prec))
        out.append("{")
        out += [f"    {line}" for line in fn.body]
        out += ["    return 0;", "}", ""]
    if prec is GENERIC:
        out += [*PRECISION_UNDEFS, ""]
    return "\n".join(out)


def render_header(prefix: str, guard: str, fns: list[CFunction], prec: Precision | tuple[Precision, ...],
                  preamble: str, defines: list[str], extra_doc: list[str]) -> str:
    """The declarations, in one precision or (a tuple) in several: one comment per function,
    then its prototype in each precision."""
    precs = prec if isinstance(prec, tuple) else (prec,)
    temps = precs[0].ctype if len(precs) == 1 else "/".join(p.ctype for p in precs)
    out = [preamble, f"#ifndef {guard}", f"#define {guard}", "", *defines, ""]
    out += [f"/* {line} */" if line else "" for line in extra_doc]
    out.append("")
    out += ["#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    for fn in fns:
        ins = ", ".join(f"{n}[{s}]" for n, s in fn.inputs)
        outs = ", ".join(f"{n}[{a}x{b}]" if b > 1 else f"{n}[{a}]" for n, (a, b) in fn.outputs)
        out += [f"/* {fn.doc}", f" * inputs: {ins}; outputs: {outs} (matrices dense, row-major).",
                f" * Work arrays: none; {fn.n_temporaries} {temps} temporaries on the stack, "
                f"{fn.n_operations} operations.  Returns 0. */",
                *(signature(prefix, fn, p) + ";" for p in precs), ""]
    out += ["#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {guard} */", ""]
    return "\n".join(out)
