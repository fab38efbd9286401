#!/usr/bin/env python3
"""The generated stepper on an emulated Cortex-M4F (issue 12): cost per step, the work
bound's effect on cost and accuracy, size and stack.

A benchmark script, not a test: it prints tables and never fails on the numbers
(tests/test_embedded.py holds the limits).

Part 1, size and stack: embedded/Makefile (-Os, --gc-sections, newlib-nano, no printf) and
  embedded/tools/size_report.py on size.elf (config_default, init, step).
Part 2, executed instructions per 1 ms step on QEMU's mps2-an386 (Cortex-M4F), Case III
  (T = 3, 5 N m, mu = 0.7) and Case II at mu = 0.1 (T = 4 sin t), 10 s from rest, float,
  for max_substeps = 64 (the default), 16, 8, 4: median, 99th percentile and worst step,
  the most sub-steps one step took, steps flagged APPROXIMATE, and the error against the
  adaptive reference (switch times, pose at 1 s intervals).  Instructions: -icount shift=0
  makes QEMU's virtual clock advance 1 ns per instruction; SysTick at 25 MHz then ticks
  once per 40 instructions (the firmware calibrates this with a loop of known length);
  resolution one tick (40 instructions).  QEMU does not model the cycles of a real part.
Part 3, calls into the dynamics per step (a COUNT_CALLS=1 firmware: ld --wrap counters)
  against the header's worst case, and a priced worst case per bound.
Part 4, the bound's effect on accuracy on the switching corpus of tests/test_hybrid_core.py
  (the paper model's scenarios): the host's float and double steppers (the same C as the
  target; tests/test_embedded.py shows the target's float numbers equal the host's float
  ones to 26 um) with max_substeps 64, 16, 8, 4 against the adaptive reference.

Usage:
    python3 benchmarks/bench_embedded.py                 # about 1 minute
    python3 benchmarks/bench_embedded.py --quick         # bounds 64 and 8 only, fewer scenarios
    python3 benchmarks/bench_embedded.py --readme        # also write the tables into embedded/README.md
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a source checkout without installing
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402

EMBEDDED = ROOT / "embedded"
BEGIN = "<!-- bench-report:begin (benchmarks/bench_embedded.py writes this part) -->"
END = "<!-- bench-report:end -->"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"embedded_{name}", EMBEDDED / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


fw = _load("firmware")
size_report = _load("size_report")


def table(head: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---:" if i else "---" for i in range(len(head))) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def part_size(build: Path) -> str:
    r = size_report.report(build, "wmrgen_paper", "_f")
    comps = r["sizes"]["components"]
    st = r["stack"]
    rows = [[c, comps[c]["code"]] for c in size_report.ORDER if c in comps and comps[c]["code"]]
    rows.append(["**dynamics + stepper**", f"**{r['generated_code']}** (limit 16384)"])
    rows.append(["whole size program (`arm-none-eabi-size` text)", r["sizes"]["size"]["text"]])
    top = sorted((e for e in r["sizes"]["per_function"] if e["component"] in ("dynamics", "stepper")),
                 key=lambda e: -e["bytes"])[:5]
    return "\n".join([
        "### Size and stack (size.elf: config_default, init, step; -Os, --gc-sections, newlib-nano)", "",
        table(["component", "code [B]"], rows), "",
        "Largest generated functions: " + ", ".join(f"`{e['function']}` {e['bytes']} B" for e in top) + ".", "",
        f"Worst stack path from `{st['root']}`: {st['bytes']} B (limit 2048): "
        + " > ".join(f"`{e['function']}` {e['frame']}" for e in st["path"]) + ".",
        f"From `{r['stack_init']['root']}`: {r['stack_init']['bytes']} B.  Heap: "
        f"{', '.join(r['heap']) or 'none'}; double-precision code: {', '.join(r['double_code']) or 'none'}."])


def reference_errors(c, ref) -> tuple[str, float, float]:
    same = [tuple(s[1:]) for s in c.switches] == [(s.from_mode, s.to_mode, s.reason) for s in ref.switches]
    dt = (max(abs(a[0] - b.time) for a, b in zip(c.switches, ref.switches)) if same and c.switches else 0.0)
    p = np.array([q[:4] for q in c.poses])
    r = np.array([fw.pose_at(ref, t) for t in np.round(p[:, 0], 3)])
    dx = float(np.max(np.abs(p[:, 1:3] - r[:, :2])))
    return ("yes" if same else "**no**"), dt, dx


def part_target(build: Path, bounds) -> tuple[str, dict]:
    elf = build / "fw.elf"
    refs = {name: fw.reference_run(name) for name in fw.CASES}
    rows, runs = [], {}
    for b in bounds:
        r = fw.parse(fw.run_qemu(elf, [f"bound={b}"]))
        k = fw.insns_per_tick(r["calib"])
        runs[b] = (r, k)
        for name, c in r["cases"].items():
            same, dt, dx = reference_errors(c, refs[name])
            rows.append([name, b, f"{c.cost['median'] * k:,.0f}", f"{c.cost['p99'] * k:,.0f}",
                         f"{c.cost['worst'] * k:,.0f}", c.end["work_max"], c.end["approx"], same,
                         f"{dt * 1e3:.3f}", f"{dx * 1e3:.3f}", c.stack["used"]])
    r0, k0 = runs[bounds[0]]
    calib = r0["calib"]
    text = "\n".join([
        "### Instructions per 1 ms step on the emulated Cortex-M4F (QEMU mps2-an386, float)", "",
        f"Counter: SysTick under `-icount shift=0`; calibration loop {calib['insns']} instructions = "
        f"{calib['ticks']} ticks ({k0:.1f} instructions per tick, the resolution).  init (mode selection "
        f"at rest): {r0['cases']['case_III'].cost['init'] * k0:,.0f} instructions.", "",
        table(["case", "max_substeps", "median", "p99", "worst", "most sub-steps in a step",
               "APPROXIMATE steps", "same switches as reference", "switch time error [ms]",
               "pose error [mm]", "stack used [B]"], rows)])
    return text, runs


def part_calls(bounds, runs) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        elf = fw.build(Path(tmp) / "count", COUNT_CALLS="1")
        rows = []
        for b in bounds:
            text = fw.run_qemu(elf, [f"bound={b}", "case=II"])
            c = fw.parse(text)["cases"]["case_II"]
            calls = next(fw.fields(l) for l in text.splitlines() if l.startswith("calls "))
            rows.append([b, c.end["work_max"], calls["rhs"], c.end["rhs_max"], calls["crossing"],
                         calls["first_crossing"], calls["velocity_reset"], calls["slip_velocities"], calls["select"],
                         5 * b])
    # price: the dearest one-sub-step step, the dearest extra sub-step of the steps that
    # needed more (their cost above a one-sub-step step, per extra sub-step; it includes
    # their one mode selection: conservative), and a mode selection (init: select + enter)
    r, k = runs[bounds[0]]
    one = max(c.cost["p99"] for c in r["cases"].values()) * k
    worst_one = max(c.cost["worst"] for c in r["cases"].values() if c.end["work_max"] == "1") * k
    per_select = r["cases"]["case_III"].cost["init"] * k
    sub = [(w["ticks"] * k - one) / (w["substeps"] - 1) for c in r["cases"].values() for w in c.work
           if w["substeps"] > 1]
    per_sub = max(sub) if sub else one
    priced = [[b, f"{worst_one + (b - 1) * per_sub + 8 * per_select:,.0f}",
               f"{(worst_one + (b - 1) * per_sub + 8 * per_select) / 168e3:.2f}"] for b in bounds]
    return "\n".join([
        "### Calls into the dynamics per step (Case II, mu = 0.1; COUNT_CALLS=1 firmware, per-step maxima)", "",
        table(["max_substeps", "most sub-steps", "rhs calls", "rhs counted by the core (st.rhs_evaluations)",
               "crossing", "first_crossing", "velocity_reset", "slip_velocities", "select",
               "header's worst case: 5 rhs x bound"],
              rows), "",
        "The core counts every right-hand side it evaluates (the two rhs columns agree), and no step "
        "exceeds the header's worst case.", "",
        "Priced worst case (an estimate, not a measurement): the dearest one-sub-step step "
        f"({worst_one:,.0f} instructions) + (bound - 1) x the dearest extra sub-step measured "
        f"({per_sub:,.0f}) + 8 mode selections (`max_switches_per_step`; one costs about "
        f"{per_select:,.0f}, the price of init).  The last column divides by 168,000 "
        "(a 168 MHz Cortex-M4F's cycles per 1 ms, at one instruction per cycle; a real part needs "
        "more cycles than instructions).  The bound itself is hard: no step does more than "
        "max_substeps sub-steps (the corpus table below; tests/test_embedded.py checks it).", "",
        table(["max_substeps", "instructions", "ms at 168 M instructions/s"], priced)])


def part_corpus(bounds, quick: bool) -> str:
    from tests.test_hybrid_core import CORPUS, adaptive_run, params, sequence, simulator, times
    from wmrgen.sim.core import load_stepper
    names = {"stick_slip_cycles", "turn_slip", "one_wheel_spinning", "spinning_start", "torque_steps",
             "grazing_above", "tipping", "equal_torques_onset"}
    if quick:
        names = {"stick_slip_cycles", "turn_slip", "spinning_start"}
    rows = []
    for sc in CORPUS:
        if sc.name not in names or sc.model != "paper":
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = adaptive_run(sc, "c")
        for precision in ("float", "double"):
            for b in bounds:
                sim = simulator(sc.model, "c")
                stp = load_stepper(sim.model, precision)
                spec = sim.spec
                cfg = stp.config(params(sim, sc), max_substeps=b)
                x0 = np.zeros(len(sim.model.state_labels)) if sc.x0 is None else np.asarray(sc.x0, float)
                rc, st = stp.init(cfg, x0, sc.torques(0.0, x0))
                sw, approx, status = [], 0, "completed"
                for k in range(round(sc.t_end / fw.STEP)):
                    rc = stp.step(cfg, st, sc.torques((k + 0.5) * fw.STEP, x0), fw.STEP)
                    approx += bool(rc & stp.spec.approximate)
                    for q in range(min(st.step_switches, 16)):
                        e = st.switch_log[q]
                        sw.append((float(e.t), spec.names[e.from_], spec.names[e.to],
                                   spec.modes[e.from_].crossings[e.crossing].label))
                    if stp.spec.status_name(rc) == "TIPPED":
                        status = "tipped"
                        break
                same = sequence(sw) == sequence(ref.switches) and status == ref.status
                dt = float(np.max(np.abs(times(sw) - times(ref.switches)))) if same and sw else 0.0
                dx = float(np.max(np.abs(np.array(st.x[:2]) - ref.x[-1, :2])))
                rows.append([sc.name, precision, b, "yes" if same else f"**no** ({len(sw)} vs {len(ref.switches)})",
                             f"{dt * 1e3:.3f}" if same else "-", f"{dx * 1e3:.3f}", approx,
                             f"{st.work_max}" + (" **(> bound)**" if st.work_max > b else "")])
    return "\n".join([
        "### The work bound's effect on accuracy (switching corpus, host stepper, against the adaptive reference)",
        "", table(["scenario", "precision", "max_substeps", "same switches and status", "switch time error [ms]",
                   "final position error [mm]", "APPROXIMATE steps", "most sub-steps in a step"], rows)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--readme", action="store_true", help="write the tables into embedded/README.md")
    ap.add_argument("--build", type=Path, help="build folder (default: a temporary one)")
    a = ap.parse_args()
    bounds = [64, 8] if a.quick else [64, 16, 8, 4]
    t0 = time.time()
    info = machine_info()
    with tempfile.TemporaryDirectory() as tmp:
        build = a.build or Path(tmp) / "paper-float"
        fw.build(build)
        parts = [part_size(build)]
        text, runs = part_target(build, bounds)
        parts.append(text)
        parts.append(part_calls(bounds, runs))
    parts.append(part_corpus(bounds, a.quick))
    import subprocess
    versions = "; ".join(subprocess.run(cmd, capture_output=True, text=True).stdout.splitlines()[0]
                         for cmd in (["arm-none-eabi-gcc", "--version"], ["qemu-system-arm", "--version"]))
    head = (f"Measured {info['date']} on {info['cpu']} ({versions}); "
            f"`python3 benchmarks/bench_embedded.py{' --quick' if a.quick else ''}`, {time.time() - t0:.0f} s.")
    body = head + "\n\n" + "\n\n".join(parts)
    print(body)
    if a.readme:
        readme = EMBEDDED / "README.md"
        text = readme.read_text()
        h, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        readme.write_text(f"{h}{BEGIN}\n{body}\n{END}{tail}")
        print(f"\nwrote the tables into {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
