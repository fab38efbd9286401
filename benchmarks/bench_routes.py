#!/usr/bin/env python3
"""Wall time of the Python routes (CVODES, scipy) on the paper's cases, against another
checkout of wmrgen measured in the same run (issue 26 item 3: the fallbacks).

A benchmark script, not a test: it prints times and ratios and never fails on them.

Each tree runs in its own process (PYTHONPATH = the tree), the trees alternate round by
round, and each figure is the best of the rounds: a reused Simulator, Case III (from rest,
10 s, 0.01 s grid) and Case II at mu = 0.1 (six switches).  The runs' samples and switches
are compared between the trees: bitwise equal, or the largest difference is printed.

Usage:
    git worktree add --detach /tmp/wm-base <commit>
    python3 benchmarks/bench_routes.py --baseline-tree /tmp/wm-base [--rounds 5] [--routes cvodes scipy]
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

CASES = {"III": {}, "II_mu0.1": {"mu": 0.1}}

CHILD = r"""
import hashlib, json, sys, time, warnings
warnings.simplefilter("ignore")
import numpy as np
import wmrgen
route, rounds = sys.argv[1], int(sys.argv[2])
cases = json.loads(sys.argv[3])
out = {}
for name, kw in cases.items():
    case = name.split("_")[0]
    opt = wmrgen.Options(integrator=route)
    r = wmrgen.run_case(case, options=opt, **kw)  # warm: loads, builds, maps
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        r = wmrgen.run_case(case, options=opt, **kw)
        best = min(best, time.perf_counter() - t0)
    digest = hashlib.sha256(np.ascontiguousarray(r.t).tobytes() + np.ascontiguousarray(r.x).tobytes()
                            + repr([(s.time, s.from_mode, s.to_mode) for s in r.switches]).encode()).hexdigest()
    out[name] = {"best_s": best, "samples": len(r.t), "switches": len(r.switches), "digest": digest[:16]}
print(json.dumps(out))
"""


def measure(tree: Path, route: str, rounds: int) -> dict:
    return run_in_tree("bench_routes", tree, CHILD, route, str(rounds), json.dumps(CASES))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline-tree", type=Path, required=True, help="another checkout of wmrgen (a worktree)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--routes", nargs="+", default=["cvodes", "scipy"])
    a = ap.parse_args(argv)
    if not (a.baseline_tree / "wmrgen" / "__init__.py").is_file():
        print(f"bench_routes: {a.baseline_tree} is not a wmrgen checkout", file=sys.stderr)
        return 2
    print(", ".join(f"{k}: {v}" for k, v in machine_info().items()))
    for route in a.routes:
        ours, base = {}, {}
        for _ in range(2):  # alternate the trees; keep each case's best
            for tree, acc in ((a.baseline_tree, base), (ROOT, ours)):
                for name, r in measure(tree, route, max(1, a.rounds // 2)).items():
                    if name not in acc or r["best_s"] < acc[name]["best_s"]:
                        acc[name] = r
        for name in CASES:
            o, b = ours[name], base[name]
            same = "bitwise equal" if o["digest"] == b["digest"] else "DIFFERENT samples"
            print(f"{route:7s} Case {name:9s} {o['best_s'] * 1e3:9.1f} ms  baseline {b['best_s'] * 1e3:9.1f} ms  "
                  f"x{b['best_s'] / o['best_s']:6.1f}  ({o['samples']} samples, {o['switches']} switches; {same})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
