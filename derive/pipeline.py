"""The pipeline behind `wmrgen derive`: model file -> everything in generated/.

Output is a dict {relative path: bytes}; writing and checking compare those
bytes with the tree on disk.  Nothing depends on time, host, or hash seeds, so
two runs give byte-identical files.
"""

from __future__ import annotations

import difflib
import hashlib
import json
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
from .model_file import ModelFileError, ModelSpec, load_model
from .modes import MODE_DOC, MODES, BodyFrame, body_frame, energy_program, implicit_program, kinematics_program, \
    mode_program, velocity_reset_program
from .paper import transcribe
from .program import Program
from .symbols import INPUT_LABELS, STATE_LABELS, Symbols
from .to_casadi import program_function

WMRGEN_VERSION = "0.1.0"
PINNED = {"sympy": "1.14.0", "casadi": "3.8.2"}
MODE_NAMES = tuple(MODES)  # slip, noslip, slip_r, slip_l


class VersionMismatch(RuntimeError):
    pass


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

def _preamble(spec: ModelSpec, what: str, precision: str) -> str:
    return ("/* Generated by `wmrgen derive` (derive/emit_c.py) -- DO NOT MODIFY.\n"
            f" * {what}\n"
            f" * Model: {spec.name} ({spec.source_name}), structure {spec.structure_hash()}.\n"
            f" * wmrgen {WMRGEN_VERSION}, SymPy {PINNED['sympy']}, CasADi {PINNED['casadi']}; "
            f"precision: {precision}.  C99, no dynamic allocation, no static state. */\n")


def c_files(d: Derivation, fns: dict[str, Generated]) -> tuple[dict[str, str], dict]:
    """C sources and headers (double and float) and the C functions' signatures."""
    spec = d.spec
    prefix = f"wmrgen_{spec.name}"
    out = {}
    signatures = {}
    for prec in (emit_c.DOUBLE, emit_c.FLOAT):
        cfns = []
        for name, g in fns.items():
            if not g.in_c:
                continue
            if name.endswith("_jacobian"):
                # One C function per Jacobian block (each is used on its own).
                f = g.function
                sx_in = f.sx_in()
                res = f.call(sx_in)
                for i in range(f.n_out()):
                    part = ca.Function(f"{name[:-9]}_jac_{f.name_out(i)[4:]}", sx_in, [res[i]],
                                       [f.name_in(k) for k in range(f.n_in())], [f.name_out(i)], {"cse": True})
                    cfns.append(emit_c.translate(part, part.name(), f"{g.doc}: {f.name_out(i)}", prec))
                    signatures.setdefault(part.name(), {"casadi": name, "outputs_of": [f.name_out(i)]})
            else:
                cfns.append(emit_c.translate(g.function, name, g.doc, prec))
                signatures.setdefault(name, {"casadi": name, "outputs_of": [g.function.name_out(i)
                                                                            for i in range(g.function.n_out())]})
        for fn in cfns:
            signatures[fn.name].update({"inputs": [[n, k] for n, k in fn.inputs],
                                        "outputs": [[n, r, c] for n, (r, c) in fn.outputs],
                                        f"operations_{prec.name}": fn.n_operations})
        base = f"{prefix}{prec.suffix}"
        pre = _preamble(spec, f"Dynamics of the {spec.description}.", prec.name)
        guard = f"{base.upper()}_H"
        sizes = [f"#define {prefix.upper()}_NX {len(STATE_LABELS)}", f"#define {prefix.upper()}_NU {len(INPUT_LABELS)}",
                 f"#define {prefix.upper()}_NP {len(spec.parameters)}"]
        defines = [f"#ifndef {prefix.upper()}_NX", *sizes, "#endif"]
        doc = ["State x (index: name): " + ", ".join(f"{i}: {n}" for i, n in enumerate(STATE_LABELS)) + ".",
               "Input u: 0: T_r, 1: T_l (wheel torques, N m).",
               "Parameters p: " + ", ".join(f"{i}: {q.symbol} [{q.unit}]" for i, q in enumerate(spec.parameters)) + ".",
               "Modes: " + "; ".join(f"{m}: {MODE_DOC[m]}" for m in MODE_NAMES) + "."]
        out[f"c/{base}.h"] = emit_c.render_header(prefix, guard, cfns, prec, pre, defines, doc)
        out[f"c/{base}.c"] = emit_c.render_source(prefix, cfns, prec, pre, f"{base}.h")
    return out, signatures


