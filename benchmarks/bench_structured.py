#!/usr/bin/env python3
"""The structured form against the per-mode closed forms (issue 19), measured in one run.

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

Part 1, size: per model, the CasADi SX instructions of the one kernel (derive/contacts/
kernels.py) against the sum over the modes of the closed-form right-hand sides and of
their AD Jacobians (what the generated code carried per mode before the Jacobians came
from the kernel), and the bytes of the generated C dynamics file.

Part 2, speed: per model and mode, ns per call of the generated closed-form
``<mode>_rhs`` (its C as generated at ``--baseline``, default CLOSED_FORM_REV: the C no
longer carries the closed forms; they are CasADi functions only) against the kernel + the
runtime's wm_mode_eval
(wmrgen/csrc/wm_structured.c; the kernel's parameter stage, kernel_constants and
wm_mode_prepare once, outside the loop, as a core does per parameter set), on the same 64 states, best of 7
(the harness is benchmarks/harness/structured.c), every source compiled with the compiled
core's flags (``--flags`` to change them) and wm_structured.c with the model's sizes fixed
at compile time (-DWM_N_EQ=...; ``--runtime-sizes``: read from wm_sizes).  With
``--callgrind`` also the instructions per call (valgrind's callgrind, inclusive per function
over 1,000 calls: noise-free where the timings on a shared machine are not).

Usage:
    python3 benchmarks/bench_structured.py                       # paper, castor
    python3 benchmarks/bench_structured.py --models paper castor payload skid_steer --callgrind
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import casadi as ca  # noqa: E402
from machine import machine_info  # noqa: E402

from wmrgen.cbuild import RUNTIME_C, compile_program  # noqa: E402
from wmrgen.model import Model  # noqa: E402
from wmrgen.sim.core import FLAGS as CORE_FLAGS  # noqa: E402
from wmrgen.sim.spec import load_spec  # noqa: E402
from wmrgen.structured import kernel_sizes, mode_table, structured_table  # noqa: E402

HARNESS = Path(__file__).resolve().parent / "harness" / "structured.c"
# the last commit whose generated C holds every mode's closed-form right-hand side (and the same
# kernel as since: the benchmark says where the current kernel differs)
CLOSED_FORM_REV = "6a58f11"
CG_CALLS = 1000
CSRC = RUNTIME_C


def sizes(name: str) -> str:
    m = Model(ROOT / "generated" / name)
    spec = load_spec(m.manifest)
    kern = m.function("kernel").n_instructions()
    rhs = sum(m.function(f"{mode}_rhs").n_instructions() for mode in spec.names)
    jac = 0  # what the per-mode closed-form Jacobians (AD of <mode>_rhs) took; no longer emitted
    for mode in spec.names:
        f = m.function(f"{mode}_rhs")
        args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        jac += ca.Function("closed_form_jacobians", args, [ca.jacobian(f(*args), a) for a in args]).n_instructions()
    c = (m.folder / "c" / f"wmrgen_{name}.c").stat().st_size
    return (f"  {name:14s} {len(spec.names):3d} modes   kernel {kern:6d}   closed-form rhs {rhs:7d} "
            f"({rhs / kern:5.1f}x)   + Jacobians {rhs + jac:8d} ({(rhs + jac) / kern:6.1f}x)   "
            f"C dynamics {c / 1e6:6.2f} MB")


def instructions(exe: Path, name: str, mode: str, tmp: Path) -> dict[str, float]:
    """Instructions per call (callgrind, one run of the harness's three loops, CG_CALLS calls
    each): of the closed form, of the kernel's per-state stage and of wm_mode_eval, each with
    what it calls (sin, cos, sqrt)."""
    out = tmp / f"{exe.name}.cg"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), "all", str(CG_CALLS)],
                   capture_output=True, text=True, check=True)
    ann = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)], capture_output=True, text=True,
                         check=True).stdout

    def inclusive(fn: str) -> int:
        m = re.search(r"^\s*([\d,]+) \(.*?\)\s+\S*:" + fn + r"\b", ann, re.M)
        return int(m.group(1).replace(",", "")) if m else 0

    return {"closed": inclusive(f"wmrgen_{name}_{mode}_rhs") / CG_CALLS,
            "kernel": inclusive(f"wmrgen_{name}_kernel_eval") / (2 * CG_CALLS),  # (it runs in two loops)
            "solve": inclusive("wm_mode_eval") / CG_CALLS}


def baseline_source(name: str, rev: str, tmp: Path) -> tuple[Path, bool]:
    """The model's C dynamics (source and header) as generated at rev, written into tmp; and
    whether its kernel equals the current one (the harness takes both halves from that file)."""
    folder = tmp / rev / name
    folder.mkdir(parents=True, exist_ok=True)
    for ext in ("c", "h"):
        rel = f"generated/{name}/c/wmrgen_{name}.{ext}"
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{rel}"], capture_output=True, text=True,
                              check=True).stdout
        (folder / f"wmrgen_{name}.{ext}").write_text(text)

    def kernel(text: str) -> str:
        start = text.index("/* kernel_eval:")
        return text[start:text.index("\n}\n", start)]
    now = (ROOT / "generated" / name / "c" / f"wmrgen_{name}.c").read_text()
    return folder / f"wmrgen_{name}.c", kernel(now) == kernel((folder / f"wmrgen_{name}.c").read_text())


def speed(name: str, tmp: Path, callgrind: bool = False, flags: tuple[str, ...] = ("-O2",),
          fixed_sizes: bool = True, rev: str = CLOSED_FORM_REV) -> list[str]:
    m = Model(ROOT / "generated" / name)
    source, same_kernel = baseline_source(name, rev, tmp)
    spec = load_spec(m.manifest)
    ks = kernel_sizes(m)
    nw = len(spec.wheels)
    ncastor = len(spec.contacts) - nw
    p = ",".join(repr(float(v)) for v in m.parameters())
    kern, consts = m.function("kernel"), m.function("kernel_constants")
    k_outs = [kern.name_out(i) for i in range(kern.n_out())]
    kc_outs = [consts.name_out(i) for i in range(consts.n_out())]
    out = [] if same_kernel else [f"  {name}: the kernel differs from {rev}'s; the timing uses {rev}'s kernel"]
    for mode, (held, sliding, castors) in zip(spec.names, mode_table(m)):
        exe = tmp / f"{name}_{mode}"
        defs = {"PREFIX": f"wmrgen_{name}", "HEADER": f'"wmrgen_{name}.h"', "MODE": mode,
                "HAS_CASTOR": int(ncastor > 0), "NK_NEQ": ks["n_eq"], "NK_NR": ks["n_rows"],
                "NK_NC": ks["n_contacts"], "NK_NX": ks["nx"], "NK_NF": ks["n_force"],
                "NK_KC": f"WMRGEN_{name.upper()}_KERNEL_NC",
                "FORCE_STATES": ",".join(map(str, structured_table(m).force_states)), "NK_NU": len(m.input_labels),
                "NK_NP": len(m.parameters()), "NK_NW": nw, "NK_NCASTOR": ncastor, "P_DEFAULT": p,
                "N_HELD": len(held), "HELD": ",".join(map(str, held or (0,))),
                "N_SLIDING": len(sliding) // 4, "SLIDING": ",".join(map(str, sliding or (0,))),
                "N_CASTORS": len(castors) // 4, "CASTORS": ",".join(map(str, castors or (0,))),
                "KC_OUTS": ",".join(kc_outs), "K_OUTS(xd)": ",".join("xd" if o == "xdot_free" else o for o in k_outs),
                "B_FREE_CONST": int("b_free" in kc_outs), "A_FREE_CONST": int("a_free" in kc_outs)}
        if fixed_sizes:  # the model's sizes at compile time, as the model's core build passes them
            defs.update({"WM_N_EQ": ks["n_eq"], "WM_N_ROWS": ks["n_rows"], "WM_N_CONTACTS": ks["n_contacts"],
                         "WM_NX": ks["nx"], "WM_N_FORCE": ks["n_force"]})
        cflags = [*flags, "-std=c99", "-I", str(CSRC), *(f"-D{k}={v}" for k, v in defs.items())]
        compile_program([HARNESS, source, CSRC / "wm_structured.c"], exe,
                        flags=tuple(cflags))
        res = dict(line.split() for line in subprocess.run([str(exe)], capture_output=True, text=True,
                                                           check=True).stdout.splitlines())
        closed, structured, kernel = float(res["closed"]), float(res["structured"]), float(res["kernel"])
        line = (f"  {name:14s} {mode:18s} closed {closed:8.1f} ns   structured {structured:8.1f} ns "
                f"(kernel {kernel:6.1f})   ratio {structured / closed:5.2f}")
        if callgrind:
            n = instructions(exe, name, mode, tmp)
            line += (f"   instructions: closed {n['closed']:5.0f} structured {n['kernel'] + n['solve']:5.0f} "
                     f"(kernel {n['kernel']:4.0f}, solve {n['solve']:4.0f}) "
                     f"ratio {(n['kernel'] + n['solve']) / n['closed']:5.2f}")
        out.append(line)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["paper", "castor"])
    ap.add_argument("--callgrind", action="store_true", help="also instructions per call (valgrind)")
    ap.add_argument("--flags", default=" ".join(CORE_FLAGS),
                    help="compiler flags of every source (default: the compiled core's, wmrgen/sim/core.py)")
    ap.add_argument("--runtime-sizes", action="store_true",
                    help="wm_structured.c without the model's sizes at compile time (read from wm_sizes)")
    ap.add_argument("--baseline", default=CLOSED_FORM_REV,
                    help="the commit whose generated C gives the closed forms (default %(default)s)")
    args = ap.parse_args()
    if args.callgrind and not shutil.which("valgrind"):
        ap.error("--callgrind needs valgrind on the PATH")
    for k, v in machine_info().items():
        print(f"{k}: {v}")
    print("\nsize (CasADi SX instructions; the kernel is shared by every mode):")
    for name in args.models:
        print(sizes(name))
    flags = tuple(args.flags.split())
    sizes_note = "sizes from wm_sizes" if args.runtime_sizes else "the model's sizes at compile time"
    print(f"\nspeed (gcc {' '.join(flags)}; wm_structured.c with {sizes_note}; "
          f"ratio = structured / closed form at {args.baseline}, same run):")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.models:
            for line in speed(name, Path(tmp), args.callgrind, flags, not args.runtime_sizes, args.baseline):
                print(line, flush=True)
    print(f"\n{machine_info()['load']} (after)")


if __name__ == "__main__":
    main()
