#!/usr/bin/env python3
"""Wall time of the compiled route (the model's C core) on a few runs, against another
checkout of wmrgen measured in the same run (issue 19: a core on the structured solve against
the closed forms it replaced).

A benchmark script, not a test: it prints times and ratios and never fails on them.

Each tree runs in its own process (PYTHONPATH = the tree), the trees alternate, and each
figure is the best of the rounds on a reused Simulator (the core compiled and loaded before
the first timed run).  The runs' switch sequences are compared between the trees: equal mode
sequences, and the largest difference of their switch times, are printed.

Usage:
    git worktree add --detach /tmp/wm-base <commit>
    python3 benchmarks/bench_core.py --baseline-tree /tmp/wm-base [--model skid_steer] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from machine import machine_info  # noqa: E402
from trees import run_in_tree  # noqa: E402

# (name, torques: (T_r, T_l) [N m], a ramp's end values, or a sinusoid's amplitude [N m], omega [rad/s]
# and phases (right, left) [rad], t_end [s]); the sinusoids drive the skid-steer through 25-40 switches
RUNS = [("straight", [4.0, 4.0], 2.0), ("turn", [3.0, 5.0], 10.0), ("spin", [6.0, -6.0], 10.0),
        ("ramp", ["ramp", 8.0, -8.0], 10.0), ("stickslip", ["sin", 25.0, 3.0, 0.0, 3.14159], 10.0),
        ("stickslip2", ["sin", 30.0, 5.0, 0.0, 1.5], 10.0)]

CHILD = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
import wmrgen
from wmrgen.torques import Ramp, Sinusoid
model, rounds, runs = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
sim = wmrgen.Simulator(model, options=wmrgen.Options(integrator="c"))
out = {}
for name, torques, t_end in runs:
    if torques[0] == "ramp":
        law = Ramp(0.0, t_end, (0.0, 0.0), tuple(torques[1:]))
    elif torques[0] == "sin":
        law = Sinusoid(amplitude=torques[1], omega=torques[2], phase=tuple(torques[3:]))
    else:
        law = tuple(torques)
    r = sim.run(torques=law, t_end=t_end)  # warm
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        r = sim.run(torques=law, t_end=t_end)
        best = min(best, time.perf_counter() - t0)
    out[name] = {"best_s": best, "switches": [[s.time, s.from_mode, s.to_mode] for s in r.switches]}
print(json.dumps(out))
"""


def measure(tree: Path, model: str, rounds: int) -> dict:
    return run_in_tree("bench_core", tree, CHILD, model, str(rounds), json.dumps(RUNS))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline-tree", type=Path, required=True, help="another checkout of wmrgen (a worktree)")
    ap.add_argument("--model", default="skid_steer")
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    if not (a.baseline_tree / "wmrgen" / "__init__.py").is_file():
        print(f"bench_core: {a.baseline_tree} is not a wmrgen checkout", file=sys.stderr)
        return 2
    print(", ".join(f"{k}: {v}" for k, v in machine_info().items()))
    ours: dict = {}
    base: dict = {}
    for _ in range(2):  # alternate the trees; keep each run's best
        for tree, acc in ((a.baseline_tree, base), (ROOT, ours)):
            for name, r in measure(tree, a.model, max(1, a.rounds // 2)).items():
                if name not in acc or r["best_s"] < acc[name]["best_s"]:
                    acc[name] = r
    for name, _, _ in RUNS:
        o, b = ours[name], base[name]
        seq_o, seq_b = [s[1:] for s in o["switches"]], [s[1:] for s in b["switches"]]
        if seq_o == seq_b:
            dt = max((abs(x[0] - y[0]) for x, y in zip(o["switches"], b["switches"])), default=0.0)
            same = f"same {len(seq_o)} switches, times within {dt:.1e} s"
        else:
            same = f"DIFFERENT switches ({len(seq_o)} against {len(seq_b)})"
        print(f"{a.model} {name:9s} {o['best_s'] * 1e3:9.2f} ms  baseline {b['best_s'] * 1e3:9.2f} ms  "
              f"ratio {o['best_s'] / b['best_s']:5.2f}  ({same})")
    print(machine_info()["load"] + " (after)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
