"""The C backend's hybrid core: wmrgen_<model>_hybrid{,_f}.{c,h} from templates/hybrid.*.in
(and, in double precision, templates/run.c.in), with the tables of the hybrid spec and
a dispatch over the modes' generated functions; and the example program.

The tables are data from derive/hybrid/spec.py (modes, held rows, sliding wheels,
crossing roles, thresholds); the templates are the one core: nothing here or there
holds a switching rule of its own.
"""

from __future__ import annotations

import re
from pathlib import Path

from wmrgen.base import c_emit as emit_c
from wmrgen.base.errors import ModelFileError

from ...catalogue import core_rhs
from ...contacts.kernels import C_CONSTANT_FIELDS, C_KERNEL_FIELDS, structured_table
from ...derivation import Derivation
from ...hybrid.spec import APPROXIMATE, CORE_STATUSES, RECORD_FIELDS, ROLE_CODE, STATUS_MASK, THRESHOLDS, HybridSpec
from ..casadi import Built
from .dynamics import preamble

TEMPLATES = Path(__file__).resolve().parent / "templates"
MAX_SUBSTEPS = 64  # the embedded step's work bound (sub-steps per step); see hybrid.h.in
MAX_SWITCHES_STEP = 8
EVENT_TOL = {"double": 1e-9, "float": 1e-6}


def fill(template: str, values: dict[str, str], prec: emit_c.Precision) -> str:
    """@NAME@ -> values[NAME]; @L:1e-6@ -> a literal of the precision; @M:fabs@ -> its math function."""
    text = re.sub(r"@L:([^@]+)@", lambda m: prec.lit(float(m.group(1))), template)
    text = re.sub(r"@M:([a-z0-9]+)@", lambda m: prec.fn(m.group(1)), text)

    def name(m: re.Match[str]) -> str:
        # the templates ship with the emitter: a placeholder without a value is a bug here
        assert m.group(1) in values, f"template placeholder @{m.group(1)}@ has no value"
        return values[m.group(1)]
    text = re.sub(r"@([A-Z_]+)@", name, text)
    assert "@" not in text.replace("@{", ""), "unfilled template placeholder"
    return text


def _enum_line(entry: str, doc: str) -> str:
    """An enum entry with its comment wrapped to 110 columns."""
    import textwrap
    head = f"    {entry:<22} "
    lines = textwrap.wrap(doc, 110 - len(head) - 3)
    return "\n".join([head + "/* " + lines[0]] + [" " * len(head) + " * " + ln for ln in lines[1:]]) + " */"


def _table(decl: str, rows: list[list[str]]) -> str:
    return decl + " = {\n" + ",\n".join("    {" + ", ".join(r) + "}" for r in rows) + "\n};"


def _speed_crossing(m, wheel: str) -> int:
    """The index of a sliding wheel's slip-speed crossing in its mode (-1: none)."""
    return next((k for k, c in enumerate(m.crossings) if c.role == "slip_speed" and c.contact == wheel), -1)


