"""generated/ is exactly what the pipeline writes from models/, byte for byte.

To update it after changing derive/ or a model file: run `wmrgen derive`
(and commit the result).  `wmrgen derive --check` does what this test does."""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import subprocess
import sys

import pytest

from .conftest import GENERATED, ROOT


@functools.cache
def rendered():
    from derive.pipeline import default_models, render_all
    files, _ = render_all(default_models(ROOT), jobs=2)
    return files


def _index(out_root, files):
    from derive.pipeline import index_readme
    return index_readme(out_root, files)


def test_generated_is_up_to_date():
    from derive.tree import diff_tree
    problems = diff_tree(rendered(), GENERATED, _index)
    assert not problems, "generated/ is out of date; run `wmrgen derive`:\n" + "\n".join(problems)


def test_every_file_has_a_do_not_modify_preamble():
    for rel, data in rendered().items():
        if rel.endswith((".c", ".h")):
            head = data[:400].decode()
            assert "DO NOT MODIFY" in head and "SymPy 1.14.0" in head and "CasADi 3.8.2" in head, rel
        elif rel.endswith(".md"):
            assert "do not edit" in data[:600].decode(), rel
    assert "do not edit" in _index(GENERATED, rendered())[:200]


def test_check_flags_changed_missing_and_stale_files(tmp_path):
    """On one model (the flags do not depend on which): --check names every changed,
    missing and stale file, --force repairs them."""
    out = tmp_path / "generated"
    out.mkdir()
    shutil.copytree(GENERATED / "paper", out / "paper")
    (out / "paper" / "equations.md").write_text("edited by hand\n")
    (out / "paper" / "casadi" / "slip_rhs.casadi").unlink()
    (out / "paper" / "casadi" / "old_function.casadi").write_text("stale")
    man = json.loads((out / "paper" / "manifest.json").read_text())  # as if an older derivation wrote it
    man["files"]["casadi/old_function.casadi"] = hashlib.sha256(b"stale").hexdigest()
    (out / "paper" / "manifest.json").write_text(json.dumps(man))
    model = ["--model", str(ROOT / "models" / "paper.toml"), "--out", str(out)]
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--check", *model],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 1
    assert "out of date: paper/equations.md" in proc.stderr and "out of date: paper/manifest.json" in proc.stderr
    assert "-edited by hand" in proc.stderr
    assert "missing: paper/casadi/slip_rhs.casadi" in proc.stderr
    assert "stale (no longer generated): paper/casadi/old_function.casadi" in proc.stderr
    # and writing repairs it (--force: equations.md was edited by hand)
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--force", *model],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--check", *model],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert not (out / "paper" / "casadi" / "old_function.casadi").exists()
    assert (out / "paper" / "casadi" / "slip_rhs.casadi").read_bytes() == \
        (GENERATED / "paper" / "casadi" / "slip_rhs.casadi").read_bytes()


def test_versions_are_pinned():
    import casadi
    import sympy

    from derive.pipeline import PINNED
    assert sympy.__version__ == PINNED["sympy"] and casadi.__version__ == PINNED["casadi"]
    text = (ROOT / "pyproject.toml").read_text()
    assert f'sympy=={PINNED["sympy"]}' in text and f'casadi=={PINNED["casadi"]}' in text


HASH_SEED_MODELS = ("paper", "combined")  # the paper's path and every structural option


@pytest.mark.parametrize("seed", ["4242"])
def test_output_does_not_depend_on_hash_seed(seed, tmp_path):
    """Two fresh interpreters with different hash seeds write identical files."""
    code = ("import hashlib, sys; from pathlib import Path; from derive.pipeline import render_all;"
            "root=Path(sys.argv[1]); f,_=render_all([root/'models'/f'{m}.toml' for m in sys.argv[2:]], jobs=2);"
            "h=hashlib.sha256(); [h.update(k.encode()+f[k]) for k in sorted(f)]; print(h.hexdigest())")
    import hashlib
    files = {k: v for k, v in rendered().items() if k.split("/", 1)[0] in HASH_SEED_MODELS}
    assert files
    h = hashlib.sha256()
    for k in sorted(files):
        h.update(k.encode() + files[k])
    env = {**__import__("os").environ, "PYTHONHASHSEED": seed}
    proc = subprocess.run([sys.executable, "-c", code, str(ROOT), *HASH_SEED_MODELS], capture_output=True, text=True,
                          env=env,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == h.hexdigest()
