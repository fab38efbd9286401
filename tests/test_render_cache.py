"""Verified renders (derive/render_cache.py): `wmrgen derive` and `--check` reuse a model's
folder only while it holds exactly what the same inputs rendered; an edited file, another
model file or `--full` derives again."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .conftest import ROOT

PAPER = ROOT / "models" / "paper.toml"


def derive(*args, cache):
    env = {**os.environ, "WMRGEN_CACHE": str(cache)}
    return subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", *args], capture_output=True, text=True,
                          timeout=600, env=env, cwd=ROOT)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    base = tmp_path_factory.mktemp("render_cache")
    out, cache = base / "out", base / "cache"
    first = derive("--model", str(PAPER), "--out", str(out), cache=cache)
    assert first.returncode == 0, first.stderr
    assert "derived" in first.stdout and "matched" not in first.stdout
    return out, cache


def test_check_reuses_a_verified_render(rendered):
    out, cache = rendered
    again = derive("--model", str(PAPER), "--out", str(out), "--check", cache=cache)
    assert again.returncode == 0, again.stderr
    assert "is up to date" in again.stdout and "1 of 1 models matched a verified render" in again.stdout


def test_an_edited_file_is_derived_again_and_reported(rendered, tmp_path):
    out, cache = rendered
    target = out / "paper" / "equations.md"
    original = target.read_bytes()
    try:
        target.write_bytes(original + b"\nedited\n")
        check = derive("--model", str(PAPER), "--out", str(out), "--check", cache=cache)
        assert check.returncode == 1 and "equations.md" in check.stderr, check.stderr
    finally:
        target.write_bytes(original)
    full = derive("--model", str(PAPER), "--out", str(out), "--check", "--full", cache=cache)
    assert full.returncode == 0 and "derived" in full.stdout and "matched" not in full.stdout


def test_another_model_file_is_another_key(rendered, tmp_path):
    """The same model name from a changed file (here: its description) is not taken from the
    folder: it is derived, and the folder is then out of date."""
    out, cache = rendered
    changed = tmp_path / "paper.toml"
    text = PAPER.read_text(encoding="utf-8")
    changed.write_text(text.replace('description = "', 'description = "(changed) ', 1), encoding="utf-8")
    check = derive("--model", str(changed), "--out", str(out), "--check", cache=cache)
    assert check.returncode == 1 and "matched" not in check.stdout, (check.stdout, check.stderr)