def _tables(d: Derivation, hs: HybridSpec, prec: emit_c.Precision) -> str:
    spec = d.spec
    R = prec.ctype
    nr, nw = len(hs.rows), len(hs.wheels)
    maxc = max(len(m.crossings) for m in hs.modes)
    wheel_index = {w: k for k, w in enumerate(hs.wheels)}
    row = {r: k for k, r in enumerate(hs.rows)}

    def pad(v: list[str], n: int, fill: str) -> list[str]:
        return list(v) + [fill] * (n - len(v))
    maxs = max(1, max(len(m.sliding) for m in hs.modes))
    noslip = next((m.index for m in hs.modes if not m.sliding), -1)  # -1: none (the smooth law)
    lines = [
        "/* Per mode (the manifest's order): the wheel rows it holds (the velocity_reset selection). */",
        "static const int N_HELD[NM] = {" + ", ".join(str(len(m.held)) for m in hs.modes) + "};",
        _table(f"static const {R} HELD[NM][NR]", [[prec.lit(1.0 if k in m.held else 0.0) for k in range(nr)]
                                                  for m in hs.modes]),
        "/* Its crossing values: count, role (1 stick margin, 2 slip speed, 3 load), the wheel of a",
        " * wheel's margin (-1 otherwise), labels. */",
        "static const int N_CROSS[NM] = {" + ", ".join(str(len(m.crossings)) for m in hs.modes) + "};",
        _table("static const signed char ROLE[NM][MAXC]",
               [pad([str(ROLE_CODE[c.role]) for c in m.crossings], maxc, "0") for m in hs.modes]),
        _table("static const char *const CROSS_LABELS[NM][MAXC]",
               [pad([f'"{c.label}"' for c in m.crossings], maxc, '""') for m in hs.modes]),
        "/* Its sliding wheels: their longitudinal row, their axle's lateral row when they slide in",
        " * two dimensions (-1: longitudinally only), the wheel. */",
        "static const int N_SLIDING[NM] = {" + ", ".join(str(len(m.sliding)) for m in hs.modes) + "};",
        _table(f"static const int SLIDE_LON[NM][{maxs}]",
               [pad([str(row[f"lon_{w}"]) for w, _, _ in m.sliding], maxs, "-1") for m in hs.modes]),
        _table(f"static const int SLIDE_LAT[NM][{maxs}]",
               [pad([str(row[f"lat_{a}"] if lat else -1) for _, a, lat in m.sliding], maxs, "-1")
                for m in hs.modes]),
        "/* ... and the index of their slip-speed crossing (-1: none). */",
        _table(f"static const int SLIDE_CROSS[NM][{maxs}]",
               [pad([str(_speed_crossing(m, w)) for w, _, _ in m.sliding], maxs, "-1") for m in hs.modes]),
        "static const char *const MODE_NAMES[NM] = {" + ", ".join(f'"{m.name}"' for m in hs.modes) + "};",
        f"/* Parameter values of {spec.source_name}; the spec's thresholds for fixed-step integration (the",
        " * defaults of _config_default) and for adaptive integration (_config_adaptive, double only). */",
        f"static const {R} P_DEFAULT[NP] = {{" + ", ".join(prec.lit(q.value) for q in spec.parameters) + "};",
        f"static const {R} H_DEFAULT[NH] = {{" + ", ".join(prec.lit(t[2]) for t in THRESHOLDS) + "};",
    ]
    if prec.name == "double":  # the tables only the adaptive run uses
        lines += [
            f"#define MODE_ALL_ROLL {noslip} /* the mode in which every wheel rolls */",
            f"static const {R} H_ADAPTIVE[NH] = {{" + ", ".join(prec.lit(t[1]) for t in THRESHOLDS) + "};",
            "/* For the adaptive run: the wheel of a wheel's friction-margin crossing (-1 otherwise), and",
            " * each sliding wheel. */",
            _table("static const signed char CROSS_WHEEL[NM][MAXC]",
                   [pad([str(wheel_index.get(c.contact, -1) if c.role == "stick_margin" else -1)
                         for c in m.crossings], maxc, "-1") for m in hs.modes]),
            _table(f"static const int SLIDE_WHEEL[NM][{maxs}]",
                   [pad([str(wheel_index[w]) for w, _, _ in m.sliding], maxs, "-1") for m in hs.modes]),
        ]
    del nw
    return "\n".join(lines)




def record_layout(c_signatures: dict, hs: HybridSpec) -> list[tuple[str, int]]:
    sizes: list[tuple[str, int]] | None = None
    for m in hs.modes:
        outs = {n: r * c for n, r, c in c_signatures[f"{m.name}_outputs"]["outputs"]}
        here = [(f, outs[f]) for f in RECORD_FIELDS]
        assert sizes is None or here == sizes, "the recorded fields have the same size in every mode"
        sizes = here
    assert sizes is not None, "a model has modes"
    return sizes


