"""The generated C: strict C99 in double and float, equal to CasADi, clean under
sanitizers, and a real single-precision build for a Cortex-M4F."""

from __future__ import annotations

import re

import numpy as np
import pytest

import wmrgen
from wmrgen.sim.spec import load_spec

from .c_support import HOST_CC, STRICT, CFunctions, manifest, reference, run, shared_library, source
from .conftest import C_HEAVY_MODELS, GENERATED

pytestmark = pytest.mark.compiler

MODELS = C_HEAVY_MODELS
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
        # past the load-transfer bound (a diagnostic, no longer a refusal) a sliding mode's
        # loads can be near-singular, where any two evaluation orders differ by more than the
        # tolerance: the comparison stays inside it, as it did while the bound refused
        if not all(holds for _, _, holds, _ in model.diagnostics(p)):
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
    # the float build as the compiler sees it (one source for both precisions: the wrapper
    # defines the float flag and includes the source)
    text = run([HOST_CC, "-E", "-P", str(source(model, "float"))]).stdout
    first = re.search(rf"int wmrgen_{model}_\w+_f\([^;{{]*\)\s*\{{", text)  # the first definition
    body = text[first.start():]
    assert " sin(" not in body and " sqrt(" not in body and " cos(" not in body
    assert " sinf(" in body or " cosf(" in body


def hybrid_inputs(model, sig: dict, rng, at_rest: bool = False) -> dict:
    """The hybrid functions' extra inputs, sized from the manifest signature: the threshold
    vector h (the spec's adaptive values), guard values c with their armed flags and passage
    values, the previous wheel forces f_prev and the previous mode's index."""
    sizes = dict(sig["inputs"])
    spec = load_spec(model.manifest)
    out = {}
    if "h" in sizes:
        out["h"] = np.array(spec.h("adaptive"))
    if "c" in sizes and "prepare" not in sig:  # a staged function's c is its prepared constants
        out["c"] = np.zeros(sizes["c"]) if at_rest else rng.normal(size=sizes["c"])
    if "armed" in sizes:
        out["armed"] = np.ones(sizes["armed"]) if at_rest else rng.integers(0, 2, size=sizes["armed"]).astype(float)
    if "passage" in sizes:  # a slip's passage value per crossing, 1e30 where none
        n = sizes["passage"]
        out["passage"] = np.full(n, 1e30) if at_rest else np.where(rng.integers(0, 2, size=n) > 0,
                                                                     rng.normal(size=n), 1e30)
    if "f_prev" in sizes:
        out["f_prev"] = np.zeros(sizes["f_prev"]) if at_rest else rng.normal(size=sizes["f_prev"]) * 20
    if "prev_mode" in sizes:
        out["prev_mode"] = np.array([0.0 if at_rest else float(rng.integers(0, len(spec.modes)))])
    return out


def mode_solution(model, sig: dict, x, u, p) -> dict:
    """The loads and row forces a <mode>_crossing_post takes (inputs normal_load and
    contact_force): the mode's own at (x, u, p), from its closed form <mode>_outputs (which the
    structured solve equals, tests/test_structured.py)."""
    if "normal_load" not in dict(sig["inputs"]):
        return {}
    spec = load_spec(model.manifest)
    mode = next(m for m in spec.names if sig["casadi"] == f"{m}_crossing_post")
    ref = model.function(f"{mode}_outputs")(x=x, u=u, p=p)
    return {k: np.array(ref[k]).ravel() for k in ("normal_load", "contact_force")}


