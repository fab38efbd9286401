"""The code passes the project's linter (ruff) and type checker (mypy), both configured in pyproject.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys

from .conftest import ROOT


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff")
    cmd = [ruff] if ruff else [sys.executable, "-m", "ruff"]
    proc = subprocess.run([*cmd, "check", "--no-cache", "--output-format", "concise", "."], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert "No module named ruff" not in proc.stderr, "ruff is not installed: pip install -e '.[dev]'"
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_mypy_finds_nothing():
    # the files, the stub-less libraries and the strict core modules are in pyproject.toml [tool.mypy]
    proc = subprocess.run([sys.executable, "-m", "mypy", "--no-incremental", "--cache-dir", "/dev/null"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert "No module named mypy" not in proc.stderr, "mypy is not installed: pip install -e '.[dev]'"
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
