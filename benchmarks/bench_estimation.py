#!/usr/bin/env python3
"""Monte-Carlo evaluation of the slip detectors and friction estimators, and the cost of
the C filter step.  A benchmark script, not a test: it prints numbers and never fails on
them.

Part 1, the Monte Carlo (wmrgen.estimation.montecarlo; a plain loop or a pool of
--processes workers, each run seeded by its scenario, so the numbers do not depend on
either -- the sweep engine wmrgen.sweep is not used):

  scenarios  montecarlo.standard_scenarios: 200 runs (the paper's Cases I-III as stated,
             50 stick-slip runs of Case II's law at mu 0.06-0.15, 30 turning slides of
             Case III's torques at mu 0.08-0.19, 60 crossings of a low-friction patch
             along the path, 30 rolling drives of 20 s) times --scale, plus --extra-rolling
             rolling drives for the false-alarm rate; every truth has its masses, inertias,
             mass-centre height and wheel radii drawn within +-10 % of the filter's.
  sensors    SensorSpec() defaults: 100 Hz, encoders 4096 counts/rev, gyro 0.005 rad/s
             white + bias N(0, 0.01^2) drifting 2e-4 rad/s/sqrt(s), accelerometer 0.05 m/s^2
             white + bias N(0, 0.1^2) per axis drifting 2e-3 m/s^2/sqrt(s); no position fixes
             (a --fixes variant adds 5 Hz fixes of 5 cm on the patch scenarios).
  filters    the IMM (SlipIMM, compiled C step, estimating mu and the wheel radii) and the
             baseline (SlipEKF's algorithm compiled, equal to SlipEKF step by step) on the
             same sensor records.
  output     the figures of wmrgen.estimation.evaluate for both, the targets of issue 15,
             the ROC (IMM: alarm threshold on P(a wheel slides); baseline: slip_penalty), a
             smaller unequal_wheels Monte Carlo (a friction coefficient and a radius per wheel).

Part 2, the cost of one filter step in C (wmrgen.estimation.cexport.measure_cost): host
wall time (best of three runs of --steps steps over a recorded patch crossing) and the
instruction count per step (valgrind --tool=callgrind, where installed), double and float,
beside the compiled baseline step timed in the same run (ratio); the code size of the float
build for a Cortex-M4F (arm-none-eabi-gcc, with --arm: it takes about a minute).

  python3 benchmarks/bench_estimation.py                 # about 3 minutes on 2 cores
  python3 benchmarks/bench_estimation.py --quick         # 70 runs, no extra rolling: a smoke run
  python3 benchmarks/bench_estimation.py --json out.json # also write every figure
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import machine_info

import wmrgen
from wmrgen.estimation import SensorSpec, simulate_sensors
from wmrgen.estimation import montecarlo as mc
from wmrgen.estimation.scenarios import make_scenario, simulate_truth

THRESHOLDS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 0.97, 0.99, 0.999)
PENALTIES = (0.0, 1.0, 3.0, 6.0, 10.0, 20.0, 40.0)


def fmt(v, nd=3):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.{nd}f}"
    return str(v)


def print_summary(name, s):
    print(f"\n  {name}: {s['runs']} runs, {s['events']} slides ({s['fast_events']} reach 5 cm/s), "
          f"{s['rolling_hours']:.3f} h of rolling")
    rows = [
        ("detection delay after the onset, slides reaching 5 cm/s: median / 90 %", "delay_median_fast",
         "delay_p90_fast", "s"),
        ("detection time minus the time slip reaches 5 cm/s: median / 90 %", "delay5_median", "delay5_p90", "s"),
        ("missed: slides reaching 5 cm/s / all slides", "missed_fast", "missed_all", ""),
        ("false alarms: count / per hour of rolling", "false_alarms", "false_per_hour", "/h"),
        ("false alarms per hour, 95 % upper confidence limit", "false_per_hour_upper95", None, "/h"),
        ("share of rolling samples under alarm", "alarm_fraction_rolling", None, ""),
        ("|mu error| 0.5 s after the onset: median / 90 %", "mu_err05_median", "mu_err05_p90", ""),
        ("share of slides (>= 0.5 s) within 0.02 at 0.5 s", "mu_within_002", None, ""),
        ("RMS mu error after detection", "mu_rms_after", None, ""),
        ("2 sigma coverage of mu: all / sliding / rolling", "cover_mu", "cover_mu_slide", ""),
        ("NEES per dimension (velocities, biases, mu): all samples / median run", "nees_per_dim",
         "nees_per_dim_median_run", ""),
        ("NIS per dimension", "nis_per_dim", None, ""),
    ]
    for label, a, b, unit in rows:
        val = fmt(s[a]) + (" / " + fmt(s[b]) if b else "")
        if a == "cover_mu":
            val += " / " + fmt(s["cover_mu_roll"])
        print(f"    {label:74s} {val} {unit}")
    if s.get("cover_states"):
        print("    2 sigma coverage of the states: " + ", ".join(f"{k} {v:.3f}" for k, v in s["cover_states"].items()))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="times the 200 standard runs")
    ap.add_argument("--extra-rolling", type=int, default=180, help="extra 20 s rolling drives (false alarms)")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20000, help="filter steps timed in C")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--fixes", action="store_true", help="also the patch runs with 5 Hz position fixes")
    ap.add_argument("--arm", action="store_true", help="Cortex-M4F code size of the float step (slow)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.quick:
        args.scale, args.extra_rolling, args.steps = 0.35, 0, 5000
    out = {"machine": machine_info()}
    print("machine: " + "; ".join(f"{k} {v}" for k, v in out["machine"].items()))
    import casadi
    print(f"wmrgen {wmrgen.__version__}, CasADi {casadi.__version__}, numpy {np.__version__}")
    model = wmrgen.Model("paper")
    spec = SensorSpec()
    scen = mc.standard_scenarios(model, args.scale, extra_rolling=args.extra_rolling)
    print(f"\nPart 1: Monte Carlo, {len(scen)} runs, {args.processes} processes")
    t0 = time.perf_counter()
    res = mc.monte_carlo(model, scen, spec, filters=("imm", "baseline"), processes=args.processes, keep_records=True)
    wall = time.perf_counter() - t0
    steps = sum(len(s.t) - 1 for s in res.series["imm"])
    print(f"  {wall:.1f} s wall; {steps} filter steps; filter CPU: IMM {res.seconds['imm']:.1f} s, "
          f"baseline {res.seconds['baseline']:.1f} s")
    sums = {k: res.summary(k) for k in ("imm", "baseline")}
    for k in ("imm", "baseline"):
        print_summary(k.upper(), sums[k])
    print("\n  targets (IMM | baseline):")
    for a, b in zip(mc.targets(sums["imm"]), mc.targets(sums["baseline"])):
        print(f"    {a['what']:66s} {fmt(a['value'])} [{'met' if a['met'] else 'MISSED'}] | {fmt(b['value'])} "
              f"[{'met' if b['met'] else 'missed'}]   target {a['target']}")
    print("\n  per family (IMM): delay median fast / FA per h / mu err05 median / cover mu")
    fams = sorted({sc.family for sc in res.scenarios})
    out["families"] = {}
    for fam in fams:
        sf = mc.summarize([m for m in res.metrics["imm"] if m.family == fam])
        out["families"][fam] = {k: sf[k] for k in ("delay_median_fast", "false_per_hour", "mu_err05_median", "cover_mu",
                                                   "events", "fast_events", "missed_fast")}
        print(f"    {fam:11s} {fmt(sf['delay_median_fast'])} / {fmt(sf['false_per_hour'], 1)} / "
              f"{fmt(sf['mu_err05_median'])} / {fmt(sf['cover_mu'])}   ({sf['events']} slides, {sf['runs']} runs)")
    print("\n  ROC, IMM (threshold on P(a wheel slides)): threshold, false alarms/h, median delay (fast slides)")
    roc_imm = mc.roc_rows(res, "imm", THRESHOLDS)
    for r in roc_imm:
        print(f"    {r['threshold']:6.3f}  {r['false_per_hour']:9.2f}  {fmt(r['delay_median_fast'])}  "
              f"missed {r['missed_fast']}/{r['fast_events']}")
    print("  ROC, baseline (slip_penalty): penalty, false alarms/h, median delay (fast slides)")
    roc_base = mc.baseline_roc(model, res.records, PENALTIES)
    for r in roc_base:
        print(f"    {r['slip_penalty']:6.1f}  {r['false_per_hour']:9.2f}  {fmt(r['delay_median_fast'])}  "
              f"missed {r['missed_fast']}/{r['fast_events']}")
    drop = ("delays_fast", "delays5")
    out.update({"runs": len(scen), "summary": {k: {kk: vv for kk, vv in v.items() if kk not in drop}
                                              for k, v in sums.items()},
                "targets": {k: mc.targets(v) for k, v in sums.items()}, "roc_imm": roc_imm, "roc_baseline": roc_base,
                "wall_s": wall})
    if args.fixes:
        pat = [s for s in scen if s.family == "patch"]
        fx = mc.monte_carlo(model, pat, spec.with_(fix_rate=5.0), filters=("imm",), processes=args.processes)
        s = fx.summary("imm")
        print_summary("IMM with 5 Hz position fixes (patch runs)", s)
        out["fixes"] = {k: v for k, v in s.items() if k not in ("delays_fast", "delays5")}
    uw = wmrgen.Model("unequal_wheels")
    uscen = mc.standard_scenarios(uw, 0.15 if not args.quick else 0.1)
    ures = mc.monte_carlo(uw, uscen, spec, filters=("imm",), processes=args.processes)
    s = ures.summary("imm")
    print_summary("IMM on unequal_wheels (mu_r, mu_l, r_r, r_l estimated)", s)
    out["unequal_wheels"] = {k: v for k, v in s.items() if k not in ("delays_fast", "delays5")}

    print("\nPart 2: one filter step in C")
    from wmrgen.estimation.baseline_fast import _function
    from wmrgen.estimation.cexport import measure_cost
    sc = make_scenario(model, "patch", 1)
    tr = simulate_truth(model, sc, spec, mc._simulator(model, spec))
    data = simulate_sensors(model, tr.sampled, spec, np.random.default_rng(0))
    imm = mc.make_imm(model, spec, backend="casadi")
    costs = []
    for prec in ("double", "float"):
        c = measure_cost(model, imm, data, prec, steps=args.steps)
        costs.append(c)
        print(f"  IMM {prec:6s} {c['flags']}: {c['ns_per_step'] / 1e3:8.2f} us/step (runs: "
              + ", ".join(f"{v / 1e3:.2f}" for v in c["ns_runs"]) + ")"
              + (f", {c['instructions_per_step']:.0f} instructions/step (callgrind)" if "instructions_per_step" in c
                 else ""))
    # the compiled baseline step, timed in the same run
    from wmrgen.estimation.baseline_fast import run_fast
    ekf = mc.baseline_filter(model, spec)
    from wmrgen.estimation.sensors import baseline_measurements
    yb = baseline_measurements(model, data)
    run_fast(model, ekf, data.u, yb, data.t, "c")  # build
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(max(1, args.steps // len(data.t))):
            run_fast(model, mc.baseline_filter(model, spec), data.u, yb, data.t, "c")
        best = min(best, (time.perf_counter() - t0) / (max(1, args.steps // len(data.t)) * (len(data.t) - 1)))
    print(f"  baseline step (compiled, same loop incl. Python call overhead per record): {best * 1e6:.2f} us/step; "
          f"IMM / baseline = {costs[0]['ns_per_step'] / 1e3 / (best * 1e6):.2f}")
    print(f"  operations: IMM step {imm._step_fn.n_instructions()} CasADi instructions, baseline step "
          f"{_function(model, ekf).n_instructions()}")
    out["cost"] = {"imm": costs, "baseline_us_per_step": best * 1e6,
                   "imm_casadi_instructions": imm._step_fn.n_instructions()}
    if args.arm:
        from wmrgen import cbuild
        try:
            sizes = {}
            for opt in ("-O2", "-Os"):
                s = cbuild.cross_size([Path(costs[1]["source"])], flags=(*cbuild.CORTEX_M4F, opt))
                sizes[opt] = next(iter(s.values())).text
                print(f"  Cortex-M4F float step {opt}: {sizes[opt]} bytes of code")
            out["cost"]["arm_text"] = sizes
        except wmrgen.CBuildError as e:
            print(f"  Cortex-M4F: not built ({str(e).splitlines()[0]})")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
