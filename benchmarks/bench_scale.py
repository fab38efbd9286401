#!/usr/bin/env python3
"""What a model costs to generate and to compile, against a baseline checkout, in one run (issue 19).

A benchmark script, not a test: it prints numbers and ratios and never fails on them.

For each model it derives the model file with this checkout and with the baseline (a git
worktree of an older commit, e.g. ``git worktree add /tmp/base 439aa01``), each into a
temporary folder, one after the other, and reports per side:

  * the wall time of ``wmrgen derive --model models/<m>.toml --out DIR --full`` (one job);
  * the bytes the model's folder holds, and those of its C dynamics (double);
  * the wall time of gcc compiling the simulation core (hybrid core + dynamics, double,
    the runtime's flags ``-O3 -fno-math-errno``) into a shared library.

Usage:
    python3 benchmarks/bench_scale.py --baseline /tmp/base
    python3 benchmarks/bench_scale.py --baseline /tmp/base --models paper skid_steer
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine_info  # noqa: E402

FLAGS = ["-std=c99", "-O3", "-fno-math-errno", "-fPIC", "-shared"]


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def measure(tree: Path, model: str, tmp: Path) -> dict:
    out = tmp / tree.name
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(tree / "models" / f"{model}.toml"),
                    "--out", str(out), "--full", "--jobs", "1"], cwd=tree, env=env, check=True, capture_output=True)
    derive_s = time.perf_counter() - t0
    c = out / model / "c"
    srcs = [c / f"wmrgen_{model}_hybrid.c", c / f"wmrgen_{model}.c"]
    t0 = time.perf_counter()
    runtime = tree / "wmrgen" / "csrc"  # (the structured mode solve; older trees have none)
    subprocess.run(["gcc", *FLAGS, "-I", str(c), "-I", str(runtime), *map(str, srcs), "-o",
                    str(tmp / f"{tree.name}_{model}.so"), "-lm"], check=True, capture_output=True)
    compile_s = time.perf_counter() - t0
    return {"derive": derive_s, "compile": compile_s, "bytes": folder_bytes(out / model),
            "c_bytes": srcs[1].stat().st_size}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, type=Path, help="a checkout of the baseline commit")
    ap.add_argument("--models", nargs="+", default=["paper", "castor", "skid_steer"])
    args = ap.parse_args()
    for k, v in machine_info().items():
        print(f"{k}: {v}")
    base = args.baseline.resolve()

    def commit(tree: Path) -> str:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True,
                              text=True).stdout.strip()
    print(f"baseline: {base} ({commit(base)}); this: {ROOT} ({commit(ROOT)})")
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models:
            b = measure(base, model, Path(tmp))
            n = measure(ROOT, model, Path(tmp))
            print(f"  {model:14s} derive {n['derive']:6.1f} s (baseline {b['derive']:6.1f} s, "
                  f"{n['derive'] / b['derive']:.2f}x)   folder {n['bytes'] / 1e6:6.2f} MB "
                  f"({b['bytes'] / 1e6:6.2f}, {n['bytes'] / b['bytes']:.2f}x)   C dynamics "
                  f"{n['c_bytes'] / 1e6:5.2f} MB ({b['c_bytes'] / 1e6:5.2f})   core compile {n['compile']:6.1f} s "
                  f"({b['compile']:6.1f}, {n['compile'] / b['compile']:.2f}x)", flush=True)
    print(f"{machine_info()['load']} (after)")


if __name__ == "__main__":
    main()
