#!/usr/bin/env bash
# The main job: install, regenerate generated/ from the paper's model (checking it
# against the paper on the way), simulate the paper's cases, write the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q -e '.[dev]'
wmrgen derive
wmrgen derive --check
wmrgen reproduce
echo "done: generated/paper/paper_check.md lists every discrepancy with the paper;"
echo "      docs/reproduction.md compares the paper's cases with the model (figures in docs/figures/)"
