#!/usr/bin/env python3
"""Time per call of the generated dynamics: C vs. SymPy lambdify vs. CasADi from Python.

A benchmark script, not a test: it prints numbers and asserts nothing about them.  It
exits non-zero where its output would be stale against the generated code: a row's C
function missing from the manifest (exit 2, before any timing), or an implementation
that disagrees with CasADi (exit 1, after the table).

For one model (default: paper) it times, side by side in one run, the rows of
benchmarks/function_table.py (build_rows, from the model's manifest):

  * each mode's outputs                      <prefix>_{slip,noslip}_outputs (forces, loads,
                                             slip velocities, switching functions, power;
                                             noslip's also the constraint forces)
  * where the core takes the closed forms    <prefix>_{slip,noslip}_rhs; "no-slip with its
    (manifest structured.core_rhs)           constraint forces" <prefix>_<mode>_rhs_cf of
                                             each sticking mode (xdot and the constraint
                                             forces in one pass), the old route
                                             <prefix>_noslip_rhs followed by
                                             <prefix>_noslip_outputs in one loop, and the
                                             two stages of rhs_cf: _prepare(p, c) (once per
                                             parameter set) and _eval (per state)
  * the smooth variant                       <prefix>_slip_smooth_rhs and its Jacobian blocks
                                             <prefix>_slip_smooth_jac_{x,u,p,eps}, the only
                                             Jacobians in C (a mode's come from the
                                             structured kernel at run time: see
                                             bench_structured.py); jac_p in two stages;
                                             jac_x + jac_u + jac_p as Model.linearize needs
                                             them

in these implementations:

  C      the generated double-precision C (generated/<model>/c/<prefix>.c),
         compiled with `gcc -O2` and, as an extra column, `gcc -O3 -march=native`;
         also the generated float build (<prefix>_f.c, `gcc -O2`).  Timed by a C
         harness (benchmarks/harness/functions.c.in) written to a temporary directory.
  (a)    numpy code from sympy.lambdify of the same straight-line programs, via
         derive.program.lambdify_program (the path the tests use), called once
         per evaluation with Python-float scalars (27 for x, u, p; 28 with the
         smooth variant's eps), as a user would call it.
         An extra column uses the same code with the `math` module instead of
         numpy.  There is no lambdify path for Jacobians in derive/, so this
         script differentiates the program step by step (forward-mode chain
         rule in SymPy, see jacobian_program) and lambdifies the result.
  (b)    the CasADi Function loaded from generated/<model>/casadi/*.casadi (via
         wmrgen.Model.function, which checks it against the manifest), called
         from Python with numpy arrays: f(x, u, p) (and eps).  For one Jacobian
         block the function is cut out of slip_smooth_jacobian.casadi exactly as
         derive/ builds the C function of that block (one output, cse=True); for
         an rhs_cf, one function combining <mode>_rhs and <mode>_constraint_forces
         (cse=True).  An extra column passes casadi.DM arguments converted
         beforehand: on this CasADi, converting the numpy arrays costs more
         than the call.  The two-stage functions exist in C only: '-' in (a), (b).

Before timing, every implementation is evaluated at a few of the benchmark
inputs and compared with CasADi, so a stale generated/ (derive/ changed since
`wmrgen derive`) or a wrongly wired harness shows up (and the exit status is 1).

The table is printed in the format tests/test_benchmark_tables.py reads back from
benchmarks/README.md (benchmarks/function_table.py): the model, date and machine
lines, then the table.

Usage:
    python3 benchmarks/bench_functions.py            # full run (a few minutes, one core)
    python3 benchmarks/bench_functions.py --quick    # short smoke run (about 20 s; noisy)
    python3 benchmarks/bench_functions.py --model unequal_wheels
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402
from function_table import Row, build_rows, header_lines, report  # noqa: E402
from machine import machine_info as base_machine_info  # noqa: E402

import wmrgen  # noqa: E402
from derive.pipeline import derive_model  # noqa: E402
from derive.program import Program, lambdify_program  # noqa: E402
from wmrgen.base.reader import load_model  # noqa: E402

RING = 64  # distinct random inputs cycled through by every timing loop (power of 2)
N_CHECK = 8  # of which this many are used to cross-check the implementations


# --- inputs -------------------------------------------------------------------

def sample_inputs(model: wmrgen.Model, n: int, seed: int = 1) -> list[dict[str, np.ndarray]]:
    """n random inputs {"x", "u", "p", "eps"} with valid parameters (the defaults perturbed by
    up to 30 %, friction drawn from [0.05, 1], rejected if Model.check_parameters refuses
    them), as in tests/test_c_code.py.  Every output is finite there.  eps [m/s], the smooth
    variant's regularization speed, is drawn from [0.005, 0.05] (the smooth model's default
    is 0.01) by a generator of its own, so that x, u and p are those of earlier runs."""
    rng = np.random.default_rng(seed)
    base = model.parameters()
    pts = []
    while len(pts) < n:
        p = base * (1 + 0.3 * rng.uniform(-1, 1, size=base.size))
        for k, name in enumerate(model.parameter_names):
            if name.startswith("mu"):
                p[k] = rng.uniform(0.05, 1.0)
        try:
            model.check_parameters(p)
        except wmrgen.InputError:
            continue
        pts.append((rng.normal(size=len(model.state_labels)) * 2, rng.normal(size=len(model.input_labels)) * 4, p))
    eps = np.random.default_rng(seed + 1).uniform(0.005, 0.05, size=n)
    return [{"x": x, "u": u, "p": p, "eps": np.array([e])} for (x, u, p), e in zip(pts, eps)]


def scalar_args(inputs: list[dict[str, np.ndarray]], names: list[str]) -> list[tuple[float, ...]]:
    """(a)'s arguments: the named inputs as one tuple of Python floats per ring input."""
    return [tuple(np.concatenate([inp[k] for k in names]).tolist()) for inp in inputs]


