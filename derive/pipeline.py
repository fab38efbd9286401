"""The pipeline behind `wmrgen derive`: model file -> everything in generated/.

Output is a dict {relative path: bytes}; writing and checking compare those
bytes with the tree on disk.  Nothing depends on time, host, or hash seeds, so
two runs give byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import sympy as sp

from . import emit_c
from .check import CheckResult, render_markdown, run_check
from .descriptor import derived_descriptor_program, paper_descriptor_program
from .latex import render_equations
from .mechanics import Mechanics, derive_mechanics
from wmrgen.model_file import ModelFileError, ModelSpec, load_model
from .tree import INDEX_MARK, read_manifest, sha256
from wmrgen.errors import VersionMismatch
from .modes import MODE_DOC, MODES, BodyFrame, body_frame, energy_program, implicit_program, kinematics_program, \
    mode_program, velocity_reset_program
from .paper import transcribe
from .program import Program
from .symbols import INPUT_LABELS, STATE_LABELS, Symbols
from .to_casadi import program_function

from wmrgen import __version__ as WMRGEN_VERSION  # noqa: E402
PINNED = {"sympy": "1.14.0", "casadi": "3.8.2"}
MODE_NAMES = tuple(MODES)  # slip, noslip, slip_r, slip_l


def check_versions() -> None:
    have = {"sympy": sp.__version__, "casadi": ca.__version__}
    bad = {k: v for k, v in have.items() if v != PINNED[k]}
    if bad:
        raise VersionMismatch(
            "generated/ is pinned to " + ", ".join(f"{k}=={v}" for k, v in PINNED.items()) + "; this environment has "
            + ", ".join(f"{k} {v}" for k, v in bad.items()) + " (install the pinned versions: pip install -e .[dev])")


@dataclass
class Derivation:
    spec: ModelSpec
    S: Symbols
    mech: Mechanics
    bf: BodyFrame
    programs: dict[str, Program]
    implicit: dict[str, Program]
    descriptors: dict[str, Program]
    check: CheckResult | None
    timings: dict[str, float] = field(default_factory=dict)


def derive_model(spec: ModelSpec, with_check: bool = True) -> Derivation:
    t = {}
    t0 = time.perf_counter()
    S = Symbols(spec)
    mech = derive_mechanics(S)
    t["mechanics"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bf = body_frame(mech)
    programs = {m: mode_program(mech, bf, m) for m in MODE_NAMES}
    programs["slip_smooth"] = mode_program(mech, bf, "slip", traction="smooth")
    programs["energy"] = energy_program(mech)
    programs["kinematics"] = kinematics_program(mech, bf)
    programs["velocity_reset"] = velocity_reset_program(mech, bf)
    implicit = {m: implicit_program(mech, bf, m) for m in MODE_NAMES}
    implicit["slip_smooth"] = implicit_program(mech, bf, "slip", traction="smooth")
    descriptors = {m: derived_descriptor_program(mech, programs["slip"], m) for m in ("slip", "noslip")}
    t["modes"] = time.perf_counter() - t0
    check = None
    if with_check and not spec.per_wheel:
        t0 = time.perf_counter()
        paper = transcribe(S)
        check = run_check(mech, bf, paper, programs["slip"], spec.defaults)
        for m in ("slip", "noslip"):
            descriptors[f"paper_{m}"] = paper_descriptor_program(mech, paper, m)
        t["paper_check"] = time.perf_counter() - t0
    return Derivation(spec, S, mech, bf, programs, implicit, descriptors, check, t)


# --- CasADi functions -------------------------------------------------------

@dataclass
class Generated:
    function: ca.Function
    doc: str
    labels: dict[str, list[str]]
    in_c: bool = True  # emitted to C as well


def _jacobian_outputs(inputs=("x", "u", "p")):
    def make(name):
        return lambda out, sx_in: ca.jacobian(out["xdot"], sx_in[name])
    return {f"df_d{k}": make(k) for k in inputs}


def casadi_functions(d: Derivation) -> dict[str, Generated]:
    fns: dict[str, Generated] = {}

    def add(name, prog, outputs=None, extra=None, doc=None, in_c=True):
        f = program_function(prog, name, outputs, extra)
        labels = {o: prog.output_labels[o] for o in (outputs or prog.outputs)}
        for o in (extra or {}):
            labels[o] = []
        fns[name] = Generated(f, doc or prog.doc, labels, in_c)

    for m in (*MODE_NAMES, "slip_smooth"):
        prog = d.programs[m]
        doc = MODE_DOC["slip"] + " (smooth traction)" if m == "slip_smooth" else MODE_DOC[m]
        add(f"{m}_rhs", prog, ["xdot"], doc=f"explicit ODE xdot = f(x, u, p) of mode {m}: {doc}")
        jac_inputs = ("x", "u", "p", "eps") if m == "slip_smooth" else ("x", "u", "p")
        add(f"{m}_jacobian", prog, [], _jacobian_outputs(jac_inputs),
            doc=f"Jacobians of {m}_rhs by CasADi automatic differentiation")
        add(f"{m}_outputs", prog, [o for o in prog.outputs if o != "xdot"],
            doc=f"forces, loads, slip velocities, switching functions and power in mode {m}")
        add(f"{m}_implicit", d.implicit[m], ["residual"],
            doc=f"implicit residual of mode {m}: residual(xdot, x, u{', z' if 'z' in d.implicit[m].inputs else ''}, p) = 0")
        if m != "slip_smooth":
            add(f"{m}_traction", prog, ["traction", "contact_force"], doc=f"ground forces in mode {m}", in_c=False)
            add(f"{m}_normal_loads", prog, ["normal_load"], doc=f"normal loads in mode {m}", in_c=False)
            add(f"{m}_switching", prog, ["guard", "friction"], doc=f"switching functions in mode {m}", in_c=False)
            add(f"{m}_power", prog, ["power"], doc=f"power of torques and ground forces in mode {m}", in_c=False)
            if "constraint_force" in prog.outputs:
                add(f"{m}_constraint_forces", prog, ["constraint_force"],
                    doc=f"constraint forces of the sticking contacts in mode {m}", in_c=False)
    # Slip velocities depend on the state only (same in every mode): inputs (x, p).
    sv = d.programs["slip"].pruned(["slip_velocity"])
    sv.inputs = {"x": sv.inputs["x"], "p": sv.inputs["p"]}
    add("slip_velocities", sv, ["slip_velocity"], doc="slip velocities (eqs. 19-21) of a state", in_c=False)
    add("energy", d.programs["energy"], doc="kinetic energy T(x, p)")
    add("kinematics", d.programs["kinematics"], doc="mass matrix M(q) and contact Jacobian A(q) over v")
    add("velocity_reset", d.programs["velocity_reset"],
        doc="mass-metric velocity reset at a mode switch: selected contact rows get the target slip velocity")
    for key, prog in d.descriptors.items():
        add(f"{key}_descriptor", prog, doc=prog.doc, in_c=False)
    return fns


def _saved_bytes(f: ca.Function) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{f.name()}.casadi"
        f.save(str(path))
        return path.read_bytes()


def _io(f: ca.Function, labels: dict) -> dict:
    ins = [{"name": f.name_in(i), "rows": f.size1_in(i), "cols": f.size2_in(i)} for i in range(f.n_in())]
    outs = [{"name": f.name_out(i), "rows": f.size1_out(i), "cols": f.size2_out(i),
             "labels": labels.get(f.name_out(i), [])} for i in range(f.n_out())]
    return {"inputs": ins, "outputs": outs}


# --- C ----------------------------------------------------------------------

def _preamble(spec: ModelSpec, what: str, precision: str, by: str = "derive/emit_c.py") -> str:
    return (f"/* Generated by `wmrgen derive` ({by}) -- DO NOT MODIFY.\n"
            f" * {what}\n"
            f" * Model: {spec.name} ({spec.source_name}), structure {spec.structure_hash()}.\n"
            f" * wmrgen {WMRGEN_VERSION}, SymPy {PINNED['sympy']}, CasADi {PINNED['casadi']}; "
            f"precision: {precision}.  C99, no dynamic allocation, no static state. */\n")


# Functions also emitted in two stages, <name>_prepare(p, c) and <name>_eval(x, u, c, ...):
# the work that depends on p only is done once per parameter set.  The Jacobian blocks
# listed here (of every mode) and the rhs_cf functions.
C_STAGED_BLOCKS = ("p",)
C_STAGED_RHS_CF = True
# CasADi functions emitted to C although the Generated entry says in_c=False (the C
# simulation step needs them).
C_EXTRA = ("slip_velocities",)


@dataclass
class _CEntry:
    name: str  # C name without prefix and precision suffix
    function: ca.Function
    doc: str
    reference: dict  # C output -> [CasADi function (file), its output]: what the tests compare with
    staged: bool = False


def _c_plan(d: Derivation, fns: dict[str, Generated]) -> list[_CEntry]:
    """The C functions, in file order, each with the CasADi function it is translated from."""
    plan = []
    for name, g in fns.items():
        if not (g.in_c or name in C_EXTRA):
            continue
        f = g.function
        if name.endswith("_jacobian"):
            # One C function per Jacobian block (each is used on its own).
            sx_in = f.sx_in()
            res = f.call(sx_in)
            for i in range(f.n_out()):
                block = f.name_out(i)[4:]
                part = ca.Function(f"{name[:-9]}_jac_{block}", sx_in, [res[i]],
                                   [f.name_in(k) for k in range(f.n_in())], [f.name_out(i)], {"cse": True})
                plan.append(_CEntry(part.name(), part, f"{g.doc}: {f.name_out(i)}", {f.name_out(i): [name, f.name_out(i)]},
                                    staged=block in C_STAGED_BLOCKS))
            continue
        plan.append(_CEntry(name, f, g.doc, {f.name_out(i): [name, f.name_out(i)] for i in range(f.n_out())}))
        mode = name[:-4] if name.endswith("_rhs") else None
        if mode in d.programs and "constraint_force" in d.programs[mode].outputs:
            # xdot and the constraint forces of the sticking contacts in one pass (the
            # multipliers are intermediates of the rhs anyway).
            cf = program_function(d.programs[mode], f"{mode}_rhs_cf", ["xdot", "constraint_force"])
            plan.append(_CEntry(f"{mode}_rhs_cf", cf,
                                f"explicit ODE of mode {mode} together with the constraint forces of its sticking "
                                f"contacts, in one pass ({MODE_DOC[mode]})",
                                {"xdot": [f"{mode}_rhs", "xdot"],
                                 "constraint_force": [f"{mode}_constraint_forces", "constraint_force"]},
                                staged=C_STAGED_RHS_CF))
    return plan


def _c_io(fn: emit_c.CFunction) -> dict:
    return {"inputs": [[n, k] for n, k in fn.inputs], "outputs": [[n, r, c] for n, (r, c) in fn.outputs]}


def c_files(d: Derivation, fns: dict[str, Generated]) -> tuple[dict[str, str], dict]:
    """C sources and headers (double and float) and the C functions' signatures."""
    spec = d.spec
    prefix = f"wmrgen_{spec.name}"
    out = {}
    signatures: dict[str, dict] = {}
    plan = _c_plan(d, fns)
    for prec in (emit_c.DOUBLE, emit_c.FLOAT):
        cfns, nc_defines = [], []
        for e in plan:
            fn = emit_c.translate(e.function, e.name, e.doc, prec)
            cfns.append(fn)
            sig = signatures.setdefault(e.name, {})
            if len({v[0] for v in e.reference.values()}) == 1:
                sig.setdefault("casadi", next(iter(e.reference.values()))[0])
                sig.setdefault("outputs_of", [v[1] for v in e.reference.values()])
            sig.update({"reference": e.reference, **_c_io(fn), f"operations_{prec.name}": fn.n_operations})
            if not e.staged:
                continue
            macro = f"{prefix.upper()}_{e.name.upper()}_NC"
            st = emit_c.translate_staged(e.function, e.name, e.doc, prec, macro)
            cfns += [st.prepare, st.eval]
            nc_defines.append(f"#define {macro} {st.n_constants} /* length of c in {prefix}_{e.name}_prepare/_eval */")
            single = {k: sig[k] for k in ("casadi", "outputs_of") if k in sig}
            sp_ = signatures.setdefault(st.prepare.name, {**single, "outputs_of": [], "reference": {},
                                                         "stage": "prepare", "staged_from": e.name})
            sp_.update({**_c_io(st.prepare), "nc_macro": macro, f"operations_{prec.name}": st.prepare.n_operations})
            se = signatures.setdefault(st.eval.name, {**single, "reference": e.reference, "stage": "eval",
                                                      "staged_from": e.name, "prepare": st.prepare.name})
            se.update({**_c_io(st.eval), "nc_macro": macro, f"operations_{prec.name}": st.eval.n_operations})
            for s in (sp_, se):
                assert s.setdefault("n_constants", st.n_constants) == st.n_constants
        base = f"{prefix}{prec.suffix}"
        pre = _preamble(spec, f"Dynamics of the {spec.description}.", prec.name)
        guard = f"{base.upper()}_H"
        sizes = [f"#define {prefix.upper()}_NX {len(STATE_LABELS)}", f"#define {prefix.upper()}_NU {len(INPUT_LABELS)}",
                 f"#define {prefix.upper()}_NP {len(spec.parameters)}"]
        defines = [f"#ifndef {prefix.upper()}_NX", *sizes, *nc_defines, "#endif"]
        doc = ["State x (index: name): " + ", ".join(f"{i}: {n}" for i, n in enumerate(STATE_LABELS)) + ".",
               "Input u: 0: T_r, 1: T_l (wheel torques, N m).",
               "Parameters p: " + ", ".join(f"{i}: {q.symbol} [{q.unit}]" for i, q in enumerate(spec.parameters)) + ".",
               "Modes: " + "; ".join(f"{m}: {MODE_DOC[m]}" for m in MODE_NAMES) + "."]
        if nc_defines:
            doc += ["", "Two-stage functions: <name>_prepare(p, c) computes the *_NC values of c that depend on the "
                    "parameters only (once per parameter set); <name>_eval(x, u, c, ...) then gives the same result as "
                    "<name>(x, u, p, ...) at a lower cost per state.  c is plain data (no pointers): it may be copied, "
                    "and it is valid for the p it was prepared from only."]
        out[f"c/{base}.h"] = emit_c.render_header(prefix, guard, cfns, prec, pre, defines, doc)
        out[f"c/{base}.c"] = emit_c.render_source(prefix, cfns, prec, pre, f"{base}.h")
    out.update(c_step_files(d, fns, signatures))
    return out, signatures


