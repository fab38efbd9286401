"""Firmware practice (issue 23 item 4): static analysis and strict compilers over the
generated C of every shipped model and the example firmware, and the worst-case stack of
a step for every model.

  - cppcheck (warning, style, portability, performance) over each model's hybrid core and
    example program, double and float, the dynamics of C_HEAVY_MODELS (all models' with
    WMRGEN_LINT_ALL=1: see LINT_DYNAMICS), and over embedded/ (the example firmware, its
    support, the QEMU board and the size program): no finding;
  - clang -Weverything -Werror -fsyntax-only on each model's C, double and float: no
    warning, minus the list in embedded/lint.toml;
  - arm-none-eabi-gcc: each model's float dynamics and hybrid core built as embedded/Makefile
    builds them for the Cortex-M4F (-Wall -Wextra -pedantic -Wdouble-promotion
    -Wfloat-conversion -Werror) plus -Wconversion: no warning;
  - the worst stack path of a step (float, Cortex-M4F, -fstack-usage and the call graph:
    embedded/tools/size_report.py, as tests/test_embedded.py): printed for every model,
    finite, no recursion, every frame of fixed size and known; within 2 KB for the
    two-wheel models that meet it (WITHIN_2KB).

Every suppression is in embedded/lint.toml with its reason (and listed in
embedded/README.md).  Markers: lint (cppcheck, clang), arm.
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import subprocess
import sys
import tomllib

import pytest

from wmrgen.base.reader import load_model
from wmrgen.cbuild import RUNTIME_C

from .conftest import C_HEAVY_MODELS, GENERATED, MODELS, ROOT, STRUCTURES

EMBEDDED = ROOT / "embedded"
LINT = tomllib.loads((EMBEDDED / "lint.toml").read_text())
STACK_LIMIT = 2 * 1024  # bytes, as tests/test_embedded.py asserts for the paper model
TWO_WHEEL = [m for m in STRUCTURES if len(load_model(MODELS / f"{m}.toml").wheels) == 2]
# The 2 KB budget holds for these two-wheel models (measured 1360-2048 B). The other two-wheel
# models are 8-104 B over it (castor, dc_motor, slope, payload, combined: 2056-2152 B) and
# skid_steer (four wheels) needs 5808 B: their figures are printed and checked for soundness,
# not against the budget (embedded/README.md, Lint).
WITHIN_2KB = ["coulomb_static", "magic", "paper", "smooth", "unequal_wheels"]
# the firmware's C: the example, its support, the QEMU board and start-up, the size program
FIRMWARE = ["example/main.c", "support/report.c", "support/count_calls.c", "qemu/startup.c",
            "qemu/board_qemu.c", "size/size_main.c"]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"embedded_{name}", EMBEDDED / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


fw = _load("firmware")
size_report = _load("size_report")


def c_dir(model: str):
    d = GENERATED / model / "c"
    assert (d / f"wmrgen_{model}_hybrid_f.c").is_file(), f"no generated C for {model}: run `wmrgen derive`"
    return d


def float_flag(model: str) -> str:
    return f"WMRGEN_{model.upper()}_FLOAT"


def run(cmd, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)


# ---- cppcheck -------------------------------------------------------------------------------

def cppcheck_suppressions() -> list[str]:
    out = []
    for s in LINT["cppcheck"]["suppress"]:
        assert s["reason"].strip(), s
        out.append(f"--suppress={s['id']}" + (f":{ROOT / s['file']}" if "file" in s else ""))
    return out


def cppcheck(files, *flags, cwd=None) -> str:
    """The findings (empty when clean); cppcheck's exit code must agree."""
    cmd = ["cppcheck", *LINT["cppcheck"]["flags"], "--template={file}:{line}: {severity} [{id}] {message}",
           *cppcheck_suppressions(), *flags, *map(str, files)]
    proc = run(cmd, cwd=cwd)
    findings = [ln for ln in proc.stderr.splitlines() if "] " in ln and "[toomanyconfigs]" not in ln]
    assert (proc.returncode != 0) == bool(findings), (proc.returncode, proc.stderr[-3000:])
    return "\n".join(findings)


