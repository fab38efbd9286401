"""Run a benchmark's child program in another checkout of wmrgen (its own process, PYTHONPATH =
the tree), for the scripts that compare two trees in one run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def run_in_tree(script: str, tree: Path, child: str, *args: str) -> dict:
    """The JSON the child program prints last, run in tree; a one-line exit naming the script and
    the tree where it fails."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", child, *args], env=env, capture_output=True, text=True, cwd=tree)
    if proc.returncode != 0:
        raise SystemExit(f"{script}: the run in {tree} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])