# --- C: the fixed-step simulation (from derive/templates/) ----------------------

TEMPLATES = Path(__file__).resolve().parent / "templates"
ROW_OF_WHEEL = {"right": 0, "left": 1}
LATERAL_ROW = 2
STATUS_NAMES = ("OK", "SWITCHED", "TIPPED", "NO_MODE", "BAD_INPUT", "SWITCH_LIMIT")


def step_modes(fns: dict[str, Generated]) -> list[dict]:
    """The modes as the C stepper sees them, in the order the mode selection tries them
    (wmrgen/hybrid.py: most contact rows held first, manifest order among equals), with
    each guard's role from its label (the rules of hybrid.mode_infos)."""
    modes = []
    for m in MODE_NAMES:
        stuck = MODES[m]
        rows = sorted({ROW_OF_WHEEL[w] for w in stuck} | ({LATERAL_ROW} if stuck else set()))
        labels = fns[f"{m}_outputs"].labels["guard"]
        kinds, wheels = [], []
        for label in labels:
            if label.startswith("margin_") and label != "margin_vehicle":
                kinds.append("margin")
            elif label.startswith("speed_"):
                kinds.append("speed")
            elif label in ("N_r", "N_l"):
                kinds.append("tip")
            else:
                kinds.append("report")
            wheel = {"speed_r": 0, "speed_l": 1}.get(label, -1)
            wheels.append(wheel)
        sliding = [ROW_OF_WHEEL[w] for w in ("right", "left") if w not in stuck]
        modes.append({"name": m, "rows": rows, "sliding": sliding, "lateral_slides": not stuck,
                      "guards": list(labels), "kinds": kinds, "wheels": wheels})
    modes.sort(key=lambda mo: -len(mo["rows"]))  # stable: manifest order among equals
    return modes


