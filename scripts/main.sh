#!/usr/bin/env bash
# The main job: install, regenerate generated/ from the paper's model (checking it
# against the paper on the way), simulate the paper's cases, write the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q -e '.[dev]'
wmrgen derive
if wmrgen --help | grep -q reproduce; then
    wmrgen reproduce
fi
echo "done: generated/paper/paper_check.md lists every discrepancy with the paper"