def _record_dispatch(prefix: str, hs: HybridSpec, c_signatures: dict) -> str:
    """mode_record(mode, x, u, p, row): the recorded fields of a sample (double build)."""
    layout = dict(record_layout(c_signatures, hs))
    out = ["static void mode_record(int mode, const double x[NX], const double u[NU], const double p[NP], double *row)",
           "{", "    switch (mode) {"]
    for m in hs.modes:
        sig = c_signatures[f"{m.name}_outputs"]["outputs"]
        decl, args = [], []
        offset = 0
        offsets = {}
        for f in RECORD_FIELDS:
            offsets[f] = offset
            offset += layout[f]
        for name, r, c in sig:
            if name in offsets:
                args.append(f"row + {offsets[name]}")
            else:
                decl.append(f"double s_{name}[{r * c}];")
                args.append(f"s_{name}")
        out += [f"    case {m.index}: {{", "        " + " ".join(decl),
                f"        (void){prefix}_{m.name}_outputs(x, u, p, {', '.join(args)});", "        break;", "    }"]
    out += ["    default:", "        break;", "    }", "}"]
    return "\n".join(out)


def _structured_sizes(d: Derivation, c_signatures: dict) -> dict[str, int]:
    """The sizes of the mode solve, from the kernel's signatures (as wmrgen/structured.py reads them)."""
    kern = {n: r * c for n, r, c in c_signatures["kernel"]["outputs"]}
    W_cols = {n: c for n, _, c in c_signatures["kernel_constants"]["outputs"]}["W"]
    table = structured_table(d.mech, d.modes, d.programs["kernel"])
    return {"N_EQ": W_cols, "N_ROWS": kern["w"], "N_CONTACTS": len(table["contacts"]), "NX": kern["xdot_free"],
            "N_FORCE": len(table["force_states"])}


def _structured_defines(sizes: dict[str, int], prec: emit_c.Precision) -> str:
    """Before the core's first include: the runtime's mode solve (wmrgen/csrc/wm_structured.c,
    included by _structured) static to this file, in the core's precision, with the model's
    sizes fixed (its loops unroll, its temporaries are local arrays)."""
    return "\n".join(["#define WM_STATIC", *(["#define WM_REAL_FLOAT"] if prec.name == "float" else []),
                      *(f"#define WM_{k} {v}" for k, v in sizes.items())])


def _flat(v: list[int]) -> str:
    return "{" + ", ".join(str(i) for i in v) + "}" if v else "{0}"