def _fill(template: str, values: dict[str, str], prec: emit_c.Precision) -> str:
    """@NAME@ -> values[NAME]; @L:1e-6@ -> a literal of the precision; @M:fabs@ -> its math function."""
    text = re.sub(r"@L:([^@]+)@", lambda m: prec.lit(float(m.group(1))), template)
    text = re.sub(r"@M:([a-z0-9]+)@", lambda m: prec.fn(m.group(1)), text)

    def name(m):
        if m.group(1) not in values:
            raise KeyError(f"template placeholder @{m.group(1)}@ has no value")
        return values[m.group(1)]
    text = re.sub(r"@([A-Z_]+)@", name, text)
    assert "@" not in text.replace("@{", ""), "unfilled template placeholder"
    return text


def _dispatch(prefix: str, modes: list[dict], signatures: dict, prec: emit_c.Precision) -> str:
    """mode_rhs and mode_outputs: one switch over the modes calling the generated functions."""
    P, S, R = prefix, prec.suffix, prec.ctype
    U = prefix.upper()
    rhs = [f"static void mode_rhs(int mode, const {R} x[NX], const {R} u[2], const {R} p[NP], {R} xdot[NX])",
           "{", "    switch (mode) {"]
    outs = [f"static void mode_outputs(int mode, const {R} x[NX], const {R} u[2], const {R} p[NP], {R} guard[MAXG],",
            f"                         {R} traction[4])", "{", "    switch (mode) {"]
    for mo in modes:
        case = f"    case {U}_MODE_{mo['name'].upper()}:"
        rhs += [case, f"        (void){P}_{mo['name']}_rhs{S}(x, u, p, xdot);", "        break;"]
        sig = signatures[f"{mo['name']}_outputs"]
        assert [n for n, _ in sig["inputs"]] == ["x", "u", "p"]
        local, args = [], []
        for name, rows, cols in sig["outputs"]:
            if name in ("guard", "traction"):
                assert (name == "traction" and rows * cols == 4) or (name == "guard" and rows == len(mo["guards"]))
                args.append(name)
            else:
                local.append(f"{name}[{rows * cols}]")
                args.append(name)
        outs += [case + " {", f"        {R} {', '.join(local)};",
                 f"        (void){P}_{mo['name']}_outputs{S}(x, u, p, {', '.join(args)});", "        break;", "    }"]
    rhs += ["    default:", "        break;", "    }", "}"]
    outs += ["    default:", "        break;", "    }", "}"]
    return "\n".join(rhs + [""] + outs)