def casadi_args(inputs: list[dict[str, np.ndarray]], f: ca.Function, dm: bool = False) -> list[tuple]:
    """(b)'s arguments for f: its inputs by name, numpy arrays (or casadi.DM, converted here)."""
    names = [f.name_in(k) for k in range(f.n_in())]
    return [tuple(ca.DM(inp[k]) if dm else inp[k] for k in names) for inp in inputs]


# --- (a) SymPy lambdify ---------------------------------------------------------

def jacobian_program(prog: Program, wrt=("x", "u", "p")) -> Program:
    """A Program whose outputs df_d<k> are the Jacobians of prog's xdot with
    respect to the inputs ``wrt``, by the chain rule through prog's steps:
    for each step s = e(a_1, ..., a_m), ds/dv = sum_j de/da_j * da_j/dv.
    Every partial and every nonzero derivative becomes a step of its own, so the
    result stays a straight-line program (no expression swell).  The derivative
    of sign() (a DiracDelta) is taken as 0, as CasADi does."""
    base = prog.pruned(["xdot"])
    out = Program(prog.name + "_jac", "Jacobians of " + prog.name, prog.inputs, list(base.steps))
    variables = [s for k in wrt for s in prog.inputs[k]]
    deriv: dict[sp.Symbol, dict[sp.Symbol, sp.Expr]] = {v: {v: sp.Integer(1)} for v in variables}

    def d(expr) -> dict:
        """{v: d expr/dv} (nonzero entries), partials bound as steps."""
        acc: dict = {}
        for a in sorted(expr.free_symbols, key=str):
            if a not in deriv:
                continue  # an input that is not differentiated (none here) or a constant
            partial = sp.diff(expr, a).replace(sp.DiracDelta, lambda *args: sp.Integer(0))
            if partial == 0:
                continue
            partial = out.let("dp", partial)
            for v, dav in deriv[a].items():
                acc[v] = acc.get(v, sp.Integer(0)) + partial * dav
        return {v: e for v, e in acc.items() if e != 0}

    for sym, expr in base.steps:
        deriv[sym] = {v: out.let("d", e) for v, e in d(expr).items()}
    xdot = prog.outputs["xdot"]
    rows = [d(e) for e in xdot]
    for k in wrt:
        cols = prog.inputs[k]
        J = sp.Matrix(len(rows), len(cols), lambda i, j, cols=cols: rows[i].get(cols[j], sp.Integer(0)))
        out.output(f"df_d{k}", J)
    return out