def _structured(d: Derivation, c_signatures: dict, prec: emit_c.Precision) -> str:
    """The mode solve of the runtime over the generated kernel: the tables (each mode's held rows,
    sliding contacts and castors: the manifest's "structured" table), mode_prepare (a mode's data
    for a parameter set, and the kernel's own parameter stage) and mode_solve (xdot, and the power
    where asked, at a state)."""
    P, S, R = f"wmrgen_{d.spec.name}", prec.suffix, prec.ctype
    table = structured_table(d.mech, d.modes, d.programs["kernel"])
    kern = {n: r * c for n, r, c in c_signatures["kernel"]["outputs"]}
    consts = [(n, r * c) for n, r, c in c_signatures["kernel_constants"]["outputs"]]
    lines = [
        "/* The runtime's mode solve (wmrgen/csrc/wm_structured.c: compile with -I on that folder; the",
        " * defines before the first include fix its sizes and precision and make it static here). */",
        '#include "wm_structured.c"',
        f"#define KERNEL_NC {P.upper()}_KERNEL_NC",
        f"#define MODE_DATA {P.upper()}_MODE_DATA",
        f"#define MODE_IDATA {P.upper()}_MODE_IDATA",
        "",
        "/* Each mode as data (the manifest's \"structured\" table): its held rows; per sliding wheel its",
        " * contact, longitudinal row, lateral row (-1: it slides longitudinally only) and wheel; per",
        " * loaded castor its contact, rows and index. */",
    ]
    castors = [v for c in table["castors"] for v in (c["contact"], c["x_row"], c["y_row"], c["castor"])]
    lines.append(f"static const int CASTOR_ROWS[] = {_flat(castors)};")
    rows = []
    for k, m in enumerate(table["modes"]):
        sliding = [v for s in m["sliding"] for v in (s["contact"], s["lon_row"], s["lat_row"], s["wheel"])]
        lines.append(f"static const int HELD_ROWS_{k}[] = {_flat(m['held'])}, "
                     f"SLIDING_{k}[] = {_flat(sliding)}; /* {m['name']} */")
        rows.append(f"{{{len(m['held'])}, HELD_ROWS_{k}, {len(m['sliding'])}, SLIDING_{k}, {len(table['castors'])}, "
                    f"CASTOR_ROWS}}")
    lines += ["static const wm_mode_rows MODE_ROWS[NM] = {\n    " + ",\n    ".join(rows) + "\n};",
              f"static const int FORCE_STATES[] = {_flat(table['force_states'])};",
              "static const wm_sizes SIZES = {WM_N_EQ, WM_N_ROWS, WM_N_CONTACTS, WM_NX, WM_N_FORCE, FORCE_STATES};"]
    kc_args = ", ".join(n for n, _ in consts)
    kc_decl = " ".join(f"{R} {n}[{k}];" for n, k in consts)
    kc_fields = "\n".join(f"    kc.{f} = {f if f in dict(consts) else 'NULL'};"
                          for f in C_CONSTANT_FIELDS)
    lines += [f"""
/* A mode's data for the parameters p (wm_mode_prepare over the kernel's constants) and kernel_c, the
 * kernel's own parameter stage ({P}_kernel_prepare).  0, or -1 (a zero pivot, a non-finite entry). */
static int mode_prepare(int mode, const {R} p[NP], {R} data[MODE_DATA], int idata[MODE_IDATA],
                        {R} kernel_c[KERNEL_NC])
{{
    {kc_decl}
    {R} work[WM_WORK_SIZE(WM_N_EQ, WM_N_ROWS, WM_N_CONTACTS)];
    int iwork[WM_IWORK_SIZE(WM_N_EQ, WM_N_ROWS)];
    wm_kernel_constants kc;
    (void){P}_kernel_constants{S}(p, {kc_args});
    (void){P}_kernel_prepare{S}(p, kernel_c);
{kc_fields}
    return wm_mode_prepare(&SIZES, &kc, &MODE_ROWS[mode], data, idata, work, iwork);
}}
"""]
    outs = [n for n, _, _ in c_signatures["kernel_eval"]["outputs"]]
    decl = " ".join(f"{R} {n}[{kern[n]}];" for n in outs if n != "xdot_free")
    args = ", ".join("xdot" if n == "xdot_free" else n for n in outs)
    fields = "\n".join(f"    k.{f} = {('xdot' if f == 'xdot_free' else f) if f in kern else 'NULL'};"
                       for f in C_KERNEL_FIELDS)
    lines += [f"""/* xdot of the prepared mode (data, idata; kernel_c its kernel stage) at (x, u), the kernel writing
 * xdot_free into xdot and the solve completing it; where power is not NULL also the power of the
 * torques and of the ground forces (Lambda . w).  0, or -1 (a zero pivot, a non-finite result). */
static int mode_solve(const {R} kernel_c[KERNEL_NC], const {R} data[MODE_DATA], const int idata[MODE_IDATA],
                      const {R} x[NX], const {R} u[NU], {R} xdot[NX], {R} *power)
{{
    {decl}
    {R} lam[WM_N_ROWS], s = {prec.lit(0.0)};
    wm_kernel_out k;
    int i, status;
    (void){P}_kernel_eval{S}(x, u, kernel_c, {args});
{fields}
    if (power == NULL) {{
        return wm_mode_eval(&SIZES, &k, data, idata, xdot, NULL, NULL, NULL, NULL, NULL);
    }}
    status = wm_mode_eval(&SIZES, &k, data, idata, xdot, NULL, lam, NULL, NULL, NULL);
    if (status != 0) {{
        return status; /* (lam is not written then) */
    }}
    for (i = 0; i < WM_N_ROWS; ++i) {{
        s += lam[i] * w[i];
    }}
    power[0] = power_torque[0];
    power[1] = s;
    return 0;
}}"""]
    return "\n".join(lines)