def _tables(spec: ModelSpec, modes: list[dict], prec: emit_c.Precision) -> str:
    maxg = max(len(mo["guards"]) for mo in modes)
    R = prec.ctype
    kind_c = {"report": "G_REPORT", "margin": "G_MARGIN", "speed": "G_SPEED", "tip": "G_TIP"}

    def table(decl, cells):
        return decl + " = {\n" + ",\n".join(f"    {{{', '.join(c)}}}" for c in cells) + "\n};"

    def pad(v, fill):
        return list(v) + [fill] * (maxg - len(v))
    lines = [
        "/* Per mode, in the enum order: contact rows held at zero slip (the velocity_reset selection). */",
        table(f"static const {R} SELECT[NM][3]",
              [[prec.lit(1.0 if k in mo["rows"] else 0.0) for k in range(3)] for mo in modes]),
        "static const int N_STUCK[NM] = {" + ", ".join(str(len(mo["rows"])) for mo in modes) + "};",
        "/* Sliding wheels (rows 0: right, 1: left) and whether they slide laterally too (2-D Coulomb). */",
        "static const int N_SLIDING[NM] = {" + ", ".join(str(len(mo["sliding"])) for mo in modes) + "};",
        table("static const int SLIDING[NM][2]",
              [[str(w) for w in mo["sliding"] + [-1] * (2 - len(mo["sliding"]))] for mo in modes]),
        "static const int LATERAL_SLIDES[NM] = {" + ", ".join(str(int(mo["lateral_slides"])) for mo in modes) + "};",
        "/* Guards of <mode>_outputs: count, role (from the labels), wheel of a speed guard, labels. */",
        "static const int N_GUARDS[NM] = {" + ", ".join(str(len(mo["guards"])) for mo in modes) + "};",
        table("static const signed char GUARD_KIND[NM][MAXG]",
              [pad([kind_c[k] for k in mo["kinds"]], "G_REPORT") for mo in modes]),
        table("static const signed char GUARD_WHEEL[NM][MAXG]", [pad([str(w) for w in mo["wheels"]], "-1") for mo in modes]),
        table("static const char *const GUARD_LABELS[NM][MAXG]",
              [pad([f'"{g}"' for g in mo["guards"]], '""') for mo in modes]),
        "static const char *const MODE_NAMES[NM] = {" + ", ".join(f'"{mo["name"]}"' for mo in modes) + "};",
        "static const char *const STATUS_NAMES[] = {" + ", ".join(f'"{s}"' for s in STATUS_NAMES) + "};",
        f"/* Parameter values of {spec.source_name}. */",
        f"static const {R} DEFAULTS[NP] = {{" + ", ".join(prec.lit(q.value) for q in spec.parameters) + "};",
    ]
    return "\n".join(lines)