class Lambdified:
    """(a): the numpy (and math) functions of every Part, built once."""

    def __init__(self, spec_path: Path):
        self.derivation = derive_model(load_model(spec_path), with_check=False)
        self.jac_programs: dict[str, Program] = {}
        self.cache: dict = {}

    def program(self, part_mode: str, jacobian: bool) -> Program:
        prog = self.derivation.programs[part_mode]
        if not jacobian:
            return prog
        if part_mode not in self.jac_programs:
            # every input but the constants of a stage: the smooth variant's eps too (its jac_eps)
            wrt = tuple(k for k in ("x", "u", "p", "eps") if k in prog.inputs)
            self.jac_programs[part_mode] = jacobian_program(prog, wrt)
        return self.jac_programs[part_mode]

    def function(self, mode: str, outputs: list[str], jacobian: bool, module: str):
        key = (mode, tuple(outputs), jacobian, module)
        if key not in self.cache:
            self.cache[key] = lambdify_program(self.program(mode, jacobian), outputs, module=module)
        return self.cache[key]


# --- (b) CasADi ------------------------------------------------------------------

def casadi_function(model: wmrgen.Model, refs) -> ca.Function:
    """The CasADi function with the outputs ``refs`` ((file, output) pairs): a
    generated function as saved if refs are all its outputs in order, else a
    function of the same SX graphs restricted to (or combining) them, built like
    derive/pipeline.py builds the C functions (one Function, cse=True)."""
    refs = list(refs)
    files = list(dict.fromkeys(f for f, _ in refs))
    first = model.function(files[0])
    if len(files) == 1 and [first.name_out(i) for i in range(first.n_out())] == [o for _, o in refs]:
        return first
    sx_in = first.sx_in()
    names_in = [first.name_in(k) for k in range(first.n_in())]
    by_name = dict(zip(names_in, sx_in))
    results = {}
    for file in files:
        f = model.function(file)
        results[file] = f.call({f.name_in(k): by_name[f.name_in(k)] for k in range(f.n_in())})
    outs = [o for _, o in refs]
    return ca.Function("reference", sx_in, [results[f][o] for f, o in refs], names_in, outs,
                       {"cse": True})


# --- (C) the C harness -------------------------------------------------------------

HARNESS = Path(__file__).resolve().parent / "harness" / "functions.c.in"  # @NAME@ placeholders
NOOP = Path(__file__).resolve().parent / "harness" / "noop.c"


def _c_array(rows: list[np.ndarray]) -> str:
    return ", ".join("{" + ", ".join(repr(float(v)) for v in r) + "}" for r in rows)


def _c_call(prefix: str, c_name: str, sig: dict, bufs: list[str], prepared: str | None = None) -> str:
    """The call of one C function on ring input i; the constants c of an _eval come from
    `prepared` (a buffer the same iteration filled) or from the table prepared in advance."""
    args = {"x": "X[i]", "u": "U[i]", "p": "P[i]", "eps": "EPS[i]",
            "c": prepared or f"CST_{sig.get('prepare', '')}[i]"}
    ins = [args[n] for n, _ in sig["inputs"]]
    return f"FN({prefix}_{c_name})({', '.join(ins + bufs)});"