def _closed_dispatch(prefix: str, hs: HybridSpec, prec: emit_c.Precision) -> str:
    """mode_rhs_closed and mode_rhs_power: a mode's closed forms (a closed-form core)."""
    P, S, R = prefix, prec.suffix, prec.ctype
    rhs = [f"static void mode_rhs_closed(int mode, const {R} x[NX], const {R} u[NU], const {R} p[NP], {R} xdot[NX])",
           "{", "    switch (mode) {"]
    power = [f"static void mode_rhs_power(int mode, const {R} x[NX], const {R} u[NU], const {R} p[NP], {R} xdot[NX],",
             f"                           {R} power[2])", "{", "    switch (mode) {"]
    for m in hs.modes:
        rhs += [f"    case {m.index}:", f"        (void){P}_{m.name}_rhs{S}(x, u, p, xdot);", "        break;"]
        power += [f"    case {m.index}:", f"        (void){P}_{m.name}_rhs_power{S}(x, u, p, xdot, power);",
                  "        break;"]
    end = ["    default:", "        break;", "    }", "}"]
    return "\n".join(rhs + end + [""] + power + end)


def _core_rhs(d: Derivation, hs: HybridSpec, c_signatures: dict, prec: emit_c.Precision) -> dict[str, str]:
    """The placeholders of the core's right-hand side, by the model's core_rhs (derive/catalogue.py):
    the structured solve (templates/rhs_structured.c.in) or the closed forms (rhs_closed.c.in)."""
    U = f"wmrgen_{d.spec.name}".upper()
    if core_rhs(d) == "closed_form":
        return {"STRUCTURED_DEFINES": "", "STRUCTURED_INCLUDE": "", "STRUCTURED_SIZES": "", "PRIVATE_STATE": "",
                "CORE_RHS": fill((TEMPLATES / "rhs_closed.c.in").read_text(), {
                    "P": f"wmrgen_{d.spec.name}", "S": prec.suffix,
                    "CLOSED_DISPATCH": _closed_dispatch(f"wmrgen_{d.spec.name}", hs, prec)}, prec)}
    sz = _structured_sizes(d, c_signatures)
    R = prec.ctype
    dims = f"{sz['N_EQ']}, {sz['N_ROWS']}, {sz['N_CONTACTS']}"
    return {
        "STRUCTURED_DEFINES": _structured_defines(sz, prec),
        "STRUCTURED_INCLUDE": '#include "wm_structured.h" /* the runtime\'s mode solve (wmrgen/csrc/): its sizes */\n',
        "STRUCTURED_SIZES": (f"/* the prepared mode solve kept in st (wm_structured.h: the model's balance equations, "
                             f"contact rows,\n * load-carrying contacts) */\n"
                             f"#define {U}_MODE_DATA WM_MODE_DATA_SIZE({dims})\n"
                             f"#define {U}_MODE_IDATA WM_MODE_IDATA_SIZE({dims})\n"),
        "PRIVATE_STATE": ("    /* private (set by _init, _step and _run): the mode's dynamics prepared for the\n"
                          "     * parameters"
                          " prepared_p -- the kernel's parameter stage and the mode's solve\n"
                          "     * (wm_mode_prepare);"
                          " prepared again where the mode or cfg.p changes */\n"
                          "    int prepared_mode;      /* -1: none */\n"
                          f"    {R} prepared_p[{U}_NP];\n"
                          f"    {R} kernel_c[{U}_KERNEL_NC];\n"
                          f"    {R} mode_data[{U}_MODE_DATA];\n"
                          f"    int mode_idata[{U}_MODE_IDATA];\n"),
        "CORE_RHS": fill((TEMPLATES / "rhs_structured.c.in").read_text(), {
            "P": f"wmrgen_{d.spec.name}", "S": prec.suffix, "STRUCTURED": _structured(d, c_signatures, prec)}, prec),
    }