def c_step_files(d: Derivation, fns: dict[str, Generated], signatures: dict) -> dict[str, str]:
    """wmrgen_<model>_step{,_f}.{c,h} and example_<model>.c from derive/templates/."""
    spec = d.spec
    prefix = f"wmrgen_{spec.name}"
    U = prefix.upper()
    modes = step_modes(fns)
    symbols = [q.symbol for q in spec.parameters]
    macro = {s: f"{U}_P_{re.sub(r'[^A-Za-z0-9]', '_', s).upper()}" for s in symbols}
    if len(set(macro.values())) != len(macro):
        raise ValueError(f"parameter names collide as C macros: {symbols}")
    param_macros = "\n".join(f"#define {macro[q.symbol]} {k} /* {q.symbol} [{q.unit}] */"
                             for k, q in enumerate(spec.parameters))
    mode_enum = "\n".join(f"    {U}_MODE_{mo['name'].upper()} = {k}{',' if k + 1 < len(modes) else ''} "
                           f"/* {mo['name']}: {MODE_DOC[mo['name']]} */" for k, mo in enumerate(modes))
    out = {}
    for prec in (emit_c.DOUBLE, emit_c.FLOAT):
        base = f"{prefix}_step{prec.suffix}"
        pre = _preamble(spec, f"Fixed-step hybrid simulation (RK4, mode switching) of the {spec.description}.",
                        prec.name, "derive/templates/step.{c,h}.in")
        values = {"PREAMBLE": pre.rstrip("\n"), "GUARD": f"{base.upper()}_H", "DYN_HEADER": f"{prefix}{prec.suffix}.h",
                  "STEP_HEADER": f"{base}.h", "P": prefix, "PU": U, "S": prec.suffix, "R": prec.ctype,
                  "MODE_ENUM": mode_enum, "N_MODES": str(len(modes)), "PARAM_MACROS": param_macros,
                  "MODEL_FILE": spec.source_name, "MAXG": str(max(len(mo["guards"]) for mo in modes)),
                  "TABLES": _tables(spec, modes, prec), "DISPATCH": _dispatch(prefix, modes, signatures, prec),
                  "FALLBACK_PARENT": "NOSLIP", "EPS": "DBL_EPSILON" if prec.name == "double" else "FLT_EPSILON",
                  "LOOK_AHEAD": prec.lit(1e-6 if prec.name == "double" else 1e-4)}
        out[f"c/{base}.h"] = _fill((TEMPLATES / "step.h.in").read_text(), values, prec)
        out[f"c/{base}.c"] = _fill((TEMPLATES / "step.c.in").read_text(), values, prec)
    friction = [s for s in symbols if s == "mu" or s.startswith("mu_")]
    pre = _preamble(spec, f"Example program for {prefix}_step.h (the paper's Case III).",
                    "double, or float with -DWMRGEN_EXAMPLE_FLOAT", "derive/templates/example.c.in")
    values = {"PREAMBLE": pre.rstrip("\n"), "P": prefix, "PU": U, "MODEL": spec.name,
              "EXAMPLE_C": f"example_{spec.name}.c", "STEP_C": f"{prefix}_step.c", "DYN_C": f"{prefix}.c",
              "STEP_F_C": f"{prefix}_step_f.c", "DYN_F_C": f"{prefix}_f.c", "STEP_H": f"{prefix}_step.h",
              "STEP_F_H": f"{prefix}_step_f.h",
              "SET_FRICTION": "\n".join(f"    p[{macro[s]}] = (real)0.7; /* {s} */" for s in friction)}
    out[f"c/example_{spec.name}.c"] = _fill((TEMPLATES / "example.c.in").read_text(), values, emit_c.DOUBLE)
    return out


