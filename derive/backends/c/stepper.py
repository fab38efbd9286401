"""The C backend's files filled from templates/: the fixed-step hybrid stepper
wmrgen_<model>_step{,_f}.{c,h} and the example program."""

from __future__ import annotations

import re
from pathlib import Path

from wmrgen.model_file import ModelSpec

from ...derivation import Derivation
from ..casadi import Built
from . import emit as emit_c
from .dynamics import preamble

TEMPLATES = Path(__file__).resolve().parent / "templates"
STATUS_NAMES = ("OK", "SWITCHED", "TIPPED", "NO_MODE", "BAD_INPUT", "SWITCH_LIMIT")


def step_modes(d: Derivation, fns: dict[str, Built]) -> list[dict]:
    """The modes as the C stepper sees them, in the order the mode selection tries them
    (most contact rows held first, manifest order among equals), with each guard's role."""
    from ...contacts.modes import held_rows
    spec = d.spec
    names = [w.name for w in spec.wheels]
    modes = []
    for m in d.modes:
        labels = fns[f"{m.name}_outputs"].labels["guard"]
        kinds, wheels = [], []
        for label in labels:
            if label.startswith("margin_") and label != "margin_vehicle":
                kinds.append("margin")
            elif label.startswith("speed_"):
                kinds.append("speed")
            elif label.startswith("N_"):
                kinds.append("tip")
            else:
                kinds.append("report")
            wheels.append(names.index(label[6:]) if label.startswith("speed_") else -1)
        sliding = [names.index(w) for w in m.sliding]
        modes.append({"name": m.name, "doc": m.doc, "rows": sorted(held_rows(spec, m)), "sliding": sliding,
                      "lateral_slides": not m.rolling, "guards": list(labels), "kinds": kinds, "wheels": wheels})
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


def c_step_files(d: Derivation, fns: dict[str, Built], signatures: dict) -> dict[str, str]:
    """wmrgen_<model>_step{,_f}.{c,h} and example_<model>.c from derive/templates/."""
    spec = d.spec
    prefix = f"wmrgen_{spec.name}"
    U = prefix.upper()
    modes = step_modes(d, fns)
    symbols = [q.symbol for q in spec.parameters]
    macro = {s: f"{U}_P_{re.sub(r'[^A-Za-z0-9]', '_', s).upper()}" for s in symbols}
    if len(set(macro.values())) != len(macro):
        raise ValueError(f"parameter names collide as C macros: {symbols}")
    param_macros = "\n".join(f"#define {macro[q.symbol]} {k} /* {q.symbol} [{q.unit}] */"
                             for k, q in enumerate(spec.parameters))
    mode_enum = "\n".join(f"    {U}_MODE_{mo['name'].upper()} = {k}{',' if k + 1 < len(modes) else ''} "
                           f"/* {mo['name']}: {mo['doc']} */" for k, mo in enumerate(modes))
    out = {}
    for prec in (emit_c.DOUBLE, emit_c.FLOAT):
        base = f"{prefix}_step{prec.suffix}"
        pre = preamble(spec, f"Fixed-step hybrid simulation (RK4, mode switching) of the {spec.description}.",
                        prec.name, "derive/backends/c/templates/step.{c,h}.in")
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
    pre = preamble(spec, f"Example program for {prefix}_step.h (the paper's Case III).",
                    "double, or float with -DWMRGEN_EXAMPLE_FLOAT", "derive/backends/c/templates/example.c.in")
    values = {"PREAMBLE": pre.rstrip("\n"), "P": prefix, "PU": U, "MODEL": spec.name,
              "EXAMPLE_C": f"example_{spec.name}.c", "STEP_C": f"{prefix}_step.c", "DYN_C": f"{prefix}.c",
              "STEP_F_C": f"{prefix}_step_f.c", "DYN_F_C": f"{prefix}_f.c", "STEP_H": f"{prefix}_step.h",
              "STEP_F_H": f"{prefix}_step_f.h",
              "SET_FRICTION": "\n".join(f"    p[{macro[s]}] = (real)0.7; /* {s} */" for s in friction)}
    out[f"c/example_{spec.name}.c"] = _fill((TEMPLATES / "example.c.in").read_text(), values, emit_c.DOUBLE)
    return out


# --- Everything for one model ------------------------------------------------