def _dispatch(prefix: str, hs: HybridSpec, prec: emit_c.Precision) -> str:
    P, S, R = prefix, prec.suffix, prec.ctype
    cross = [f"static void mode_crossing(int mode, const {R} x[NX], const {R} u[NU], const {R} p[NP], "
             f"const {R} h[NH],", f"                          {R} c[MAXC], {R} force[2 * NW])", "{",
             "    switch (mode) {"]
    for m in hs.modes:
        cross += [f"    case {m.index}:", f"        (void){P}_{m.name}_crossing{S}(x, u, p, h, c, force);",
                  "        break;"]
    cross += ["    default:", "        break;", "    }", "}"]
    return "\n".join(cross)


RUN_DECLS = """
/* ---- Adaptive simulation (double precision only): @P@_run, @P@_run_batch ---------------- */

/* The defaults for adaptive integration: as @P@_config_default, with the spec's thresholds for
 * adaptive integration (finer than the fixed-step ones). */
void @P@_config_adaptive(@P@_config *cfg);

/* A torque law: per input, a piecewise-linear function of t (n_knots knots (knot_t, knot_v),
 * knot_t non-decreasing, a repeated time a jump; held outside) plus amp sin(omega t + phase). */
typedef struct {
    int n_knots[@PU@_NU];
    const double *knot_t[@PU@_NU];
    const double *knot_v[@PU@_NU];
    double amp[@PU@_NU], omega[@PU@_NU], phase[@PU@_NU];
} @P@_law;

typedef struct {
    double rtol, atol;     /* the error test of DOP853 */
    double dt_output;      /* the output grid [s]; the crossings are also watched on it */
    long max_steps;        /* steps (accepted and rejected) per run, at most */
} @P@_run_options;

/* The samples of a run (on the grid, and two at every switch: before and after the reset). */
typedef struct {
    long capacity, n;      /* room for, and number of, samples */
    double *t, *x, *work;  /* t[capacity], x[capacity * NX], work[capacity * 2]: the work of the torques
                            * and of the ground forces so far */
    int *mode;
    long sw_capacity, n_switches;
    double *sw_t, *sw_energy; /* switch times, the kinetic energy change of each reset */
    int *sw_from, *sw_to, *sw_crossing;
} @P@_record;

/* What a run did, without its samples (for batches). */
typedef struct {
    int status, mode;      /* the run's status (as _step's) and the final mode */
    double t_end, x[@PU@_NX];
    double time_in_mode[@PU@_N_MODES];
    long n_switches;
    double first_slip;     /* the first time a wheel slid (-1: never) */
    double switch_t[16];   /* the first 16 switch times */
    int switch_to[16];     /* ... and the mode each entered */
    double peak_use[@PU@_NW]; /* the largest friction use |F| / (mu N) of each wheel (1: it slid) */
    double peak_use_t[@PU@_NW]; /* ... and when (at an accepted step's end; the first time it slid) */
    double work_torque, work_friction; /* work of the wheel torques and of the ground forces [J] */
    double ke_start, ke_end, reset_energy; /* kinetic energy; its change at the resets (<= 0) */
    double pe_start, pe_end; /* potential energy of gravity (the generated potential_energy) */
    long steps, rejected, rhs_evaluations;
    double h_fail;         /* MAX_STEPS, STEP_UNDERFLOW, NOT_FINITE: the last step size tried [s] */
    int fail_index;        /* NOT_FINITE: the first non-finite entry of x (NX, NX + 1: the work integrals) */
} @P@_summary;

/* Simulate from st (set by _init) to t_end with the torque law; samples into rec (NULL: none),
 * the summary into sum.  Returns the status (OK, SWITCHED, TIPPED, NO_MODE, SWITCH_LIMIT,
 * MAX_STEPS, STEP_UNDERFLOW, NOT_FINITE: a failed integration, with sum->h_fail and sum->fail_index;
 * RECORD_FULL: rec had no room for every sample; BAD_INPUT: bad options). */
int @P@_run(const @P@_config *cfg, @P@_state *st, const @P@_law *law, double t_end,
            const @P@_run_options *o, @P@_record *rec, @P@_summary *sum);

/* n runs from rest-or-x0 (x0s: n * NX), one config and law each; summaries only.  Returns the
 * number of runs whose initial mode could not be chosen (their status says why; a run that tips
 * at the start is not counted: its status is TIPPED and its summary that of the initial state). */
int @P@_run_batch(int n, const @P@_config *cfgs, const double *x0s, const @P@_law *laws, double t_end,
                  const @P@_run_options *o, @P@_summary *sums);

/* The recorded fields of n samples (mode, x, u at each), row k at rows + k * (@PU@_NU + @NF@ + 1):
 * [u, slip_velocity, normal_load, traction, contact_force, friction, power, kinetic energy]. */
#define @PU@_NF @NF@
void @P@_record_fields(long n, const int *modes, const double *x, const double *u, const double *p, double *rows);
"""


