"""Compiled integration segments for the hybrid simulator (Options(integrator="c")).

wmrgen/csrc/segment.c integrates one contact mode with DOP853 and dense output,
samples the state and the recorded outputs on the output grid and stops at the
first guard crossing, all in C.  This module writes a small glue file that binds
segment.c to the generated C of a model (generated/<model>/c/<prefix>.c: the
modes' <mode>_rhs and <mode>_outputs, velocity_reset, energy), compiles both once
into a shared library in a cache folder and calls it through ctypes:

    backend = load("paper")
    seg = backend.segment("noslip", p, law, select, rtol=..., ...)

The cache folder is $WMRGEN_CACHE, else $XDG_CACHE_HOME/wmrgen, else ~/.cache/wmrgen;
a library is named by the sha256 of everything it is built from (segment.c, the
glue, the generated sources and header, the compiler flags).  Needs a host C
compiler (gcc or cc on the PATH); without one, load() raises CBuildError.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .cbuild import CBuildError, compile_program, host_compiler
from .model import Model
from .results import SAMPLE_FIELDS

CSRC = Path(__file__).resolve().parent / "csrc"
FLAGS = ("-O3",)  # portable; -march=native is ~25 % faster but unsafe in a shared cache
RECORD_FIELDS = [k for k in SAMPLE_FIELDS if k != "work"]  # as hybrid.RECORD_FIELDS
STATUS = {-1: "step size too small", -2: "too many steps", -3: "non-finite derivative at the start",
          -4: "bad arguments", -5: "a generated function failed"}


WM_GLUE_TYPES = """\
typedef int (*wm_rhs_fn)(const double *x, const double *u, const double *p, double *xdot);
typedef int (*wm_out_fn)(const double *x, const double *u, const double *p, double *guard, double *rec);
typedef struct {
    const char *name;
    int ng;            /* number of guards */
    wm_rhs_fn rhs;
    wm_out_fn outputs; /* guards, and the record row except the kinetic energy */
} wm_mode;
"""


def cache_dir() -> Path:
    env = os.environ.get("WMRGEN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "wmrgen"


def glue_source(model: Model) -> str:
    """The C glue binding segment.c to a model's generated C (one translation unit:
    the glue includes segment.c)."""
    man = model.manifest
    prefix, sigs = man["c_prefix"], man["c_functions"]
    rows = {k: len(SAMPLE_FIELDS[k]) for k in RECORD_FIELDS}
    offset, pos = {}, 0
    for k in RECORD_FIELDS:
        offset[k] = pos
        pos += rows[k]
    nr = pos
    nx, nu, np_ = len(man["state"]), len(man["input"]), len(model.parameter_names)
    if nu != 2 or rows["u"] != 2:
        raise CBuildError(f"model {model.name!r}: the C backend needs 2 inputs, the model has {nu}")
    out = [f"/* glue of wmrgen/csrc/segment.c and generated/{model.name}/c/{prefix}.c"
           f" (written by wmrgen.cbackend; do not edit) */",
           f'#include "{prefix}.h"', "",
           f"#define WM_NX {nx}", f"#define WM_NP {np_}", f"#define WM_NR {nr}",
           f"#define WM_REC_POWER {offset['power']}", f"#define WM_REC_KE {offset['kinetic_energy']}", "",
           WM_GLUE_TYPES]
    table, maxg = [], 1
    for name in man["modes"]:
        for fn in (f"{name}_rhs", f"{name}_outputs"):
            if fn not in sigs:
                raise CBuildError(f"generated/{model.name}: no C function {fn}; regenerate with `wmrgen derive`")
            if [a for a, _ in sigs[fn]["inputs"]] != ["x", "u", "p"]:
                raise CBuildError(f"C function {fn} takes {sigs[fn]['inputs']}, the C backend needs (x, u, p)")
        if sigs[f"{name}_rhs"]["outputs"] != [["xdot", nx, 1]]:
            raise CBuildError(f"C function {name}_rhs: unexpected outputs {sigs[f'{name}_rhs']['outputs']}")
        scratch, args, ng = [], [], None
        for arg, r, c in sigs[f"{name}_outputs"]["outputs"]:
            if arg == "guard":
                ng = r * c
                args.append("g")
            elif arg in offset and arg not in ("u", "kinetic_energy"):
                if r * c != rows[arg]:
                    raise CBuildError(f"C function {name}_outputs: {arg} has {r * c} entries, "
                                      f"the results hold {rows[arg]}")
                args.append(f"r + {offset[arg]}")
            else:
                scratch.append(f"    double s_{arg}[{r * c}];")
                args.append(f"s_{arg}")
        missing = [k for k in RECORD_FIELDS if k not in ("u", "kinetic_energy")
                   and k not in [a for a, _, _ in sigs[f"{name}_outputs"]["outputs"]]]
        if ng is None or missing:
            raise CBuildError(f"C function {name}_outputs lacks {', '.join(missing or ['guard'])}")
        maxg = max(maxg, ng)
        out += [f"static int wm_out_{name}(const double *x, const double *u, const double *p, double *g, double *r)",
                "{", *scratch,
                f"    r[{offset['u']}] = u[0];", f"    r[{offset['u']} + 1] = u[1];",
                f"    return {prefix}_{name}_outputs(x, u, p, {', '.join(args)});", "}", ""]
        table.append(f'    {{"{name}", {ng}, {prefix}_{name}_rhs, wm_out_{name}}}')
    out += [f"#define WM_MAXG {maxg}", f"#define WM_NMODES {len(table)}",
            "static const wm_mode wm_modes[WM_NMODES] = {", ",\n".join(table), "};", "",
            "static int wm_energy(const double *x, const double *p, double *ke)",
            "{", f"    return {prefix}_energy(x, p, ke);", "}", "",
            "static int wm_reset(const double *x, const double *select, const double *target, const double *p,"
            " double *x_new)",
            "{", "    double impulse[3];",
            f"    return {prefix}_velocity_reset(x, select, target, p, x_new, impulse);", "}", "",
            '#include "segment.c"', ""]
    if sigs.get("velocity_reset", {}).get("inputs") != [["x", nx], ["select", 3], ["slip_target", 3], ["p", np_]]:
        raise CBuildError(f"generated/{model.name}: unexpected velocity_reset signature")
    return "\n".join(out)


@dataclass
class Segment:
    """One integrated segment: samples on the grid before the event, and the end point."""
    t: np.ndarray          # (n,)
    X: np.ndarray          # (15, n): states and the two work integrals
    values: np.ndarray     # (ng + record rows, n): guards first, then the RECORD_FIELDS rows
    t_end: float           # time of the event, or the end of the grid
    x_end: np.ndarray      # (15,)
    v_end: np.ndarray      # (ng + record rows,) at t_end (the event sample)
    kind: str              # "none", "switch" or "tip"
    guard: int             # index of the checked guard (position in `checks`), -1 without an event
    stats: tuple           # (accepted steps, rejected steps, rhs evaluations)


class CBackend:
    """The compiled segment integrator of one model.

    drift: how the drift correction gamma (P(x) - x) of the rolling modes is applied.
    "split" (default): after every accepted step, x += (1 - exp(-gamma h)) (P(x) - x),
    the exact flow of the correction's linear decay (Lie splitting; P(x) - x is
    rounding-level on the numerical solution, so this differs from the unsplit ODE by
    far less than the tolerances).  "rhs": the term is part of the right-hand side
    as in the CVODES route; an explicit method then needs several times more steps
    (the stages leave the curved constraint manifold by O(h^2) and gamma amplifies
    that into the error estimate)."""

    drift = "split"

    def __init__(self, path: Path, model: Model):
        self.path, self.model = Path(path), model
        self.lib = ctypes.CDLL(str(self.path))
        lib = self.lib
        vp, ip = ctypes.c_void_p, ctypes.c_void_p
        lib.wm_segment.restype = ctypes.c_int
        lib.wm_segment.argtypes = [ctypes.c_int, vp, vp, vp, vp, ctypes.c_int, ip, vp, ip,
                                   ctypes.c_double, vp, ctypes.c_int, vp, vp, vp, vp, ctypes.c_void_p,
                                   ctypes.c_void_p, vp, vp, ctypes.c_void_p, ctypes.c_void_p, vp]
        lib.wm_record.restype = ctypes.c_int
        lib.wm_record.argtypes = [ctypes.c_int, ctypes.c_double, vp, vp, vp, vp]
        lib.wm_mode_guards.restype = ctypes.c_int
        info = [ctypes.c_int() for _ in range(5)]
        lib.wm_info(*[ctypes.byref(v) for v in info])
        self.nx, self.np, self.nr, nmodes, _ = (v.value for v in info)
        self.n = self.nx + 2
        self.mode_index = {m: k for k, m in enumerate(model.manifest["modes"])}
        self.ng = {m: lib.wm_mode_guards(k) for m, k in self.mode_index.items()}

    def record(self, mode: str, t: float, xs, p, law) -> np.ndarray:
        """Guards and recorded fields of `mode` at (t, x): shape (ng + record rows,)."""
        x = np.ascontiguousarray(xs, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        law = np.ascontiguousarray(law, dtype=float)
        v = np.empty(self.ng[mode] + self.nr)
        rc = self.lib.wm_record(self.mode_index[mode], float(t), x.ctypes.data, p.ctypes.data, law.ctypes.data,
                                v.ctypes.data)
        if rc != 0:
            raise CBuildError(f"wm_record failed ({STATUS.get(rc, rc)})")
        return v

    def segment(self, mode: str, p, law, select, checks, offsets, tips, t0: float, xs0, grid,
                rtol: float, atol: float, gamma: float, event_tol: float, max_steps: int = 1_000_000):
        """Integrate `mode` from (t0, xs0) over the output grid (increasing, ending at the
        segment's end), stopping at the first crossing of a checked guard (checks: guard
        indices, int32; offsets: subtracted from them; tips: 1 for a tip guard, int32).
        Returns (status, Segment); status 0 reached the end, 1 an event, < 0 an integrator
        failure (see STATUS; the samples up to there are valid)."""
        ng = self.ng[mode]
        nv = ng + self.nr
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (p, law, select, offsets, xs0, grid)]
        checks, tips = (np.ascontiguousarray(a, dtype=np.intc) for a in (checks, tips))
        p, law, select, offsets, xs0, grid = arrays
        n = len(grid)
        t_out, x_out, v_out = np.empty(n), np.empty((self.n, n)), np.empty((nv, n))
        x_ev, v_ev, stats = np.empty(self.n), np.empty(nv), np.empty(3)
        opts = np.array([rtol, atol, gamma, event_tol, max_steps, 1.0 if self.drift == "split" else 0.0])
        n_out, which, kind, t_ev = ctypes.c_int(), ctypes.c_int(), ctypes.c_int(), ctypes.c_double()
        rc = self.lib.wm_segment(self.mode_index[mode], p.ctypes.data, law.ctypes.data, select.ctypes.data,
                                 opts.ctypes.data, len(checks), checks.ctypes.data, offsets.ctypes.data,
                                 tips.ctypes.data, float(t0), xs0.ctypes.data, n, grid.ctypes.data,
                                 t_out.ctypes.data, x_out.ctypes.data, v_out.ctypes.data, ctypes.byref(n_out),
                                 ctypes.byref(t_ev), x_ev.ctypes.data, v_ev.ctypes.data, ctypes.byref(which),
                                 ctypes.byref(kind), stats.ctypes.data)
        k = n_out.value
        seg = Segment(t_out[:k], x_out[:, :k], v_out[:, :k], t_ev.value, x_ev, v_ev,
                      {0: "none", 1: "switch", 2: "tip"}[kind.value], which.value,
                      tuple(int(s) for s in stats))
        return rc, seg


def build(model: Model | str = "paper", flags=FLAGS) -> Path:
    """Compile segment.c with the model's generated C into the cache (once); its path."""
    m = model if isinstance(model, Model) else Model(model)
    prefix = m.manifest["c_prefix"]
    gen = m.folder / "c"
    srcs = [gen / f"{prefix}.c", gen / f"{prefix}.h", CSRC / "segment.c"]
    for s in srcs:
        if not s.exists():
            raise CBuildError(f"{s} is missing" + ("; run `wmrgen derive`" if s.parent == gen else ""))
    glue = glue_source(m)
    h = hashlib.sha256()
    for s in srcs:
        h.update(s.read_bytes())
    h.update(glue.encode())
    h.update(repr(tuple(flags)).encode())
    digest = h.hexdigest()[:20]
    folder = cache_dir()
    lib = folder / f"libwmseg_{prefix}-{digest}.so"
    if lib.exists():
        return lib
    host_compiler()  # a clear CBuildError without a compiler
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        glue_c = Path(tmp) / f"wmseg_{prefix}.c"
        glue_c.write_text(glue)
        out = Path(tmp) / lib.name
        compile_program([glue_c, gen / f"{prefix}.c"], out, flags=flags, include=[gen, CSRC], shared=True)
        os.replace(out, lib)  # atomic: concurrent builds never see a half-written library
    return lib


_LOADED: dict = {}


def load(model: Model | str = "paper", flags=FLAGS) -> CBackend:
    """The compiled backend of a model (built on first use, loaded once per process)."""
    m = model if isinstance(model, Model) else Model(model)
    path = build(m, flags)
    key = str(path)
    if key not in _LOADED:
        _LOADED[key] = CBackend(path, m)
    return _LOADED[key]
