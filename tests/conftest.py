"""Shared fixtures: derivations are cached per test session (they take seconds)."""

from __future__ import annotations

import functools
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

# marker -> (a program it needs on the PATH, how to get it)
TOOLS = {
    "compiler": (("gcc", "cc"), "install gcc (apt-get install gcc libc6-dev)"),
    "arm": (("arm-none-eabi-gcc",), "install the ARM toolchain (apt-get install gcc-arm-none-eabi "
                                    "libnewlib-arm-none-eabi), as ./scripts/main.sh does"),
    "qemu": (("qemu-system-arm",), "install QEMU (apt-get install qemu-system-arm), as ./scripts/main.sh does"),
    "browser": (("chromium",), "install chromium (apt-get install chromium), as ./scripts/main.sh does"),
    "lint": (("cppcheck",), "install cppcheck (apt-get install cppcheck), as ./scripts/setup.sh does"),
    "clang": (("clang",), "install clang (apt-get install clang), as ./scripts/setup.sh does"),
}


def pytest_collection_modifyitems(config, items):
    """Tests marked compiler/arm/qemu/browser/lint/clang are skipped, with the reason, where the tool is missing.
    CI (WMRGEN_REQUIRE_ALL=1, set by .ci/run) refuses any skip: see pytest_sessionfinish."""
    missing = {m: hint for m, (progs, hint) in TOOLS.items() if not any(shutil.which(p) for p in progs)}
    for item in items:
        for marker, hint in missing.items():
            if item.get_closest_marker(marker):
                item.add_marker(pytest.mark.skip(reason=f"needs {TOOLS[marker][0][0]}: {hint}"))


_SKIPPED: list[str] = []


def pytest_runtest_logreport(report):
    if report.skipped:
        _SKIPPED.append(f"{report.nodeid}: {report.longrepr[-1] if isinstance(report.longrepr, tuple) else ''}")


def pytest_sessionfinish(session, exitstatus):
    if os.environ.get("WMRGEN_REQUIRE_ALL") == "1" and _SKIPPED and not hasattr(session.config, "workerinput"):
        print(f"\nWMRGEN_REQUIRE_ALL=1: {len(_SKIPPED)} tests were skipped, and nothing may be skipped here:")
        for line in _SKIPPED[:20]:
            print(f"  {line}")
        session.exitstatus = 1
MODELS = ROOT / "models"
GENERATED = ROOT / "generated"


# every shipped model file: the tests that hold for any structure run on each
STRUCTURES = sorted(p.stem for p in MODELS.glob("*.toml"))
# The C tests that compile a model's whole dynamics file for themselves (C = CasADi at 1000
# points, strict builds, Cortex-M4F objects) run on the paper's two models and on `castor`,
# the smallest structural model (three contacts, full load balance, gyroscopics, castor
# resistance): the emitter writes the same kinds of code for every model, and compiling a
# 2-4 MB structural dynamics file takes up to a minute.  The sanitizers instrument the
# dynamics of the paper's two models (SANITIZED_MODELS) and the hybrid core of all three.
# The other structural models' C runs through the compiled core in tests/test_structures.py
# and tests/witness/ against hand physics.
C_HEAVY_MODELS = ["paper", "unequal_wheels", "castor"]
SANITIZED_MODELS = ["paper", "unequal_wheels"]


@functools.cache
def derivation(name: str):
    from derive.pipeline import derive_model
    from wmrgen.base.reader import load_model
    return derive_model(load_model(MODELS / f"{name}.toml"))


@pytest.fixture(scope="session")
def paper():
    return derivation("paper")


@pytest.fixture(scope="session")
def variant():
    return derivation("unequal_wheels")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def random_parameters(spec, rng, spread=0.3):
    """Defaults perturbed by +-spread (relative), keeping signs; friction coefficients in
    [0.1, 1.2]; a magic-formula shape factor C in [1.1, 1.9] (the law needs 1 < C < 2)."""
    friction = {w.friction.mu.parameter for w in spec.wheels}
    shape_c = {w.friction.shape("C").parameter for w in spec.wheels if w.friction.law == "magic"}
    out = {}
    for p in spec.parameters:
        v = p.value * (1 + spread * rng.uniform(-1, 1))
        if p.symbol in friction:
            v = rng.uniform(0.1, 1.2)
        if p.symbol in shape_c:
            v = rng.uniform(1.1, 1.9)
        out[p.symbol] = v
    return out


def random_state(rng, scale=2.0):
    x = rng.normal(size=13) * scale
    return x
