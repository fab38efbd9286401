#!/usr/bin/env bash
# The main job: set up the machine (scripts/setup.sh), regenerate generated/ from the
# model files (checking the paper's model against the paper on the way), check that it
# is up to date, and simulate the paper's cases into docs/reproduction.md with figures.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
wmrgen derive
wmrgen derive --check
wmrgen reproduce
echo "done: generated/paper/paper_check.md lists every discrepancy with the paper;"
echo "      docs/reproduction.md compares the paper's cases with the model (figures in docs/figures/)"
