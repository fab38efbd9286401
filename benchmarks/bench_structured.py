#!/usr/bin/env python3
"""The structured form against the per-mode closed forms (issue 19), measured in one run.

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

Part 1, size: per model, the CasADi SX instructions of the one kernel (derive/contacts/
kernels.py) against the sum over the modes of the closed-form right-hand sides and of
their AD Jacobians (what the generated code carried per mode before the Jacobians came
from the kernel), and the bytes of the generated C dynamics file.

Part 2, speed: per model and mode, ns per call of the generated closed-form
``<mode>_rhs`` (gcc -O2) against the kernel + the runtime's wm_mode_eval
(wmrgen/csrc/wm_structured.c; the kernel's parameter stage and wm_mode_prepare once,
outside the loop, as a core does per parameter set), on the same 64 states, best of 7
(the harness is benchmarks/harness/structured.c).  With ``--callgrind`` also the
instructions per call (valgrind's callgrind, the difference of two runs of 200 and 1,200
calls: noise-free where the timings on a shared machine are not).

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

import wmrgen  # noqa: E402
from wmrgen.cbuild import compile_program  # noqa: E402
from wmrgen.model import Model  # noqa: E402
from wmrgen.sim.spec import load_spec  # noqa: E402
from wmrgen.structured import kernel_sizes, mode_table, structured_table  # noqa: E402

HARNESS = Path(__file__).resolve().parent / "harness" / "structured.c"
CSRC = Path(wmrgen.__file__).parent / "csrc"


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


def instructions(exe: Path, loop: str, tmp: Path) -> float:
    """Instructions per call of one of the harness's loops (callgrind, two call counts)."""
    total = []
    for calls in (200, 1200):
        out = tmp / f"{exe.name}.{loop}.{calls}.cg"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), loop, str(calls)],
                       capture_output=True, text=True, check=True)
        total.append(int(re.search(r"^summary:\s+(\d+)", out.read_text(), re.M).group(1)))
    return (total[1] - total[0]) / 1000


def speed(name: str, tmp: Path, callgrind: bool = False) -> list[str]:
    m = Model(ROOT / "generated" / name)
    spec = load_spec(m.manifest)
    ks = kernel_sizes(m)
    nw = len(spec.wheels)
    ncastor = len(spec.contacts) - nw
    p = ",".join(repr(float(v)) for v in m.parameters())
    out = []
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
                "N_CASTORS": len(castors) // 4, "CASTORS": ",".join(map(str, castors or (0,)))}
        flags = ["-O2", "-std=c99", "-I", str(CSRC), *(f"-D{k}={v}" for k, v in defs.items())]
        compile_program([HARNESS, m.folder / "c" / f"wmrgen_{name}.c", CSRC / "wm_structured.c"], exe,
                        flags=tuple(flags))
        res = dict(line.split() for line in subprocess.run([str(exe)], capture_output=True, text=True,
                                                           check=True).stdout.splitlines())
        closed, structured, kernel = float(res["closed"]), float(res["structured"]), float(res["kernel"])
        line = (f"  {name:14s} {mode:18s} closed {closed:8.1f} ns   structured {structured:8.1f} ns "
                f"(kernel {kernel:6.1f})   ratio {structured / closed:5.2f}")
        if callgrind:
            ic, isx, ik = (instructions(exe, loop, tmp) for loop in ("closed", "structured", "kernel"))
            line += (f"   instructions: closed {ic:6.0f} structured {isx:6.0f} (kernel {ik:6.0f}, "
                     f"solve {isx - ik:5.0f}) ratio {isx / ic:5.2f}")
        out.append(line)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["paper", "castor"])
    ap.add_argument("--callgrind", action="store_true", help="also instructions per call (valgrind)")
    args = ap.parse_args()
    if args.callgrind and not shutil.which("valgrind"):
        ap.error("--callgrind needs valgrind on the PATH")
    for k, v in machine_info().items():
        print(f"{k}: {v}")
    print("\nsize (CasADi SX instructions; the kernel is shared by every mode):")
    for name in args.models:
        print(sizes(name))
    print("\nspeed (gcc -O2; ratio = structured / closed form, same run):")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.models:
            for line in speed(name, Path(tmp), args.callgrind):
                print(line, flush=True)
    print(f"\n{machine_info()['load']} (after)")


if __name__ == "__main__":
    main()