def harness_source(prefix: str, header: str, entries: list[tuple[str, list[str]]], manifest: dict,
                   inputs: list[dict[str, np.ndarray]]) -> str:
    """The C harness: one timing loop per entry (a name and the C functions
    called, in order, per iteration), a check() that prints the outputs of the
    single functions at the first N_CHECK inputs, and main()."""
    cf = manifest["c_functions"]
    loops, names = [], []
    entries = [("noop", [])] + entries
    for e, (name, calls) in enumerate(entries):
        decl, body, acc = [], [], []
        if not calls:  # the overhead loop
            decl.append("real o_0_0[1];")
            body.append("bench_noop(X[i], U[i], P[i], o_0_0);")
            acc.append("o_0_0[0]")
        prepared = {}  # prepare function -> its output buffer in this iteration
        for c, c_name in enumerate(calls):
            sig = cf[c_name]
            bufs = []
            for o, (oname, rows, cols) in enumerate(sig["outputs"]):
                buf = f"o_{c}_{o}"
                decl.append(f"real {buf}[{rows * cols}]; /* {oname} */")
                bufs.append(buf)
            if sig.get("stage") == "prepare":
                prepared[c_name] = bufs[0]
            body.append(_c_call(prefix, c_name, sig, bufs, prepared.get(sig.get("prepare", ""))))
            # Read one element of the first output of each call (a different one
            # each time): the calls are opaque (separate translation unit, no LTO),
            # so this is belt and braces against dead-code elimination.
            size = sig["outputs"][0][1] * sig["outputs"][0][2]
            acc.append(f"o_{c}_0[k % {size}]")
        loops.append("\n".join([
            f"/* {name}: {' + '.join(calls) or 'empty call'} */",
            f"static double loop_{e}(long n)",
            "{",
            *[f"    {d}" for d in decl],
            "    double acc = 0.0;",
            "    const double t0 = now_ns();",
            "    for (long k = 0; k < n; k++) {",
            "        const int i = (int)(k & (RING - 1));",
            *[f"        {b}" for b in body],
            f"        acc += {' + '.join(acc)};",
            "    }",
            "    const double t1 = now_ns();",
            "    bench_sink += acc;",
            "    return (t1 - t0) / (double)n;",
            "}",
        ]))
        names.append(name)
    # check(): every single function, all outputs, at the first N_CHECK inputs.
    singles = sorted({c for _, calls in entries for c in calls})
    check = ["static void check(void)", "{"]
    for c_name in singles:
        sig = cf[c_name]
        check.append("    {")
        bufs = []
        for o, (_, rows, cols) in enumerate(sig["outputs"]):
            check.append(f"        real b{o}[{rows * cols}];")
            bufs.append(f"b{o}")
        check.append(f"        for (int i = 0; i < {N_CHECK}; i++) {{")
        check.append(f"            {_c_call(prefix, c_name, sig, bufs)}")
        check.append(f'            printf("{c_name} %d", i);')
        for o, (_, rows, cols) in enumerate(sig["outputs"]):
            check.append(f"            for (int j = 0; j < {rows * cols}; j++) printf(\" \" FMT, (double)b{o}[j]);")
        check.append('            printf("\\n");')
        check.append("        }")
        check.append("    }")
    check.append("}")
    # Tables of prepared constants for the _eval functions, filled by prepare_constants().
    tables, fill = [], []
    for c_name in sorted({cf[c]["prepare"] for _, calls in entries for c in calls if "prepare" in cf[c]}):
        nc = cf[c_name]["outputs"][0][1]
        tables.append(f"static real CST_{c_name}[RING][{nc}];")
        fill.append(f"    for (int i = 0; i < RING; i++) FN({prefix}_{c_name})(P[i], CST_{c_name}[i]);")
    tables += ["", "static void prepare_constants(void)", "{", *fill, "}"]
    x, u, p, eps = ([inp[k] for inp in inputs] for k in ("x", "u", "p", "eps"))
    subst = {
        "@CONSTANTS@": "\n".join(tables),
        "@HEADER@": header, "@RING@": str(RING), "@NX@": str(len(x[0])), "@NU@": str(len(u[0])),
        "@NP@": str(len(p[0])), "@X@": _c_array(x), "@U@": _c_array(u), "@P@": _c_array(p), "@EPS@": _c_array(eps),
        "@LOOPS@": "\n\n".join(loops), "@LOOP_TABLE@": ", ".join(f"loop_{e}" for e in range(len(entries))),
        "@NAME_TABLE@": ", ".join(f'"{n}"' for n in names), "@CHECK@": "\n".join(check),
    }
    text = HARNESS.read_text()
    for k, v in subst.items():
        text = text.replace(k, v)
    return text