def hybrid_files(d: Derivation, hs: HybridSpec, built: dict[str, Built], c_signatures: dict) -> dict[str, str]:
    spec = d.spec
    prefix = f"wmrgen_{spec.name}"
    U = prefix.upper()
    symbols = [q.symbol for q in spec.parameters]
    macro = {s: f"{U}_P_{re.sub(r'[^A-Za-z0-9]', '_', s).upper()}" for s in symbols}
    if len(set(macro.values())) != len(macro):
        raise ModelFileError(spec.path, "parameters", f"the names {symbols} collide as C macros "
                             f"(each character outside A-Z, a-z, 0-9 becomes _)")
    param_macros = "\n".join(f"#define {macro[q.symbol]} {k} /* {q.symbol} [{q.unit}] */"
                             for k, q in enumerate(spec.parameters))
    h_macros = "\n".join(f"#define {U}_H_{t[0].upper()} {k} /* {t[0]} [{t[3]}]: {t[4]} */"
                         for k, t in enumerate(THRESHOLDS))
    mode_enum = "\n".join(f"    {U}_MODE_{m.name.upper()} = {m.index}{',' if k + 1 < len(hs.modes) else ''} "
                          f"/* {d.modes[m.index].doc} */" for k, m in enumerate(hs.modes))
    select_calls = 3 + 2 * len(hs.modes)
    status_enum = "\n".join([_enum_line(f"{U}_{n} = {k},", doc) for k, (n, doc) in enumerate(CORE_STATUSES)]
                            + [f"    {U}_STATUS_MASK = {STATUS_MASK},",
                               _enum_line(f"{U}_APPROXIMATE = {APPROXIMATE}", "bit: a step hit its work bound "
                                                                              "(see the header)")])
    status_names = ", ".join(f'"{n}"' for n, _ in CORE_STATUSES)
    out = {}
    for prec in (emit_c.DOUBLE, emit_c.FLOAT):
        base = f"{prefix}_hybrid{prec.suffix}"
        pre = preamble(spec, f"The hybrid core (contact-mode switching) of the {spec.description}.", prec.name,
                       "derive/backends/c/templates/hybrid.{c,h}.in" + (", run.c.in" if prec.name == "double" else ""))
        run = ""
        if prec.name == "double":
            layout = record_layout(c_signatures, hs)
            run = fill((TEMPLATES / "run.c.in").read_text(),
                       {"P": prefix, "PU": U, "RECORD_DISPATCH": _record_dispatch(prefix, hs, c_signatures),
                        "NF": str(sum(n for _, n in layout))}, prec)
        values = {
            "PREAMBLE": pre.rstrip("\n"), "GUARD": f"{base.upper()}_H", "DYN_HEADER": f"{prefix}{prec.suffix}.h",
            "HYBRID_HEADER": f"{base}.h", "P": prefix, "PU": U, "S": prec.suffix, "R": prec.ctype,
            "MODE_ENUM": mode_enum, "N_MODES": str(len(hs.modes)), "NH": str(len(THRESHOLDS)),
            "NW": str(len(hs.wheels)), "MAXC": str(max(len(m.crossings) for m in hs.modes)),
            "NR": str(len(hs.rows)), "ZERO_NR": ", ".join([prec.lit(0.0)] * len(hs.rows)),
            "H_MACROS": h_macros, "PARAM_MACROS": param_macros, "MODEL_FILE": spec.source_name,
            "PRECISION": prec.name, "EVENT_TOL": f"{EVENT_TOL[prec.name]:g}",
            "EVENT_TOL_LIT": prec.lit(EVENT_TOL[prec.name]), "MAX_SUBSTEPS": str(MAX_SUBSTEPS),
            "MAX_SWITCHES_STEP": str(MAX_SWITCHES_STEP), "SELECT_CALLS": str(select_calls),
            "STATE_DOC": ", ".join(f"{i}: {n}" for i, n in enumerate(spec.state_labels)),
            "INPUT_DOC": ", ".join(f"{i}: {n}" for i, n in enumerate(spec.input_labels)),
            "INPUT_KIND": spec.input_kind,
            "STATUS_ENUM": status_enum, "STATUS_NAMES": status_names,
            "TABLES": _tables(d, hs, prec), "DISPATCH": _dispatch(prefix, hs, prec),
            **_core_rhs(d, hs, c_signatures, prec),
            "RUN": run, "RUN_DECLS": fill(RUN_DECLS, {"P": prefix, "PU": U, "NF": str(sum(
                n for _, n in record_layout(c_signatures, hs)))}, prec) if prec.name == "double" else "",
        }
        out[f"c/{base}.h"] = fill((TEMPLATES / "hybrid.h.in").read_text(), values, prec)
        out[f"c/{base}.c"] = fill((TEMPLATES / "hybrid.c.in").read_text(), values, prec)
    friction = sorted({w.friction.mu.parameter for w in spec.wheels if w.friction.mu.parameter})
    pre = preamble(spec, f"Example program for {prefix}_hybrid.h (the paper's Case III).",
                   "double, or float with -DWMRGEN_EXAMPLE_FLOAT", "derive/backends/c/templates/example.c.in")
    torques = ", ".join(["3", "5"] + ["0"] * (len(spec.input_labels) - 2)) if len(spec.input_labels) >= 2 else "4"
    if spec.motors and len(spec.motors) == len(spec.input_labels):  # voltages: the right motor slower
        torques = ", ".join(["12", "20"] + ["0"] * (len(spec.input_labels) - 2)) if len(spec.input_labels) >= 2 \
            else "12"
    values = {"PREAMBLE": pre.rstrip("\n"), "P": prefix, "PU": U, "MODEL": spec.name,
              "EXAMPLE_C": f"example_{spec.name}.c", "HYB_C": f"{prefix}_hybrid.c", "DYN_C": f"{prefix}.c",
              "HYB_F_C": f"{prefix}_hybrid_f.c", "DYN_F_C": f"{prefix}_f.c", "HYB_H": f"{prefix}_hybrid.h",
              "HYB_F_H": f"{prefix}_hybrid_f.h", "TORQUES": torques, "INPUT_KIND": spec.input_kind,
              "SET_FRICTION": "\n".join(f"    cfg.p[{macro[s]}] = (real)0.7; /* {s} */" for s in friction)}
    out[f"c/example_{spec.name}.c"] = fill((TEMPLATES / "example.c.in").read_text(), values, emit_c.DOUBLE)
    return out
