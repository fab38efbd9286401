"""The pipeline behind `wmrgen derive`, orchestration only: model file -> derivation
(derivation.py) -> catalogue of functions (catalogue.py) -> backends (backends/casadi.py,
backends/c/) and reports (reports/, check/) -> manifest (manifest.py); the tree writer
(tree.py) puts the files on disk.

The output is a dict {relative path: bytes}.  Nothing depends on time, host, or hash
seeds, so two runs give byte-identical files.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from wmrgen.base.errors import ModelFileError
from wmrgen.base.owned import sha256
from wmrgen.base.reader import load_model
from wmrgen.base.schema import reference_markdown
from wmrgen.base.spec import ModelSpec

from . import render_cache
from .backends import casadi as casadi_backend
from .backends.c.dynamics import c_files
from .backends.c.hybrid import hybrid_files
from .catalogue import CLOSED_FORM_CORE_MODES, RUNTIME, catalogue, hybrid_entries
from .derivation import derive_model
from .hybrid.spec import hybrid_spec
from .manifest import manifest
from .reports.equations import render_equations
from .tree import INDEX_MARK, read_manifest
from .versions import PINNED, check_versions

__all__ = ["PINNED", "check_versions", "default_models", "derive_model", "index_readme", "render_all",
           "render_model"]


def stderr_progress(line: str) -> None:
    """Progress of a derivation on stderr (a module-level function: it also works in the
    worker processes of render_all)."""
    print(line, file=sys.stderr, flush=True)


def render_model(spec: ModelSpec, out_root: Path | None = None,
                 progress: Callable[[str], None] | None = None) -> tuple[dict[str, bytes], dict]:
    """All files of one model, relative to <out_root>/<model>/, and timing/info.

    out_root only decides how the manifest refers to the model file (a path relative to
    the model folder, so that the runtime can find it and notice edits); nothing else
    depends on where the files go.  progress: called with one line per phase (it only
    reports; the files do not depend on it)."""
    started = time.perf_counter()

    def say(text: str) -> None:
        if progress is not None:
            progress(f"  {spec.name}: {text} ({time.perf_counter() - started:.1f} s)")

    say("deriving the equations (SymPy)")
    t0 = time.perf_counter()
    d = derive_model(spec)
    t_derive = time.perf_counter() - t0
    say(f"{len(d.mode_names)} contact modes derived; building the CasADi functions")
    t0 = time.perf_counter()
    entries = catalogue(d)
    built = {e.name: casadi_backend.build(e) for e in entries if RUNTIME not in e.targets}
    hs = hybrid_spec(d)
    for e in hybrid_entries(d, hs, built):
        built[e.name] = casadi_backend.build(e)
    files: dict[str, bytes] = {}
    functions = {}
    for name, b in built.items():
        data = casadi_backend.saved_bytes(b.function)
        files[f"casadi/{name}.casadi"] = data
        functions[name] = {"file": f"casadi/{name}.casadi", "sha256": sha256(data), "doc": b.entry.doc,
                           "instructions": b.function.n_instructions(),
                           **casadi_backend.signature(b.function, b.labels)}
    for e in entries:  # built by the runtime: the recipe and the signature, no file
        if RUNTIME in e.targets:
            functions[e.name] = {"built_from": e.recipe, "doc": e.doc, **casadi_backend.runtime_signature(e, built)}
    op_counts = {}
    for key, prog in d.programs.items():
        op_counts[key] = {"sympy_ops": prog.op_count(), "steps": len(prog.steps)}
        if f"{key}_rhs" in built:
            op_counts[key]["casadi_instructions"] = built[f"{key}_rhs"].function.n_instructions()
    t_casadi = time.perf_counter() - t0
    say(f"{len(built)} CasADi functions built; writing the C code")
    t0 = time.perf_counter()
    c_text, c_signatures = c_files(d, built)
    c_text.update(hybrid_files(d, hs, built, c_signatures))
    for rel, text in c_text.items():
        files[rel] = text.encode()
    t_c = time.perf_counter() - t0
    say("C code done; writing the reports and the manifest")
    files["equations.md"] = render_equations(d.mech, d.mech.bf,
                                             {k: d.programs[k] for k in (*d.mode_names, "slip_smooth")},
                                             op_counts).encode()
    if d.check is not None:
        from .check.compare import render_markdown
        files["paper_check.md"] = render_markdown(d.check).encode()
        files["paper_check.json"] = d.check.as_json().encode()
    files["manifest.json"] = manifest(d, files, functions, op_counts, c_signatures, out_root, hs)
    info = {"derive_s": t_derive, "casadi_s": t_casadi, "c_s": t_c, **d.timings}
    say(f"done, {len(files)} files")
    return files, info


def c_readme(model: str) -> list[str]:
    """The C part of generated/README.md (build and usage of c/), with `model` as the example."""
    P, U = f"wmrgen_{model}", f"WMRGEN_{model.upper()}"
    return f"""