@dataclass
class CBuild:
    column: str  # table column
    flags: list[str]
    precision: str  # "double" or "float"


def run(cmd: list[str], **kw) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise RuntimeError(f"command failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}")
    return proc.stdout


def compile_harness(build: CBuild, work: Path, cdir: Path, prefix: str, harness: str) -> Path:
    """gen.c (the generated C, untouched), noop.c and harness.c compiled
    separately with the same flags and linked: the generated functions are
    real out-of-line calls, as from a user's program without LTO."""
    cc = os.environ.get("CC", "gcc")
    suffix = "_f" if build.precision == "float" else ""
    out = work / build.column.replace(" ", "_").replace("/", "_")
    out.mkdir()
    define = ["-DBENCH_FLOAT"] if build.precision == "float" else []
    (out / "harness.c").write_text(harness)
    (out / "noop.c").write_text(NOOP.read_text())
    run([cc, *build.flags, "-c", str(cdir / f"{prefix}{suffix}.c"), "-o", str(out / "gen.o")])
    run([cc, *build.flags, *define, "-c", str(out / "noop.c"), "-o", str(out / "noop.o")])
    run([cc, *build.flags, *define, "-I", str(cdir), "-c", str(out / "harness.c"), "-o", str(out / "harness.o")])
    exe = out / "bench"
    run([cc, str(out / "harness.o"), str(out / "gen.o"), str(out / "noop.o"), "-o", str(exe), "-lm"])
    return exe


def parse_check(text: str) -> dict[str, list[np.ndarray]]:
    out: dict[str, list[np.ndarray]] = {}
    for line in text.splitlines():
        name, i, *vals = line.split()
        out.setdefault(name, []).append(np.array([float(v) for v in vals]))
    return out


def parse_times(text: str) -> dict[str, tuple[int, float, float]]:
    out = {}
    for line in text.splitlines():
        name, n, best, median = line.split("\t")
        out[name] = (int(n), float(best), float(median))
    return out


# --- Python timing -------------------------------------------------------------------