# --- Everything for one model ------------------------------------------------

def render_model(spec: ModelSpec, out_root: Path | None = None) -> tuple[dict[str, bytes], dict]:
    """All files of one model, relative to <out_root>/<model>/, and timing/info.

    out_root only decides how the manifest refers to the model file (a path relative to
    the model folder, so that the runtime can find it and notice edits); nothing else
    depends on where the files go."""
    t0 = time.perf_counter()
    d = derive_model(spec)
    t_derive = time.perf_counter() - t0
    t0 = time.perf_counter()
    fns = casadi_functions(d)
    files: dict[str, bytes] = {}
    functions_meta = {}
    op_counts = {}
    for name, g in fns.items():
        data = _saved_bytes(g.function)
        files[f"casadi/{name}.casadi"] = data
        functions_meta[name] = {"file": f"casadi/{name}.casadi", "sha256": hashlib.sha256(data).hexdigest(),
                                "doc": g.doc, "instructions": g.function.n_instructions(), **_io(g.function, g.labels)}
    for key, prog in d.programs.items():
        op_counts[key] = {"sympy_ops": prog.op_count(), "steps": len(prog.steps)}
        if f"{key}_rhs" in fns:
            op_counts[key]["casadi_instructions"] = fns[f"{key}_rhs"].function.n_instructions()
    t_casadi = time.perf_counter() - t0
    t0 = time.perf_counter()
    c_text, c_signatures = c_files(d, fns)
    for rel, text in c_text.items():
        files[rel] = text.encode()
    t_c = time.perf_counter() - t0
    files["equations.md"] = render_equations(d.mech, d.bf, {k: d.programs[k] for k in (*MODE_NAMES, "slip_smooth")},
                                             op_counts).encode()
    if d.check is not None:
        files["paper_check.md"] = render_markdown(d.check).encode()
        files["paper_check.json"] = d.check.as_json().encode()
    model_text = Path(spec.path).read_bytes()
    manifest = {
        "generator": "wmrgen derive", "wmrgen": WMRGEN_VERSION, "sympy": PINNED["sympy"], "casadi": PINNED["casadi"],
        "model": {"name": spec.name, "description": spec.description, "file": spec.source_name,
                  "path": _relative_model_path(spec, out_root),
                  "file_sha256": hashlib.sha256(model_text).hexdigest(), "structure": spec.structure(),
                  "structure_hash": spec.structure_hash()},
        "parameters": [p.as_dict() for p in spec.parameters],
        "state": list(STATE_LABELS), "input": list(INPUT_LABELS),
        "modes": {m: {"doc": MODE_DOC[m], "sticking": list(MODES[m])} for m in MODE_NAMES},
        "functions": functions_meta, "op_counts": op_counts,
        "c_files": sorted(k for k in files if k.startswith("c/")),
        "c_prefix": f"wmrgen_{spec.name}", "c_functions": c_signatures,
        "paper_discrepancies": d.check.discrepancies if d.check is not None else None,
        # every file of the model folder the pipeline wrote (what it owns, see derive/tree.py)
        "files": {rel: sha256(data) for rel, data in sorted(files.items())},
    }
    files["manifest.json"] = (json.dumps(manifest, indent=1) + "\n").encode()
    info = {"derive_s": t_derive, "casadi_s": t_casadi, "c_s": t_c, **d.timings}
    return files, info