def model_units(model: str, dynamics: bool) -> list[tuple[str, list[str]]]:
    """(file, the configuration's flags) for the units of the model's C, double and float:
    the hybrid core and the example, and the dynamics where `dynamics`."""
    flag, m = float_flag(model), model
    units = [(f"wmrgen_{m}_hybrid.c", []), (f"wmrgen_{m}_hybrid_f.c", []),
             (f"example_{m}.c", ["-UWMRGEN_EXAMPLE_FLOAT"]), (f"example_{m}.c", ["-DWMRGEN_EXAMPLE_FLOAT"])]
    if dynamics:  # wmrgen_<m>_f.c defines the float flag and includes wmrgen_<m>.c
        units += [(f"wmrgen_{m}.c", [f"-U{flag}"]), (f"wmrgen_{m}_f.c", [])]
    return units


# cppcheck's value flow takes 60-90 s of CPU per MB of straight-line dynamics and configuration
# (22 s for paper's 0.37 MB, 42 s for magic's 0.48 MB, 46 s for castor's 0.79 MB; skid_steer's
# 2.2 MB had not finished after 9 min): the dynamics are checked, double and float, for the models whose whole dynamics
# the C tests compile (C_HEAVY_MODELS: the emitter writes the same kinds of code for every
# model), every model's with WMRGEN_LINT_ALL=1; the hybrid core and the example of every model.
LINT_DYNAMICS = STRUCTURES if os.environ.get("WMRGEN_LINT_ALL") == "1" else C_HEAVY_MODELS


@pytest.mark.lint
@pytest.mark.parametrize("model", STRUCTURES)
def test_cppcheck_clean_on_generated_c(model):
    d = c_dir(model)
    found = []
    for f, flags in model_units(model, dynamics=model in LINT_DYNAMICS):
        out = cppcheck([d / f], f"-I{d}", f"-I{RUNTIME_C}", *flags)
        if out:
            found.append(f"{f} {' '.join(flags)}:\n{out}")
    assert not found, "\n".join(found)


@pytest.mark.lint
@pytest.mark.parametrize("count_calls", [False, True])
def test_cppcheck_clean_on_example_firmware(count_calls):
    flags = [f"-I{c_dir('paper')}", f"-I{EMBEDDED / 'support'}", "-DWMRGEN_PREFIX=wmrgen_paper",
             '-DWMRGEN_HYBRID_HEADER="wmrgen_paper_hybrid_f.h"']
    flags.append("-DWMRGEN_COUNT_CALLS" if count_calls else "-UWMRGEN_COUNT_CALLS")
    assert cppcheck([EMBEDDED / f for f in FIRMWARE], *flags) == ""


# ---- clang -Weverything -----------------------------------------------------------------------

def clang_flags(precision: str) -> list[str]:
    off = list(LINT["clang"]["disable"]) + (list(LINT["clang"]["disable_double"]) if precision == "double" else [])
    assert all(w["reason"].strip() for w in off), off
    return [*LINT["clang"]["flags"], *(f"-Wno-{w['warning']}" for w in off)]


@pytest.mark.clang
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("model", STRUCTURES)
def test_clang_weverything_clean(model, precision):
    d, sfx = c_dir(model), "_f" if precision == "float" else ""
    found = []
    units = [(f"wmrgen_{model}{sfx}.c", []), (f"wmrgen_{model}_hybrid{sfx}.c", []),
             (f"example_{model}.c", ["-DWMRGEN_EXAMPLE_FLOAT"] if precision == "float" else [])]
    for f, extra in units:
        proc = run(["clang", *clang_flags(precision), *extra, f"-I{d}", f"-I{RUNTIME_C}", str(d / f)])
        if proc.returncode != 0 or "warning" in proc.stderr:
            found.append(f"{f}:\n{proc.stderr[-4000:]}")
    assert not found, "\n".join(found)


