"""The rows benchmarks/bench_functions.py times and the format of its result table.

Light on purpose (the standard library and wmrgen's error classes only): the script writes
its table with ``header_lines`` and ``report``, and tests/test_benchmark_tables.py reads
every such table of benchmarks/README.md back with ``check_tables``, so that a table whose
functions or operation counts no longer match the generated code fails the tests.

The format of one result table (markdown, as the script prints it)::

    - model: paper (generated/paper: structure 43a9d949db07e01d, wmrgen_paper.c sha256 a2d4f0c7f9d2)
    - date: 2026-12-22 18:14 UTC
    - machine: AMD EPYC (2 logical CPUs), Linux-...; load average 2.14 2.35 3.10 at the start, ...
    - software: ...
    - run: `python3 benchmarks/bench_functions.py --quick` (...)

    | function | C calls timed | ops | C -O2 [ns] | ...
    |---|---|---|---|...
    | slip rhs | `slip_rhs` | 137 | 65.8 | ...

A table is a result table of C functions when its header has an ``ops`` column; its
functions are the backticked names of its ``C calls timed`` column (manifest keys, without
the C prefix), its ops the sum of their ``operations_double``.  The ``- model:``,
``- date:`` and ``- machine:`` lines are those between the previous table (or heading) and
the table.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from wmrgen.base.errors import GeneratedMismatch

# The targets for the generated C [ns per call].
TARGET_RHS = 40.0
TARGET_JAC = 150.0

COL_FUNCTION, COL_CALLS, COL_OPS = "function", "C calls timed", "ops"


# --- the rows ---------------------------------------------------------------------------------

@dataclass
class Part:
    """One call inside a timed row, in all three implementations."""
    c_name: str  # C function without prefix/suffix, a key of manifest["c_functions"]
    mode: str  # derived Program it comes from: "slip", "noslip", "slip_r", "slip_smooth", ...
    outputs: list[str]  # program outputs the call returns (order of the C/CasADi outputs)
    inputs: list[str]  # input names of the C function, in order ("x", "u", "p", "eps", "c")
    jacobian: bool = False  # outputs are Jacobian blocks ("df_dx", ...) of xdot
    # CasADi reference: (function file without .casadi, output) per output, from the
    # manifest's "reference" map; blocks and combinations are cut out of those files.
    refs: tuple = ()
    stage: str = ""  # "prepare" / "eval" for the two-stage functions (C only), else ""


@dataclass
class Row:
    label: str
    parts: list[Part]
    target: float | None = None  # ns per call of the C (gcc -O2, double), or None
    target_text: str = ""
    # Optional: one fused call replacing the parts in (a) and (b) (CasADi file, program outputs).
    fused: tuple[str, list[str]] | None = None
    timings: dict[str, float] = field(default_factory=dict)  # column -> ns per call

    @property
    def c_only(self) -> bool:
        """Rows with a two-stage function have no (a)/(b) counterpart: their Python columns are '-'."""
        return any(p.stage for p in self.parts)


def build_rows(manifest: dict, source: str = "manifest.json") -> list[Row]:
    """The rows for one generated model, from its manifest (``source`` names it in errors).

    Every model: each of its slip / noslip modes' ``_outputs``, and the smooth variant
    (``slip_smooth_rhs`` and its Jacobian blocks, the only Jacobians in C: a mode's come from
    the structured kernel at run time).  A model whose core takes the closed forms
    (``structured.core_rhs``) also has the modes' ``_rhs`` and the sticking modes' ``_rhs_cf``
    with their two stages.  A row's function the manifest does not list raises
    GeneratedMismatch (generated/ and this script disagree)."""
    cf = manifest["c_functions"]
    modes = manifest["modes"]
    closed = manifest.get("structured", {}).get("core_rhs") == "closed_form"
    stick_modes = [m for m, meta in modes.items() if meta.get("rolling")]

    def part(label: str, c_name: str, mode: str) -> Part:
        sig = cf.get(c_name)
        if sig is None:
            raise GeneratedMismatch(f"{source}: row {label!r} of bench_functions.py times the C function "
                                    f"{c_name!r}, which c_functions does not list (run `wmrgen derive`, or "
                                    "update build_rows in benchmarks/function_table.py)")
        outputs = [o[0] for o in sig["outputs"]]
        refs = tuple((sig["reference"][o][0], sig["reference"][o][1]) for o in outputs
                     if o in sig.get("reference", {}))
        jac = any(o.startswith("df_d") for o in outputs)
        return Part(c_name, mode, outputs, [i[0] for i in sig["inputs"]], jac, refs, sig.get("stage", ""))

    def row(label: str, calls: list[tuple[str, str]], target: float | None = None, text: str = "",
            fused: tuple[str, list[str]] | None = None) -> Row:
        return Row(label, [part(label, c, m) for c, m in calls], target, text, fused)

    no_cf = "no-slip with its constraint forces"
    rows = []
    if closed and "slip" in modes:
        rows.append(row("slip rhs", [("slip_rhs", "slip")], TARGET_RHS, "slip rhs"))
    if closed and "noslip" in modes:
        rows.append(row("noslip rhs", [("noslip_rhs", "noslip")]))
    if "slip" in modes:
        rows.append(row("slip outputs", [("slip_outputs", "slip")]))
    if "noslip" in modes:
        rows.append(row("noslip outputs (incl. constraint forces)", [("noslip_outputs", "noslip")]))
    if closed and "noslip" in modes:
        rows.append(row("noslip rhs + outputs (separate calls)",
                        [("noslip_rhs", "noslip"), ("noslip_outputs", "noslip")], TARGET_RHS, no_cf + ", two calls"))
    if closed:
        for mode in stick_modes:
            text = no_cf if mode == "noslip" else f"same, {mode}"
            rows.append(row(f"{mode} rhs_cf", [(f"{mode}_rhs_cf", mode)], TARGET_RHS, text))
        for mode in stick_modes:
            text = no_cf if mode == "noslip" else f"same, {mode}"
            rows.append(row(f"{mode} rhs_cf_eval (per state)", [(f"{mode}_rhs_cf_eval", mode)], TARGET_RHS,
                            text + ", per state"))
        if "noslip" in stick_modes:
            rows.append(row("noslip rhs_cf_prepare (per p)", [("noslip_rhs_cf_prepare", "noslip")]))
    # The smooth variant (every model has it): its right-hand side and its Jacobian blocks.
    s = "slip_smooth"
    rows.append(row(f"{s} rhs", [(f"{s}_rhs", s)]))
    for k in ("x", "u", "p", "eps"):
        rows.append(row(f"{s} jac_{k}", [(f"{s}_jac_{k}", s)], TARGET_JAC, "each Jacobian"))
    rows.append(row(f"{s} jac_p_eval (per state)", [(f"{s}_jac_p_eval", s)], TARGET_JAC, "each Jacobian, per state"))
    rows.append(row(f"{s} jac_p_prepare (per p)", [(f"{s}_jac_p_prepare", s)]))
    rows.append(row(f"{s} jac_p_prepare + eval", [(f"{s}_jac_p_prepare", s), (f"{s}_jac_p_eval", s)], TARGET_JAC,
                    "each Jacobian, p changing every call"))
    rows.append(row(f"{s} jac_x + jac_u + jac_p", [(f"{s}_jac_{k}", s) for k in "xup"],
                    fused=(f"{s}_jacobian", ["df_dx", "df_du", "df_dp"])))
    rows.append(row(f"{s} jac_x + jac_u + jac_p_eval", [(f"{s}_jac_{k}", s) for k in ("x", "u", "p_eval")]))
    return rows


# --- writing the table ------------------------------------------------------------------------

def fmt_ns(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:,.0f}" if v >= 100 else f"{v:.1f}"


def header_lines(model: str, generated: str, date: str, machine: str, software: str, run: str) -> list[str]:
    """The lines above a table: what ``check_tables`` reads (model, date, machine) and the rest."""
    return [f"- model: {model} ({generated})", f"- date: {date}", f"- machine: {machine}",
            f"- software: {software}", f"- run: {run}"]


def report(rows: list[Row], cols: list[str], base: str, manifest: dict) -> str:
    """The table (markdown): ns per call in the columns ``cols``, ratios against ``base``."""
    head = [COL_FUNCTION, COL_CALLS, COL_OPS] + [f"{c} [ns]" for c in cols] + \
           ["(a)/C", "(b)/C", "target (C -O2)", "met"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ops = sum(manifest["c_functions"][p.c_name]["operations_double"] for p in r.parts)
        calls = " + ".join(f"`{p.c_name}`" for p in r.parts)
        c = r.timings[base]
        met, target = "-", "-"
        if r.target is not None:
            target = f"<= {r.target:.0f} ({r.target_text})"
            met = "yes" if c <= r.target else "**NO**"
            if "C -O3 native" in r.timings:
                met += f" (-O3 native: {'yes' if r.timings['C -O3 native'] <= r.target else 'no'})"
        ratio = lambda col, r=r, c=c: f"{r.timings[col] / c:,.0f}x" if col in r.timings else "-"  # noqa: E731
        cells = [r.label, calls, f"{ops:,}"] + [fmt_ns(r.timings.get(col)) for col in cols] + \
                [ratio("(a) lambdify numpy"), ratio("(b) CasADi"), target, met]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --- reading it back --------------------------------------------------------------------------

@dataclass
class Table:
    line: int  # 1-based line of the header row
    header: list[str]
    rows: list[tuple[int, list[str]]]  # (line, cells)
    context: dict[str, str]  # "model", "date", "machine" from the lines above, where present


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


_CONTEXT = {"model": re.compile(r"^- model: (\S+)"), "date": re.compile(r"^- date: (\d{4}-\d{2}-\d{2}\b.*)$"),
            "machine": re.compile(r"^- machine: (.*load average.*)$")}


def parse_tables(text: str) -> list[Table]:
    """Every markdown table of ``text`` (a header row followed by a ``|---|`` row), with the
    context lines between the previous table or heading and it."""
    lines = text.splitlines()
    tables: list[Table] = []
    context: dict[str, str] = {}
    k = 0
    while k < len(lines):
        line = lines[k]
        if line.startswith("#"):
            context = {}
        for key, pat in _CONTEXT.items():
            m = pat.match(line)
            if m:
                context[key] = m.group(1).strip()
        nxt = lines[k + 1] if k + 1 < len(lines) else ""
        if line.startswith("|") and re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", nxt.strip()):
            table = Table(k + 1, _cells(line), [], context)
            k += 2
            while k < len(lines) and lines[k].startswith("|"):
                table.rows.append((k + 1, _cells(lines[k])))
                k += 1
            tables.append(table)
            context = {}
            continue
        k += 1
    return tables


def check_tables(text: str, generated: Path, where: str = "benchmarks/README.md") -> list[str]:
    """One line per stale row of every result table of C functions in ``text``: a function
    that the model's manifest (``generated/<model>/manifest.json``) does not list in
    ``c_functions``, an ops cell that is not the sum of the functions' ``operations_double``,
    a row bench_functions.py no longer prints (or one it prints that the table lacks), or a
    table without its model, date or machine line."""
    problems: list[str] = []
    for t in parse_tables(text):
        if COL_OPS not in t.header:
            continue
        at = f"{where}:{t.line}"
        missing = [c for c in (COL_FUNCTION, COL_CALLS) if c not in t.header]
        if missing:
            problems.append(f"{at}: a table with an '{COL_OPS}' column has no {' or '.join(map(repr, missing))} "
                            "column (bench_functions.py's format)")
            continue
        for key in ("model", "date", "machine"):
            if key not in t.context:
                problems.append(f"{at}: the table has no '- {key}: ...' line above it"
                                + (" (with its load average)" if key == "machine" else ""))
        if "model" not in t.context:
            continue
        model = t.context["model"]
        path = generated / model / "manifest.json"
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            problems.append(f"{at}: model {model!r}: cannot read {path} ({e})")
            continue
        cf, prefix = manifest["c_functions"], manifest.get("c_prefix", "") + "_"
        i_fn, i_calls, i_ops = (t.header.index(c) for c in (COL_FUNCTION, COL_CALLS, COL_OPS))
        try:  # the rows the script prints for this manifest now
            rows_now: list[tuple[str, list[str]]] | None = [
                (r.label, [p.c_name for p in r.parts]) for r in build_rows(manifest, str(path))]
        except GeneratedMismatch as e:
            problems.append(f"{at}: {e}")
            rows_now = None
        seen = []  # (label, functions) of every row
        for line, cells in t.rows:
            label = cells[i_fn]
            names = [n[len(prefix):] if n.startswith(prefix) else n
                     for n in re.findall(r"`([A-Za-z_]\w*)`", cells[i_calls])]
            seen.append((label, names))
            problem = _row_problem(cells[i_ops], names, cf, model)
            if problem:
                problems.append(f"{where}:{line}: row {label!r}: {problem}")
                continue
            if rows_now is not None and (label, names) not in rows_now:
                problems.append(f"{where}:{line}: row {label!r} ({' + '.join(names)}) is not a row "
                                f"bench_functions.py prints for {model} now")
        for label, names in rows_now or []:
            if (label, names) not in seen:
                problems.append(f"{at}: bench_functions.py prints row {label!r} ({' + '.join(names)}) for {model}, "
                                "the table lacks it")
    return problems


def _row_problem(ops: str, names: list[str], cf: dict, model: str) -> str:
    """What is stale about one row (its ops cell and its functions), or ''."""
    if not names:
        return f"names no C function in its '{COL_CALLS}' cell"
    gone = [n for n in names if n not in cf]
    if gone:
        return f"{', '.join(gone)} not in the C functions of generated/{model} (manifest c_functions)"
    want = sum(int(cf[n]["operations_double"]) for n in names)
    try:
        got = int(ops.replace(",", ""))
    except ValueError:
        return f"ops {ops!r} is not a number"
    if got != want:
        detail = " + ".join(f"{n} {cf[n]['operations_double']}" for n in names)
        return f"ops {got}, generated/{model} has {want} ({detail})"
    return ""