## C code (`<model>/c/`)

C99, no heap, no static state, no dependencies beyond `<math.h>` and, for a structured core
(`structured.core_rhs` in the manifest), the runtime's `wmrgen/csrc/wm_structured.{{c,h}}` (`-I` on that
folder, for the core and for a file that includes its header); every file has a do-not-modify
preamble.  `_f` files are the single-precision build (float literals and `sinf`, `sqrtf`, ...:
no double arithmetic anywhere, for an FPU like the Cortex-M4F's).  The dynamics come from one
source for both precisions: `wmrgen_<model>.c` is the double build as it is, and
`wmrgen_<model>_f.c` defines `WMRGEN_<MODEL>_FLOAT` and includes it (the type, literals, math
functions and names are the macros `WM_REAL`, `WM_LIT`, `WM_MATH`, `WM_NAME` at its top); one header,
`wmrgen_<model>.h`, declares both (`_f.h` includes it).

| file | what |
|---|---|
| `wmrgen_<model>.{{c,h}}` (double and float), `wmrgen_<model>_f.{{c,h}}` (the float build's wrappers) | the dynamics: per mode `_outputs`, `_crossing`, `_crossing_post` (the crossing values from the mode's loads and row forces), and where the core takes the closed forms (`structured.core_rhs` in the manifest: a model of at most {CLOSED_FORM_CORE_MODES} modes) also `_rhs`, `_rhs_cf` (xdot and the constraint forces in one pass), `_implicit`; `select`; the structured `kernel` every mode shares and its parameter-only part `kernel_constants` (with the runtime's `wmrgen/csrc/wm_structured.c` they give any mode's dynamics); the smooth variant's Jacobian blocks `slip_smooth_jac_x`, `_jac_u`, `_jac_p`; `slip_velocities`, `energy`, `kinematics`, `velocity_reset` |
| `wmrgen_<model>_hybrid.{{c,h}}`, `wmrgen_<model>_hybrid_f.{{c,h}}` | the hybrid core: contact-mode switching by the generated spec (crossing values, `select`, resets; a structured core solves each mode by the kernel and the runtime's solve, which it includes: compile with `-I` on `wmrgen/csrc`), a fixed-step stepper with a bounded work per step (`_config_default`, `_init`, `_step`), and in double the adaptive run and the batch the Python simulator uses |
| `example_<model>.c` | example program: the paper's Case III for 10 s on the fixed-step stepper |

Signatures, sizes and operation counts of the dynamics functions are in the headers and in
`manifest.json` (`c_functions`).  Arrays are dense, matrices row-major; all functions return 0.

**Two-stage functions.**  `slip_smooth_jac_p`, `<mode>_rhs_cf` (a closed-form core's) and `kernel` also come as
`<name>_prepare(p, c)` and `<name>_eval(x, u, c, ...)`: `_prepare` computes the values that
depend on the parameters only (`c`, of length `{U}_<NAME>_NC`), once per parameter set;
`_eval` then gives the same result as `<name>(x, u, p, ...)` at a lower cost per state.

### Build and run the example

```bash
cd generated/{model}/c
gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -I ../../../wmrgen/csrc example_{model}.c {P}_hybrid.c {P}.c -lm \\
    -o example
./example    # t, x, y, phi and the mode every 0.5 s, every mode switch, the work per step
# single precision:
gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -I ../../../wmrgen/csrc -DWMRGEN_EXAMPLE_FLOAT example_{model}.c \\
    {P}_hybrid_f.c {P}_f.c -lm
```

The stepper's API, its status codes, thresholds and the worst-case work of one step are documented
at the top of `{P}_hybrid.h` (generated with the model, so it names the model's own modes, states
and parameters).  `embedded/` in the repository builds the float core for a Cortex-M4F and runs it
on QEMU.
""".splitlines()


def default_models(root: Path) -> list[Path]:
    return sorted((root / "models").glob("*.toml"))


def _die_with_parent(parent: int) -> None:
    """Initializer of render_all's worker processes: a worker ends as soon as the process that
    started it ends, however it ended (SIGTERM, SIGKILL), instead of deriving on for a minute.

    On Linux the kernel sends the worker SIGKILL when its parent dies (prctl PR_SET_PDEATHSIG):
    immediate, and it works while the worker is deep in SymPy or CasADi code holding the GIL,
    which a watchdog thread would have to wait for.  (The signal follows the thread that forked
    the worker: the one inside render_all's pool, which outlives the workers.)  A worker whose
    parent died before the call ends at once.  Elsewhere a daemon thread checks the parent
    every half second.  The workers write nothing, so nothing is left half done."""
    import signal
    if sys.platform.startswith("linux"):
        import ctypes
        pr_set_pdeathsig = 1
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)
    if not sys.platform.startswith("linux"):
        import threading

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="wmrgen-parent-watch", daemon=True).start()


def _render_path(args: tuple[str, Path | None, bool]):
    return render_model(load_model(args[0]), args[1], stderr_progress if args[2] else None)


def render_all(model_paths: list[Path], jobs: int = 1, out_root: Path | None = None,
               reuse: bool = False, progress: bool = False) -> tuple[dict[str, bytes], dict]:
    """Validate every model file first, then derive them all (``jobs`` in parallel;
    the output does not depend on it).  The tree-level files (the index and the
    model-file reference) are written by the tree writer (index_readme, REFERENCE).

    reuse: a model whose folder in out_root holds a verified render of the same inputs
    (render_cache.py) is taken from there instead of derived again (info[name]["reused"]).
    progress: one line per model and phase on stderr (stderr_progress)."""
    specs = [load_model(p) for p in model_paths]
    names = [s.name for s in specs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ModelFileError(model_paths[names.index(sorted(dup)[0])], "model.name",
                             f"two model files share the model name {sorted(dup)[0]!r}")
    known = {s.name: render_cache.reuse(s, out_root) for s in specs} if reuse else {}
    todo = [s for s in specs if known.get(s.name) is None]
    if progress:
        reused = [s.name for s in specs if known.get(s.name) is not None]
        stderr_progress(f"deriving {len(todo)} model{'s' if len(todo) != 1 else ''}"
                        + (f" ({jobs} in parallel)" if jobs > 1 and len(todo) > 1 else "")
                        + (f"; {len(reused)} reused from a verified render: {', '.join(reused)}" if reused else ""))
    if jobs > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=multiprocessing.get_context("fork"),
                                 initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
            results = list(pool.map(_render_path, [(s.path, out_root, progress) for s in todo]))
    else:
        results = [render_model(spec, out_root, stderr_progress if progress else None) for spec in todo]
    rendered = dict(zip([s.name for s in todo], results))
    files, info = {}, {}
    for spec in specs:
        if spec.name in rendered:
            f, i = rendered[spec.name]
            render_cache.remember(spec, out_root, f)
        else:
            f, i = known[spec.name], {"reused": True}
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
             "(and this index); anything else in these folders is left alone.  The model file format:",
             "[model_file.md](model_file.md).", "",
             "| model | description | files |", "|---|---|---|"]
    for name in sorted(models):
        man = models[name]
        extra = ", paper_check.md" if man.get("paper_discrepancies") is not None else ""
        lines.append(f"| `{name}` | {man['model'].get('description', '')} | equations.md, manifest.json, casadi/, "
                     f"c/{extra} |")
    lines += c_readme(sorted(models)[0] if models else "paper")
    return "\n".join(lines) + "\n"


REFERENCE = "model_file.md"


def reference_file(out_root: Path, files: dict[str, bytes]) -> str:
    """The model-file reference, written from the schema (wmrgen/base/schema.py)."""
    return INDEX_MARK.replace("the index of this folder", "the model-file reference") + "\n" + reference_markdown()
