"""A non-editable install (a wheel in a fresh virtual environment) ships the generated
models and their model files, simulates the paper's cases from any folder, and derives
and simulates a model of the user's own outside the repository."""

from __future__ import annotations

import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import MODELS, ROOT

pytestmark = pytest.mark.slow


def run(cmd, cwd, timeout=600, env=None):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=env)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
    return proc


def _site_dirs() -> list[str]:
    """The running interpreter's site directories that exist (its own, its base's for a
    venv with --system-site-packages, the user's): where casadi, numpy, sympy are, however
    this interpreter was installed (system Python, a venv, pip install --user)."""
    dirs = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    out: list[str] = []
    for d in dirs:
        if d and Path(d).is_dir() and Path(d).name in ("site-packages", "dist-packages") and d not in out:
            out.append(d)
    return out


def clean_env() -> dict:
    """The environment for the venv's programs: no WMRGEN_* settings and no PYTHONPATH (which
    would put a source tree before the installed wheel)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("WMRGEN_") and k != "PYTHONPATH"}


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    """A fresh venv with the wheel of this checkout.  It sees the running interpreter's site
    directories (casadi, numpy, sympy: no downloads) through a .pth file of plain paths, so
    their own .pth files -- an editable install of wmrgen among them -- are not processed,
    and the venv's site-packages, with the wheel's wmrgen, comes first.  (Not
    --system-site-packages: from inside a venv that points at the base interpreter, whose
    packages may not be this interpreter's.)"""
    tmp = tmp_path_factory.mktemp("install")
    run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", ROOT, "-w", tmp / "dist"], cwd=tmp,
        env=clean_env())
    wheel = next((tmp / "dist").glob("wmrgen-*.whl"))
    run([sys.executable, "-m", "venv", tmp / "venv"], cwd=tmp, env=clean_env())
    py = tmp / "venv" / "bin" / "python"
    own = run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp,
              env=clean_env()).stdout.strip()
    (Path(own) / "wmrgen_test_parent_site.pth").write_text("".join(f"{d}\n" for d in _site_dirs()))
    run([py, "-m", "pip", "install", "-q", "--no-deps", wheel], cwd=tmp, env=clean_env())
    return tmp, py


def test_the_wheel_ships_the_models_and_runs_the_cases(venv):
    tmp, py = venv
    env = clean_env()
    proc = run([py, "-c", "import wmrgen; m = wmrgen.Model('paper'); print(m.folder); print(m.model_file_path); "
                "print(wmrgen.available_models())"], cwd=tmp, env=env)
    folder, model_file, names = proc.stdout.splitlines()
    site = tmp / "venv" / "lib"
    assert Path(folder).is_relative_to(site) and Path(model_file).is_relative_to(site)
    assert "'paper'" in names and "'unequal_wheels'" in names
    wm = tmp / "venv" / "bin" / "wmrgen"
    for case in ("I", "II", "III"):
        out = run([wm, "simulate", "--case", case, "--t-end", "2"], cwd=tmp, env=env).stdout
        assert "status completed" in out and "final pose" in out
    # no source checkout around: derive and reproduce ask for --out instead of writing into the package
    proc = subprocess.run([wm, "derive", "--model", MODELS / "paper.toml"], capture_output=True, text=True,
                          cwd=tmp, env=env, timeout=120)
    assert proc.returncode == 2 and "give --out DIR" in proc.stderr


def test_a_users_model_is_derived_and_simulated_outside_the_repository(venv):
    tmp, py = venv
    env = clean_env()
    work = tmp / "user"
    work.mkdir()
    text = (MODELS / "unequal_wheels.toml").read_text().replace('name = "unequal_wheels"', 'name = "my_robot"')
    (work / "my_robot.toml").write_text(text)
    wm = tmp / "venv" / "bin" / "wmrgen"
    run([wm, "derive", "--model", "my_robot.toml", "--out", "out"], cwd=work, env=env)
    out = run([wm, "simulate", "--model", "out/my_robot", "--torques", "3,5", "--t-end", "2"], cwd=work,
              env=env).stdout
    assert "on model my_robot" in out and "status completed" in out
    # editing a number in the model file is noticed (and the new value used) without regenerating
    (work / "my_robot.toml").write_text(text.replace("mu_r  = { value = 0.5,", "mu_r  = { value = 0.4,"))
    proc = run([wm, "simulate", "--model", "out/my_robot", "--torques", "3,5", "--t-end", "1"], cwd=work, env=env)
    assert "warning: " in proc.stderr and "mu_r 0.5 -> 0.4" in proc.stderr
    assert "mu_r = 0.4 (model my_robot)" in proc.stdout