# --- Everything for one model ------------------------------------------------

def render_model(spec: ModelSpec) -> tuple[dict[str, bytes], dict]:
    """All files of one model, relative to generated/<model>/, and timing/info."""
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
                  "file_sha256": hashlib.sha256(model_text).hexdigest(), "structure": spec.structure(),
                  "structure_hash": spec.structure_hash()},
        "parameters": [p.as_dict() for p in spec.parameters],
        "state": list(STATE_LABELS), "input": list(INPUT_LABELS),
        "modes": {m: {"doc": MODE_DOC[m], "sticking": list(MODES[m])} for m in MODE_NAMES},
        "functions": functions_meta, "op_counts": op_counts,
        "c_files": sorted(k for k in files if k.startswith("c/")),
        "c_prefix": f"wmrgen_{spec.name}", "c_functions": c_signatures,
        "paper_discrepancies": d.check.discrepancies if d.check is not None else None,
    }
    files["manifest.json"] = (json.dumps(manifest, indent=1) + "\n").encode()
    info = {"derive_s": t_derive, "casadi_s": t_casadi, "c_s": t_c, **d.timings}
    return files, info


def default_models(root: Path) -> list[Path]:
    return sorted((root / "models").glob("*.toml"))


def _render_path(path: str):
    return render_model(load_model(path))


def render_all(model_paths: list[Path], jobs: int = 1) -> tuple[dict[str, bytes], dict]:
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
            results = list(pool.map(_render_path, [s.path for s in specs]))
    else:
        results = [render_model(spec) for spec in specs]
    files, info = {}, {}
    for spec, (f, i) in zip(specs, results):
        files.update({f"{spec.name}/{k}": v for k, v in f.items()})
        info[spec.name] = i
    index = ["# generated/", "", "Written by `wmrgen derive`; do not edit.  Regenerate with `wmrgen derive`,",
             "check with `wmrgen derive --check`.", "", "| model | description | files |", "|---|---|---|"]
    for spec in specs:
        index.append(f"| `{spec.name}` | {spec.description} | equations.md, manifest.json, casadi/, c/"
                     + (", paper_check.md" if not spec.per_wheel else "") + " |")
    files["README.md"] = ("\n".join(index) + "\n").encode()
    return files, info


def _managed(out_root: Path, files: dict[str, bytes]) -> set[str]:
    """Files on disk under the model folders that the pipeline owns."""
    present = set()
    for top in {k.split("/")[0] for k in files if "/" in k}:
        base = out_root / top
        if base.is_dir():
            present |= {p.relative_to(out_root).as_posix() for p in base.rglob("*") if p.is_file()}
    if (out_root / "README.md").exists():
        present.add("README.md")
    return present


def diff_tree(files: dict[str, bytes], out_root: Path) -> list[str]:
    """Human-readable differences between the rendered files and the tree."""
    problems = []
    for rel in sorted(files):
        path = out_root / rel
        if not path.exists():
            problems.append(f"missing: {rel}")
            continue
        old = path.read_bytes()
        if old != files[rel]:
            try:
                a, b = old.decode().splitlines(), files[rel].decode().splitlines()
                diff = list(difflib.unified_diff(a, b, f"generated/{rel} (on disk)", f"generated/{rel} (regenerated)",
                                                 lineterm="", n=1))
                problems.append(f"out of date: {rel}\n" + "\n".join(diff[:40]) + ("\n..." if len(diff) > 40 else ""))
            except UnicodeDecodeError:
                problems.append(f"out of date: {rel} (binary)")
    for rel in sorted(_managed(out_root, files) - set(files)):
        problems.append(f"stale (no longer generated): {rel}")
    return problems


def write_tree(files: dict[str, bytes], out_root: Path) -> int:
    """Write changed files, remove stale ones; returns the number of files changed."""
    changed = 0
    for rel in sorted(_managed(out_root, files) - set(files)):
        (out_root / rel).unlink()
        changed += 1
    for rel, data in sorted(files.items()):
        path = out_root / rel
        if path.exists() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        changed += 1
    return changed