def time_python(calls: list, args: list[list[tuple]], seconds: float, repeats: int) -> tuple[float, float]:
    """Best and median ns per iteration of calling ``calls`` in order,
    calls[c](*args[c][i]) for the ring inputs i in turn (garbage collector off,
    as timeit does)."""
    ring = list(zip(*args))  # ring[i] = (args of call 0, args of call 1, ...)
    pairs = list(zip(calls, range(len(calls))))

    def loop(n: int) -> float:
        seq = [ring[k % len(ring)] for k in range(n)]
        t0 = time.perf_counter_ns()
        for a in seq:
            for f, c in pairs:
                f(*a[c])
        return (time.perf_counter_ns() - t0) / n

    was = gc.isenabled()
    gc.disable()
    try:
        n = 4
        per = loop(n)  # warm-up and first estimate
        while per * n < 0.05 * seconds * 1e9:
            n *= 4
            per = loop(n)
        n = max(4, int(seconds * 1e9 / per))
        t = sorted(loop(n) for _ in range(repeats))
    finally:
        if was:
            gc.enable()
    return t[0], t[len(t) // 2]


# --- machine ---------------------------------------------------------------------------

def machine_info() -> dict[str, str]:
    cc = os.environ.get("CC", "gcc")
    try:
        compiler = run([cc, "--version"]).splitlines()[0]
    except (OSError, RuntimeError):
        compiler = f"{cc}: not found"
    info = base_machine_info()
    load = info.pop("load")
    return {**info, "compiler": compiler,
            "python": f"{platform.python_version()}, numpy {np.__version__}, sympy {sp.__version__}, "
                      f"casadi {ca.__version__}",
            "load": load}


# --- cross-check ------------------------------------------------------------------------

def rel_error(a: np.ndarray, b: np.ndarray) -> float:
    """max|a - b| / max(max|b|, 1e-12): one number per output vector."""
    a, b = np.ravel(a), np.ravel(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


# --- main ----------------------------------------------------------------------------------

def time_c(builds: list[CBuild], exes: dict[str, Path], seconds: float, repeats: int, rounds: int) -> dict:
    """{column: {entry: ns per call}}.  The machine may be shared: the builds run
    in turn, for several rounds, and each entry keeps its best, so that a burst
    of foreign load hits no column alone."""
    times: dict[str, dict] = {b.column: {} for b in builds}
    for rnd in range(rounds):
        for b in builds:
            print(f"timing {b.column} (round {rnd + 1} of {rounds}) ...", flush=True)
            out = parse_times(run([str(exes[b.column]), str(seconds), str(repeats)]))
            for name, (_n, best, _median) in out.items():
                times[b.column][name] = min(best, times[b.column].get(name, float("inf")))
    return times


def cross_check(rows: list[Row], casadi_fns: dict, lam: Lambdified, c_check: dict, builds: list[CBuild],
                inputs: list[dict[str, np.ndarray]]) -> list[str]:
    """Every single function of (a) and of each C build against CasADi at the
    first N_CHECK inputs; returns the disagreements (none expected)."""
    warnings = []
    parts = {p.c_name: p for r in rows for p in r.parts}
    for c_name, part in parts.items():
        if not part.refs:
            continue  # a _prepare stage: its constants are checked through the _eval that reads them
        f = casadi_fns[part.refs]
        b_args = casadi_args(inputs[:N_CHECK], f)
        fl = None if part.stage else lam.function(part.mode, part.outputs, part.jacobian, "numpy")
        a_args = [] if part.stage else scalar_args(inputs[:N_CHECK], part.inputs)
        worst = {"(a)": 0.0, **{b.column: 0.0 for b in builds}}
        for i in range(N_CHECK):
            # np.array of a DM keeps its shape; ravel row-major like the C outputs.
            ref = np.concatenate([np.array(v).ravel() for v in f.call(list(b_args[i]))])
            if fl is not None:
                got = np.concatenate([np.ravel(v) for v in fl(*a_args[i])])
                worst["(a)"] = max(worst["(a)"], rel_error(got, ref))
            for b in builds:
                worst[b.column] = max(worst[b.column], rel_error(c_check[b.column][c_name][i], ref))
        for b in builds:
            tol = 1e-3 if b.precision == "float" else 1e-9
            if worst[b.column] > tol:
                warnings.append(f"{b.column} {c_name} differs from CasADi by {worst[b.column]:.2g}")
        if worst["(a)"] > 1e-9:
            warnings.append(f"(a) {c_name} differs from CasADi by {worst['(a)']:.2g} "
                            "(derive/ changed since generated/ was written?)")
    return warnings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="paper", help="generated model (a folder of generated/); default paper")
    ap.add_argument("--quick", action="store_true", help="short run: less time per measurement, fewer repeats")
    ap.add_argument("--repeats", type=int,
                    help="repeats per measurement and round (best is reported); default 4, quick 3")
    ap.add_argument("--rounds", type=int, help="rounds over all measurements (best is reported); default 3, quick 1")
    ap.add_argument("--seconds", type=float, help="seconds per repeat of one measurement; default 0.1, quick 0.02")
    ap.add_argument("--no-extra", action="store_true",
                    help="only the C -O2, (a) numpy and (b) numpy columns (skip -O3 native, float, math, DM)")
    ap.add_argument("--keep", action="store_true", help="keep (and print) the temporary build directory")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 4)
    rounds = args.rounds or (1 if args.quick else 3)
    seconds = args.seconds or (0.02 if args.quick else 0.1)
    command = " ".join(["python3 benchmarks/bench_functions.py", *(sys.argv[1:] if argv is None else argv)])

    info = machine_info()
    print(f"wmrgen function benchmark, model {args.model!r} ({'quick' if args.quick else 'full'} run), "
          f"{info['date']}, {info['load']}", flush=True)

    # Snapshot generated/ now (it may be regenerated while this runs): the
    # manifest, the C sources, and every CasADi function used.  A row whose C function
    # the manifest lacks (generated/ and this script disagree) stops the run here.
    try:
        model = wmrgen.Model(args.model)
        manifest = model.manifest
        rows = build_rows(manifest, str(model.folder / "manifest.json"))
        casadi_fns = {}
        for r in rows:
            wanted = [p.refs for p in r.parts if p.refs]
            if r.fused:
                wanted.append(tuple((r.fused[0], o) for o in r.fused[1]))
            for key in wanted:
                if key not in casadi_fns:
                    casadi_fns[key] = casadi_function(model, key)
    except wmrgen.WmrgenError as e:
        print(f"bench_functions.py: nothing timed: {e}", file=sys.stderr)
        return 2
    prefix = manifest["c_prefix"]
    work = Path(tempfile.mkdtemp(prefix="wmrgen_bench_"))
    cdir = work / "c"
    shutil.copytree(model.folder / "c", cdir)
    c_sha = hashlib.sha256((cdir / f"{prefix}.c").read_bytes()).hexdigest()
    folder = model.folder.relative_to(ROOT) if model.folder.is_relative_to(ROOT) else model.folder
    generated = f"{folder}: structure {manifest['model']['structure_hash']}, {prefix}.c sha256 {c_sha[:12]}"
    print(f"  {generated}")
    print()

    inputs = sample_inputs(model, RING)

    # (C): compile, check, time.
    builds = [CBuild("C -O2", ["-O2"], "double")]
    if not args.no_extra:
        builds += [CBuild("C -O3 native", ["-O3", "-march=native"], "double"),
                   CBuild("C float -O2", ["-O2"], "float")]
    entries = [(r.label, [p.c_name for p in r.parts]) for r in rows]
    exes, c_check = {}, {}
    for b in builds:
        header = f"{prefix}{'_f' if b.precision == 'float' else ''}.h"
        source = harness_source(prefix, header, entries, manifest, inputs)
        exes[b.column] = compile_harness(b, work, cdir, prefix, source)
        c_check[b.column] = parse_check(run([str(exes[b.column]), "check"]))
    c_times = time_c(builds, exes, seconds, repeats, rounds)
    overhead = {col: t.pop("noop") for col, t in c_times.items()}

    # (a): derive the programs (SymPy), differentiate them, lambdify everything.
    print("deriving the programs with derive/ (SymPy), differentiating, lambdifying ...", flush=True)
    t0 = time.perf_counter()
    lam = Lambdified(ROOT / manifest["model"]["file"])
    py_columns = ["(a) lambdify numpy"] + ([] if args.no_extra else ["(a) lambdify math"])
    modules = {"(a) lambdify numpy": "numpy", "(a) lambdify math": "math"}
    calls_a, args_a = {}, {}
    for r in rows:
        if r.c_only:
            continue
        parts = [(r.parts[0].mode, r.fused[1], True, r.parts[0].inputs)] if r.fused else \
            [(p.mode, p.outputs, p.jacobian, p.inputs) for p in r.parts]
        args_a[r.label] = [scalar_args(inputs, names) for *_, names in parts]
        for col in py_columns:
            calls_a[(r.label, col)] = [lam.function(m, o, j, modules[col]) for m, o, j, _ in parts]
    t_setup = time.perf_counter() - t0

    warnings = cross_check(rows, casadi_fns, lam, c_check, builds, inputs)

    # (a) and (b): time, in rounds over all rows like the C, keeping the best.
    py_overhead = time_python([lambda *a: None], [scalar_args(inputs, ["x", "u", "p"])], seconds, repeats)[0]
    for r in rows:
        for b in builds:
            r.timings[b.column] = c_times[b.column][r.label]
    for rnd in range(rounds):
        print(f"timing (a) and (b) (round {rnd + 1} of {rounds}) ...", flush=True)
        for r in rows:
            if r.c_only:
                continue
            measured = {}
            for col in py_columns:
                measured[col] = time_python(calls_a[(r.label, col)], args_a[r.label], seconds, repeats)[0]
            if r.fused:  # the shipped function with all the parts' outputs, one call
                fns = [casadi_fns[tuple((r.fused[0], o) for o in r.fused[1])]]
            else:
                fns = [casadi_fns[p.refs] for p in r.parts]
            measured["(b) CasADi"] = time_python(fns, [casadi_args(inputs, f) for f in fns], seconds, repeats)[0]
            if not args.no_extra:
                measured["(b) CasADi, DM args"] = time_python(fns, [casadi_args(inputs, f, dm=True) for f in fns],
                                                              seconds, repeats)[0]
            for col, t in measured.items():
                r.timings[col] = min(t, r.timings.get(col, float("inf")))
    load_after = "load average %.2f %.2f %.2f" % os.getloadavg()

    # Report: the lines tests/test_benchmark_tables.py reads (model, date, machine), the table, notes.
    base = builds[0].column
    cols = [b.column for b in builds] + py_columns + ["(b) CasADi"] + ([] if args.no_extra else ["(b) CasADi, DM args"])
    kind = "quick" if args.quick else "full"
    print()
    for line in header_lines(
            args.model, generated, info["date"],
            f"{info['cpu']}, {info['os']}; {info['load']} at the start, {load_after.split(maxsplit=2)[2]} at the end",
            f"{info['compiler']}; Python {info['python']}",
            f"`{command}` ({kind} run: best of {rounds} round(s) x {repeats} repeats of ~{seconds:g} s)"):
        print(line)
    print()
    print(report(rows, cols, base, manifest))
    print()
    print("Notes:")
    print(f"  * ns per call (per iteration for the '+' rows), best of {rounds} rounds x {repeats} repeats; "
          f"the loops cycle over {RING} inputs; consecutive calls are independent (throughput, not latency).")
    print("  * C: " + "; ".join(f"{b.column} = gcc {' '.join(b.flags)} ({b.precision})" for b in builds)
          + ".  Loop + call overhead (empty function in its own file): "
          + ", ".join(f"{k} {v:.1f} ns" for k, v in overhead.items()) + " (included above, not subtracted).")
    print("  * ops: operations of the generated C (manifest operations_double, also in the header comments).")
    labels = {r.label for r in rows}
    if "noslip rhs_cf" in labels:
        print(f"  * {prefix}_<mode>_rhs_cf returns xdot and the constraint forces of the sticking contacts in one "
              "pass; (b) for it is one CasADi function built (cse=True) from <mode>_rhs and "
              "<mode>_constraint_forces.")
    if "noslip rhs + outputs (separate calls)" in labels:
        sep = c_times[base]["noslip rhs"] + c_times[base]["noslip outputs (incl. constraint forces)"]
        print(f"  * 'noslip rhs + outputs (separate calls)': the API before rhs_cf, both calls in one loop; the two "
              f"{base} rows summed: {sep:.1f} ns.")
    print("  * Two-stage functions: <name>_prepare(p, c) (once per parameter set) and <name>_eval(..., c, ...) "
          f"(per state; its c prepared in advance for each of the {RING} inputs).  'prepare + eval' calls both per "
          "iteration (p changing every call).  C only: '-' in (a), (b).")
    print("  * slip_smooth: the smooth variant, eps drawn from [0.005, 0.05] m/s.  'jac_x + jac_u + jac_p': three "
          "C calls, but one call in (a) (one lambdified function of all three blocks) and in (b) (the shipped "
          "slip_smooth_jacobian.casadi cut to its three blocks).")
    print(f"  * (a), (b): Python loop overhead (empty function, 27 arguments) {py_overhead:.0f} ns, included.  "
          f"(a) set-up (derive, differentiate, lambdify) took {t_setup:.1f} s.")
    if warnings:
        print("\nSTALE OR MISWIRED (cross-check against CasADi; the table above is not to be trusted):")
        for w in warnings:
            print("  * " + w)
    else:
        print(f"  * cross-check: every C build and (a) agree with CasADi at {N_CHECK} inputs "
              "(relative 1e-9, float build 1e-3).")
    if args.keep:
        print(f"\nbuild directory kept: {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if warnings else 0


if __name__ == "__main__":
    sys.exit(main())
