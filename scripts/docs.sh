#!/usr/bin/env bash
# Build the documentation site (sources: docs/site/) into build/docs/html/ (or the folder given
# as the first argument): offline (no intersphinx, nothing fetched), every warning an error
# (-W --keep-going), nitpicky (-n: every cross-reference must resolve), from a fresh environment
# (-E: every page read again, so no warning hides in an old build).  The notebooks run during
# the build; their outputs are cached in build/docs/jupyter_cache/ under a key of the sources
# (docs/site/conf.py), so a second build of the same checkout takes seconds.
# Open build/docs/html/index.html afterwards.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-build/docs/html}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"   # this checkout's wmrgen, for autodoc and the notebooks
python3 -m sphinx -b html -E -W --keep-going -n -q docs/site "$out"
echo "docs: $out/index.html"