def _compare(libs, model_name, precision, rng, tol):
    """Every C function against its CasADi reference (the manifest's "reference" map:
    the saved CasADi function and output each C output reproduces) at N_POINTS random
    states, inputs and parameters.  A two-stage <name>_eval is called on the constants
    of its <name>_prepare for the same p, so the pair is checked as a whole.  The
    error of an output vector is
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
            if not sig["reference"]:
                continue  # a _prepare stage, checked through its _eval
            args = {"x": x, "u": u, "p": p, "eps": eps, "xdot": xdot,
                    "select": rng.integers(0, 2, size=3).astype(float), "slip_target": rng.normal(size=3),
                    **hybrid_inputs(model, sig, rng), **mode_solution(model, sig, x, u, p)}
            zsize = dict(sig["inputs"]).get("z")
            for file, _ in sig["reference"].values():
                f = model.function(file)
                if "z" in f.name_in():
                    zsize = f.size1_in(f.index_in("z"))
            if zsize:
                args["z"] = z[:zsize]
            if precision == "float":
                # The reference sees the same (float-rounded) inputs as the float build.
                args = {k: np.asarray(v, dtype=np.float32).astype(float) for k, v in args.items()}
            ref = reference(model, sig, args)
            got = c(cname, **args)
            for out, r in ref.items():
                g = got[out]
                r = r if g.ndim == 2 else r.ravel()
                errors.setdefault((cname, out), []).append(np.abs(g - r).max())
                sizes.setdefault((cname, out), []).append(np.abs(r).max())
    worst = {}
    for key in errors:
        e, s = np.array(errors[key]), np.array(sizes[key])
        worst[key] = float(np.max(e / np.maximum(np.maximum(s, np.median(s)), 1e-300)))
    # a crossing value is a difference (mu N - |F|, a slip speed) divided by a scale that is
    # small at some random points (mu N): in float it keeps the absolute error of its terms,
    # amplified by that division, so float crossings get 100 times the tolerance (1e-3; the
    # float stepper's tie threshold is 1e-4 of the same dimensionless value, at the scale 1)
    limit = {k: 100 * tol if k[1] == "crossing" and precision == "float" else tol for k in worst}
    bad = {k: v for k, v in worst.items() if not v <= limit[k]}
    assert not bad, f"{precision} C differs from CasADi beyond {tol}: {bad}"
    checked = {name for name, _ in errors}
    assert checked == {n for n, s in c.meta.items() if s["reference"]}, "a C function was not compared"
    assert min(len(v) for v in errors.values()) >= 1000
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
                "select": np.ones(3), "slip_target": np.zeros(3),
                **hybrid_inputs(wmrgen.Model("paper"), sig, np.random.default_rng(0), at_rest=True),
                **mode_solution(wmrgen.Model("paper"), sig, x, [1.0, -2.0], p)}
        out = c(cname, **{k: (args[k][:size] if k == "z" else args[k]) for k, size in sig["inputs"]
                   if not (k == "c" and "prepare" in sig)},
                **({"p": p} if "prepare" in sig else {}))
        for name, val in out.items():
            assert np.all(np.isfinite(val)), f"{cname}.{name} is not finite at zero slip"


# the Jacobian blocks in C: the smooth variant's only (a mode's Jacobians come from the
# structured kernel at run time, wmrgen/structured.py; they are not emitted per mode)
STAGED_MODES = ("slip_smooth",)


@pytest.mark.parametrize("model", MODELS)
def test_new_functions_are_emitted(model):
    """rhs_cf for every mode with sticking contacts; jac_p of the smooth variant (and rhs_cf) also in
    two stages; no per-mode Jacobian blocks."""
    meta = manifest(model)["c_functions"]
    for mode in ("noslip", "slip_r", "slip_l"):
        sig = meta[f"{mode}_rhs_cf"]
        assert [o[0] for o in sig["outputs"]] == ["xdot", "constraint_force"]
        assert sig["reference"] == {"xdot": [f"{mode}_rhs", "xdot"],
                                    "constraint_force": [f"{mode}_constraint_forces", "constraint_force"]}
        # one pass: hardly more work than the rhs alone (the multipliers are intermediates)
        assert sig["operations_double"] <= meta[f"{mode}_rhs"]["operations_double"] + 10
    assert "slip_rhs_cf" not in meta
    assert not [n for n in meta if "_jac_" in n and not n.startswith("slip_smooth_")]
    staged = [f"{m}_jac_p" for m in STAGED_MODES] + [f"{m}_rhs_cf" for m in ("noslip", "slip_r", "slip_l")]
    for name in staged:
        prep, ev, plain = meta[f"{name}_prepare"], meta[f"{name}_eval"], meta[name]
        nc = prep["n_constants"]
        assert prep["inputs"] == [["p", len(manifest(model)["parameters"])]] and prep["outputs"] == [["c", nc, 1]]
        assert ev["prepare"] == f"{name}_prepare" and ev["n_constants"] == nc
        assert "p" not in dict(ev["inputs"]) and dict(ev["inputs"])["c"] == nc
        assert ev["outputs"] == plain["outputs"] and ev["reference"] == plain["reference"]
        # the per-state stage does less, and the two stages together no more, than the plain function
        assert ev["operations_double"] < plain["operations_double"]
        assert ev["operations_double"] + prep["operations_double"] == plain["operations_double"]
        # one header declares both precisions (the float build's _f.h includes it)
        header = (GENERATED / model / "c" / f"wmrgen_{model}.h").read_text()
        assert f"#define {prep['nc_macro']} {nc} " in header
        for real, suffix in (("double", ""), ("float", "_f")):
            assert f"int wmrgen_{model}_{name}_prepare{suffix}(const {real} p[" in header
            assert f"{real} c[{prep['nc_macro']}]" in header
        assert f'#include "wmrgen_{model}.h"' in (GENERATED / model / "c" / f"wmrgen_{model}_f.h").read_text()


@pytest.mark.parametrize("model", MODELS)
def test_two_stages_equal_the_plain_function_exactly(model, tmp_path, rng):
    """eval(x, u, prepare(p)) performs the plain function's operations in its order: with
    contraction of multiply-adds off the results are bit-identical (double and float)."""
    wm = wmrgen.Model(model)
    for precision in ("double", "float"):
        c = CFunctions(shared_library(model, precision, tmp_path, flags=("-O2", "-ffp-contract=off")), model,
                       precision)
        staged = [n for n, s in c.meta.items() if s.get("stage") == "eval"]
        # slip_smooth_jac_p and the three stick modes' rhs_cf (the paper's structure)
        assert len(staged) >= 4
        for x, u, p, eps in random_points(wm, rng, 200):
            args = {"x": x, "u": u, "p": p, "eps": eps}
            for name in staged:
                plain = c(c.meta[name]["staged_from"], **args)
                two = c(name, **args)
                for out, v in plain.items():
                    assert np.array_equal(v, two[out]), (precision, name, out)


@pytest.mark.parametrize("model", sorted(p.name for p in GENERATED.iterdir() if (p / "manifest.json").is_file()))
def test_a_structured_core_carries_no_closed_form_dynamics(model):
    """The core's right-hand side (manifest structured.core_rhs, derive/catalogue.py): a structured
    core's C holds no mode's closed-form dynamics (the kernel and the runtime's solve instead; the
    closed forms stay CasADi functions), a closed-form core's holds them all; the hybrid core
    includes the runtime's solve only where it is structured; crossings and select in C either way."""
    man = manifest(model)
    core, cf = man["structured"]["core_rhs"], man["c_functions"]
    assert core in ("closed_form", "structured")
    dynamics = [f"{m}_{k}" for m in man["modes"] for k in ("rhs", "rhs_power", "implicit")]
    assert all(n in man["functions"] for n in dynamics)  # (the CasADi oracle, either way)
    present = [n for n in dynamics if n in cf]
    assert present == ([] if core == "structured" else dynamics), present
    assert all(f"{m}_crossing" in cf and f"{m}_crossing_post" in cf for m in man["modes"])
    assert "select" in cf and "kernel_eval" in cf
    hybrid = (GENERATED / model / "c" / f"{man['c_prefix']}_hybrid.c").read_text()
    assert ('#include "wm_structured.c"' in hybrid) == (core == "structured")