def _relative_model_path(spec: ModelSpec, out_root: Path | None) -> str:
    """The model file as seen from <out_root>/<model>/ (posix, relative)."""
    import os
    folder = (Path(out_root) if out_root is not None else Path(__file__).resolve().parent.parent / "generated")
    folder = (folder / spec.name).resolve()
    return Path(os.path.relpath(Path(spec.path).resolve(), folder)).as_posix()


def c_readme(model: str) -> list[str]:
    """The C part of generated/README.md (build and usage of c/), with `model` as the example."""
    P, U = f"wmrgen_{model}", f"WMRGEN_{model.upper()}"
    return f"""
## C code (`<model>/c/`)

C99, no heap, no static state, no dependencies beyond `<math.h>`; every file has a do-not-modify
preamble.  `_f` files are the single-precision build (float literals and `sinf`, `sqrtf`, ...:
no double arithmetic anywhere, for an FPU like the Cortex-M4F's).

| file | what |
|---|---|
| `wmrgen_<model>.{{c,h}}`, `wmrgen_<model>_f.{{c,h}}` | the dynamics: per mode `_rhs`, `_rhs_cf` (xdot and the constraint forces in one pass), `_outputs`, `_implicit`, the Jacobian blocks `_jac_x`, `_jac_u`, `_jac_p`; `slip_velocities`, `energy`, `kinematics`, `velocity_reset` |
| `wmrgen_<model>_step.{{c,h}}`, `wmrgen_<model>_step_f.{{c,h}}` | a fixed-step hybrid simulation: RK4 in the current contact mode, mode switching by the rules of `wmrgen/hybrid.py` |
| `example_<model>.c` | example program: the paper's Case III for 10 s |

Signatures, sizes and operation counts of the dynamics functions are in the headers and in
`manifest.json` (`c_functions`).  Arrays are dense, matrices row-major; all functions return 0.

**Two-stage functions.**  `<mode>_jac_p` and `<mode>_rhs_cf` also come as
`<name>_prepare(p, c)` and `<name>_eval(x, u, c, ...)`: `_prepare` computes the values that
depend on the parameters only (`c`, of length `{U}_<NAME>_NC`), once per parameter set;
`_eval` then gives the same result as `<name>(x, u, p, ...)` at a lower cost per state.

### Build and run the example

```bash
cd generated/{model}/c
gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 example_{model}.c {P}_step.c {P}.c -lm -o example
./example    # t, x, y, phi and the mode every 0.5 s, and every mode switch
# single precision:
gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -DWMRGEN_EXAMPLE_FLOAT example_{model}.c {P}_step_f.c {P}_f.c -lm
```

### The simulation step

```c
#include "{P}_step.h"

{P}_sim sim;
double p[{U}_NP], x0[{U}_NX] = {{0}}, u[2] = {{3.0, 5.0}};
{P}_default_parameters(p);           /* the model file's values; indices {U}_P_<NAME> */
if ({P}_sim_init(&sim, x0, u, p) != {U}_SIM_OK) {{ /* no consistent mode / bad input */ }}
for (k = 0; k < 10000; ++k) {{
    int status = {P}_sim_step(&sim, u, p, 1e-3);   /* u held over the step */
    if (status == {U}_SIM_SWITCHED) {{ /* sim.switch_log[0 .. sim.step_switches - 1] */ }}
    else if (status != {U}_SIM_OK) {{ break; /* TIPPED, NO_MODE, BAD_INPUT, SWITCH_LIMIT */ }}
}}
/* sim.t, sim.x[13], sim.mode ({U}_MODE_NOSLIP, _SLIP_R, _SLIP_L, _SLIP), sim.steps, sim.switches */
```

- `{P}_sim_step_law` / `{P}_sim_init_law` take a torque law `void law(t, x, context, u)`, evaluated
  at every RK4 stage, instead of constant torques.
- Within a step: RK4 on the mode's right-hand side plus the runtime's drift correction
  gamma (P(x) - x) (P: the velocity reset onto the mode's rolling constraints, gamma = 50/s).
  The mode's exit guards (friction margins below 0, slip speeds below `v_stick`) and the normal
  loads (below 0: the robot tips) are checked at the end; a crossing is located by bisection to
  `event_tol` (1e-9 s), the next mode is chosen as `wmrgen.hybrid.Simulator.select_mode` does, and
  the rest of the step is integrated in it.  While a wheel slides in two dimensions with a very
  small slip the step is split into sub-steps (see the header).
- Options (`gamma`, `v_stick`, `v_seed`, `event_tol`, `max_bisections`, `max_switches_per_step`) are
  fields of the struct, set by `_sim_init` (gamma, v_stick, v_seed: the Python runtime's defaults).
- Status codes: `OK`, `SWITCHED` (step done, with switches), `TIPPED`, `NO_MODE`, `BAD_INPUT`
  (non-finite x, u, p or torques, h <= 0), `SWITCH_LIMIT`; from `TIPPED` on, the step stopped early
  and `sim` holds the state where it stopped.
""".splitlines()