# ---- arm-none-eabi-gcc: the embedded build, plus -Wconversion; the stack of a step -----------

_BUILDS: dict = {}


def lint_build(model: str, tmp_path_factory) -> subprocess.CompletedProcess:
    """make lib (float) with the lint's extra warnings; raises on a warning (-Werror)."""
    key = ("lint", model)
    if key not in _BUILDS:
        out = tmp_path_factory.getbasetemp() / "fwlint" / f"{model}-float"
        try:
            _BUILDS[key] = fw.make(out, "lib", MODEL=model, PRECISION="float", WERROR=LINT["arm"]["extra_warnings"])
        except RuntimeError as e:
            _BUILDS[key] = e
    if isinstance(_BUILDS[key], RuntimeError):
        raise _BUILDS[key]
    return _BUILDS[key]


@pytest.mark.arm
@pytest.mark.parametrize("model", STRUCTURES)
def test_arm_gcc_wconversion_clean(model, tmp_path_factory):
    c_dir(model)
    log = lint_build(model, tmp_path_factory)
    compiles = [ln for ln in log.stdout.splitlines() if "arm-none-eabi-gcc" in ln and " -c " in ln]
    assert len(compiles) == 2, log.stdout  # the float dynamics and the hybrid core
    for line in compiles:
        words = shlex.split(line)
        for w in ("-std=c99", "-mcpu=cortex-m4", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Wall", "-Wextra",
                  "-Wconversion", "-Wdouble-promotion", "-Werror"):
            assert w in words, (w, line)
    assert "warning" not in log.stderr, log.stderr[-4000:]


@pytest.mark.arm
@pytest.mark.parametrize("model", STRUCTURES)
def test_worst_stack_of_a_step(model, tmp_path_factory):
    """The same analysis as test_embedded's, for every model: the size program (config_default,
    init and step, --gc-sections) built for the Cortex-M4F in float."""
    c_dir(model)
    out = tmp_path_factory.getbasetemp() / "fwlint" / f"{model}-float"  # lint_build's lib is reused
    fw.make(out, str(out / "size.elf"), MODEL=model, PRECISION="float")
    prefix = f"wmrgen_{model}"
    st = size_report.stack(out, prefix, "_f")
    st_init = size_report.stack(out, prefix, "_f", root=f"{prefix}_init_f")
    path = " > ".join(f"{e['function']} {e['frame']}" for e in st["path"])
    print(f"\n{model}: worst stack path from {st['root']}: {st['bytes']} B ({path}); init {st_init['bytes']} B")
    for s in (st, st_init):
        assert not s["recursion"], s["recursion"]
        assert not s["dynamic_frames"], s["dynamic_frames"]  # every frame has a fixed size
        assert s["path"][0]["source"] == "su" and all(e["source"] != "unknown" for e in s["path"]), s["path"]
        assert 0 < s["bytes"] < 1 << 20
    assert st["path"][0]["function"] == f"{prefix}_step_f"
    assert set(WITHIN_2KB) <= set(TWO_WHEEL)
    if model in WITHIN_2KB:
        assert st["bytes"] <= STACK_LIMIT, f"{model}: the step's worst stack path is {st['bytes']} B > {STACK_LIMIT} B"


# ---- the suppressions are documented ----------------------------------------------------------

def test_every_suppression_is_in_the_readme():
    readme = (EMBEDDED / "README.md").read_text()
    names = ([s["id"] for s in LINT["cppcheck"]["suppress"]]
             + [f"-Wno-{w['warning']}" for w in LINT["clang"]["disable"] + LINT["clang"]["disable_double"]])
    missing = [n for n in names if f"`{n}`" not in readme]
    assert not missing, f"embedded/README.md (Lint) does not list {missing}"
