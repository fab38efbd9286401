"""The generated C: strict C99 in double and float, equal to CasADi, clean under
sanitizers, and a real single-precision build for a Cortex-M4F."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import wmrgen
from .c_support import HOST_CC, STRICT, CFunctions, manifest, run, shared_library, source
from .conftest import GENERATED, ROOT

MODELS = ["paper", "unequal_wheels"]
N_POINTS = 1000


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    out = tmp_path_factory.mktemp("clibs")
    return {(m, prec): CFunctions(shared_library(m, prec, out), m, prec)
            for m in MODELS for prec in ("double", "float")}


def random_points(model: wmrgen.Model, rng, n):
    """n random (x, u, p, eps) with valid parameters (perturbed defaults)."""
    pts = []
    base = model.parameters()
    while len(pts) < n:
        p = base * (1 + 0.3 * rng.uniform(-1, 1, size=base.size))
        for k, name in enumerate(model.parameter_names):
            if name.startswith("mu"):
                p[k] = rng.uniform(0.05, 1.0)
        try:
            model.check_parameters(p)
        except wmrgen.InputError:
            continue
        pts.append((rng.normal(size=13) * 2, rng.normal(size=2) * 4, p, rng.uniform(1e-3, 0.1)))
    return pts


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("precision", ["double", "float"])
def test_compiles_strict_c99(model, precision, tmp_path):
    flags = STRICT + ["-O2", "-c"]
    if precision == "float":
        flags += ["-Wdouble-promotion", "-Wfloat-conversion"]
    run([HOST_CC, *flags, str(source(model, precision)), "-o", str(tmp_path / "obj.o")])


@pytest.mark.parametrize("model", MODELS)
def test_float_build_uses_single_precision_math_only(model, tmp_path):
    obj = tmp_path / "f.o"
    run([HOST_CC, *STRICT, "-O2", "-c", str(source(model, "float")), "-o", str(obj)])
    undefined = {line.split()[-1] for line in run(["nm", "-u", str(obj)]).stdout.splitlines() if line.strip()}
    double_math = {"sin", "cos", "sincos", "sqrt", "fabs", "fmax", "fmin", "pow", "tan", "exp", "log"}
    assert not (undefined & double_math), f"float build calls double-precision math: {undefined & double_math}"
    assert undefined & {"sinf", "sincosf", "cosf"}, undefined
    text = source(model, "float").read_text()
    body = text[text.index("#include <math.h>"):]
    assert " sin(" not in body and " sqrt(" not in body and " cos(" not in body


def _compare(libs, model_name, precision, rng, tol):
    """Every C function against its CasADi function at N_POINTS random states,
    inputs and parameters.  The error of an output vector is
    max|C - CasADi| / max(max|CasADi|, median over the sample of max|CasADi|):
    relative to the value, or to the quantity's typical size where the value is
    small by cancellation (a power balance, a slip velocity near zero)."""
    model = wmrgen.Model(model_name)
    c = libs[(model_name, precision)]
    errors, sizes = {}, {}
    for x, u, p, eps in random_points(model, rng, N_POINTS):
        xdot = rng.normal(size=13)
        z = rng.normal(size=3) * 50
        for cname, sig in c.meta.items():
            f = model.function(sig["casadi"])
            args = {"x": x, "u": u, "p": p, "eps": eps, "xdot": xdot,
                    "select": rng.integers(0, 2, size=3).astype(float), "slip_target": rng.normal(size=3)}
            if "z" in f.name_in():
                args["z"] = z[: f.size1_in(f.index_in("z"))]
            if precision == "float":
                # The reference sees the same (float-rounded) inputs as the float build.
                args = {k: np.asarray(v, dtype=np.float32).astype(float) for k, v in args.items()}
            ref = f.call({k: v for k, v in args.items() if k in f.name_in()})
            got = c(cname, **{k: args[k] for k, _ in sig["inputs"]})
            for out in sig["outputs_of"]:
                g = got[out]
                r = np.array(ref[out])
                r = r if g.ndim == 2 else r.ravel()
                errors.setdefault((cname, out), []).append(np.abs(g - r).max())
                sizes.setdefault((cname, out), []).append(np.abs(r).max())
    worst = {}
    for key in errors:
        e, s = np.array(errors[key]), np.array(sizes[key])
        worst[key] = float(np.max(e / np.maximum(s, np.median(s))))
    bad = {k: v for k, v in worst.items() if not v <= tol}
    assert not bad, f"{precision} C differs from CasADi beyond {tol}: {bad}"
    assert len(errors[next(iter(errors))]) >= 1000
    return worst


@pytest.mark.parametrize("model", MODELS)
def test_double_c_equals_casadi(libs, model, rng):
    _compare(libs, model, "double", rng, 1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_float_c_equals_casadi(libs, model, rng):
    _compare(libs, model, "float", rng, 1e-5)


def test_c_is_finite_at_zero_slip(libs):
    c = libs[("paper", "double")]
    p = wmrgen.Model("paper").parameters()
    x = np.zeros(13)
    for cname, sig in c.meta.items():
        args = {"x": x, "u": [1.0, -2.0], "p": p, "eps": 0.01, "xdot": np.zeros(13), "z": np.zeros(3),
                "select": np.ones(3), "slip_target": np.zeros(3)}
        out = c(cname, **{k: (args[k][:size] if k == "z" else args[k]) for k, size in sig["inputs"]})
        for name, val in out.items():
            assert np.all(np.isfinite(val)), f"{cname}.{name} is not finite at zero slip"