def default_models(root: Path) -> list[Path]:
    return sorted((root / "models").glob("*.toml"))


def _render_path(args: tuple[str, Path | None]):
    return render_model(load_model(args[0]), args[1])


def render_all(model_paths: list[Path], jobs: int = 1, out_root: Path | None = None) -> tuple[dict[str, bytes], dict]:
    """Validate every model file first, then derive them all (``jobs`` in parallel;
    the output does not depend on it)."""
    specs = [load_model(p) for p in model_paths]
    names = [s.name for s in specs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ModelFileError(model_paths[names.index(sorted(dup)[0])], "model.name",
                             f"two model files share the model name {sorted(dup)[0]!r}")
    if jobs > 1 and len(specs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=min(jobs, len(specs)),
                                 mp_context=multiprocessing.get_context("fork")) as pool:
            results = list(pool.map(_render_path, [(s.path, out_root) for s in specs]))
    else:
        results = [render_model(spec, out_root) for spec in specs]
    files, info = {}, {}
    for spec, (f, i) in zip(specs, results):
        files.update({f"{spec.name}/{k}": v for k, v in f.items()})
        info[spec.name] = i
    return files, info


def index_readme(out_root: Path, files: dict[str, bytes]) -> str:
    """The index README of an output folder: every model folder it will hold (the ones
    just rendered and the ones already there), and how to build and use the C code."""
    models: dict[str, dict] = {}
    for folder in sorted(Path(out_root).glob("*/manifest.json")):
        man = read_manifest(folder.parent)
        if man and man.get("generator") == "wmrgen derive" and isinstance(man.get("model"), dict):
            models[folder.parent.name] = man
    for rel, data in files.items():
        if rel.endswith("/manifest.json") and rel.count("/") == 1:
            models[rel.split("/")[0]] = json.loads(data)
    lines = [INDEX_MARK, "# Generated models", "",
             "Written by `wmrgen derive`; do not edit.  Regenerate with `wmrgen derive`, check with",
             "`wmrgen derive --check`.  The pipeline owns only the files each model's `manifest.json` lists",
             "(and this index); anything else in these folders is left alone.", "",
             "| model | description | files |", "|---|---|---|"]
    for name in sorted(models):
        man = models[name]
        extra = ", paper_check.md" if man.get("paper_discrepancies") is not None else ""
        lines.append(f"| `{name}` | {man['model'].get('description', '')} | equations.md, manifest.json, casadi/, "
                     f"c/{extra} |")
    lines += c_readme(sorted(models)[0] if models else "paper")
    return "\n".join(lines) + "\n"
