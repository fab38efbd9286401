"""The generated C under AddressSanitizer and UndefinedBehaviorSanitizer.

For every model in generated/ and both precisions, a driver generated from the
manifest's c_functions calls every C function at a few hundred random points and
at zero slip (at rest, and rolling), with each argument in a heap block of exactly
its declared size (so any out-of-bounds read or write is caught) and each output
pre-filled with NaN (so an output left unwritten is caught as non-finite)."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest

import wmrgen

from .c_support import HOST_CC, RUNTIME_C, STRICT, manifest, source
from .conftest import C_HEAVY_MODELS, GENERATED, SANITIZED_MODELS

pytestmark = [pytest.mark.compiler, pytest.mark.slow]

SANITIZE = ["-fsanitize=address,undefined", "-fsanitize=float-divide-by-zero", "-fno-sanitize-recover=all",
            "-g", "-O1", "-fno-omit-frame-pointer"]
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:detect_stack_use_after_return=1",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
N_RANDOM = 300
N_AT_REST = 10
N_ROLLING = 10
PRECISIONS = ["double", "float"]


@pytest.fixture(scope="module")
def sanitizers(tmp_path_factory):
    """Skip (only) when the host compiler cannot build and run a sanitized program."""
    if HOST_CC is None:
        pytest.skip("no host C compiler (gcc/cc) on PATH")
    d = tmp_path_factory.mktemp("sanitizer_probe")
    (d / "probe.c").write_text("#include <stdlib.h>\nint main(void) { double *a = malloc(2 * sizeof *a);\n"
                               "a[0] = 1.0; a[1] = a[0] / 2.0; free(a); return 0; }\n")
    build = subprocess.run([HOST_CC, *SANITIZE, str(d / "probe.c"), "-o", str(d / "probe")],
                           capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"{HOST_CC} lacks AddressSanitizer/UBSan support: {build.stderr.strip()[:300]}")
    runp = subprocess.run([str(d / "probe")], capture_output=True, text=True, env={**os.environ, **SAN_ENV})
    if runp.returncode != 0:
        pytest.skip(f"sanitized programs cannot run here: {runp.stderr.strip()[:300]}")
    return True


def c_input_sizes(model_name: str) -> dict[str, int]:
    """Every input name of the manifest's C functions and its largest size (not the
    constants c of a two-stage _eval: the driver computes them with its _prepare)."""
    sizes: dict[str, int] = {}
    for sig in manifest(model_name)["c_functions"].values():
        for name, size in sig["inputs"]:
            if name == "c" and "prepare" in sig:
                continue
            sizes[name] = max(size, sizes.get(name, 0))
    return sizes


def sample_points(model: wmrgen.Model, rng) -> dict[str, np.ndarray]:
    """Random (x, u, p, ...) for every C input, the states also at zero slip: at rest, and rolling.

    x, u, p: states, torques, valid parameters; eps: a smoothing speed > 0; select: 0/1
    row flags; any other input (xdot, z, slip targets, ...): any real numbers."""
    base = model.parameters()
    P = []
    while len(P) < N_RANDOM + N_AT_REST + N_ROLLING:
        p = base * (1 + 0.3 * rng.uniform(-1, 1, size=base.size))
        for k, name in enumerate(model.parameter_names):
            if name.startswith("mu"):
                p[k] = rng.uniform(0.05, 1.0)
        try:
            P.append(model.check_parameters(p))
        except wmrgen.InputError:
            continue
    P = np.array(P)
    n = len(P)
    X = rng.normal(size=(n, 13)) * 2
    rest = slice(N_RANDOM, N_RANDOM + N_AT_REST)
    X[rest, 8:] = 0.0  # all velocities zero: zero slip
    X[N_RANDOM] = 0.0  # and the all-zero state
    for k in range(N_RANDOM + N_AT_REST, n):  # rolling without slip: velocities in the kernel of A(q)
        _, A = model.kinematics(X[k], P[k])
        X[k, 8:] -= np.linalg.pinv(A) @ (A @ X[k, 8:])
    for k in range(N_RANDOM, n):
        assert np.abs(model.slip_velocities(X[k], P[k])).max() < 1e-12
    U = rng.normal(size=(n, 2)) * 4
    U[N_RANDOM] = 0.0
    points = {"x": X, "u": U, "p": P}
    for name, size in c_input_sizes(model.name).items():
        if name in points:
            assert points[name].shape[1] == size, (name, size)
        elif name == "eps":
            points[name] = rng.uniform(1e-3, 0.1, size=(n, size))
        elif name == "select":
            points[name] = rng.integers(0, 2, size=(n, size)).astype(float)
        else:
            points[name] = rng.normal(size=(n, size)) * 10
    return points


def _literal(v: float, precision: str) -> str:
    return f"{float(np.float32(v)):.9e}F" if precision == "float" else f"{v:.17e}"


def driver_source(model_name: str, precision: str, points: dict[str, np.ndarray]) -> tuple[str, int]:
    """A C99 driver calling every C function of the manifest at every point; returns (source, calls)."""
    man = manifest(model_name)
    suffix = "_f" if precision == "float" else ""
    real = "float" if precision == "float" else "double"
    n = len(points["x"])
    lines = [f'#include "{man["c_prefix"]}{suffix}.h"', "#include <math.h>", "#include <stdio.h>",
             "#include <stdlib.h>", "#include <string.h>", "", f"typedef {real} real;", f"#define NPTS {n}", ""]
    for name, data in points.items():
        rows = ",\n".join("    {" + ", ".join(_literal(v, precision) for v in row) + "}" for row in data)
        lines.append(f"static const real pt_{name}[NPTS][{data.shape[1]}] = {{\n{rows}\n}};")
    lines += ["",
              "static long calls = 0, failures = 0;",
              "",
              "static real *arg_in(const real *src, int n)",
              "{",
              "    real *a = malloc((size_t)n * sizeof *a);",
              "    if (a == NULL) { exit(3); }",
              "    memcpy(a, src, (size_t)n * sizeof *a);",
              "    return a;",
              "}",
              "",
              "static real *arg_out(int n)",
              "{",
              "    int i;",
              "    real *a = malloc((size_t)n * sizeof *a);",
              "    if (a == NULL) { exit(3); }",
              "    for (i = 0; i < n; ++i) { a[i] = (real)NAN; }",
              "    return a;",
              "}",
              "",
              "static void check(const char *fn, const char *out, const real *a, int n, int point)",
              "{",
              "    int i;",
              "    for (i = 0; i < n; ++i) {",
              "        if (!isfinite(a[i])) {",
              '            printf("NONFINITE %s.%s[%d] at point %d\\n", fn, out, i, point);',
              "            ++failures;",
              "            return;",
              "        }",
              "    }",
              "}",
              "",
              "int main(void)",
              "{",
              "    int k;",
              "    for (k = 0; k < NPTS; ++k) {"]
    funcs = man["c_functions"]
    for cname, sig in funcs.items():
        symbol = f"{man['c_prefix']}_{cname}{suffix}"
        lines.append(f"        {{ /* {cname} */")
        decl = []
        for arg, size in sig["inputs"]:
            if arg == "c" and "prepare" in sig:
                # the constants of a two-stage _eval: from its _prepare at this point's p,
                # in a block of exactly their size
                prep = funcs[sig["prepare"]]
                (parg, psize), = prep["inputs"]
                decl += [f"            real *in_c = arg_out({size});",
                         f"            {{ real *pp = arg_in(pt_{parg}[k], {psize});",
                         f"              if ({man['c_prefix']}_{sig['prepare']}{suffix}(pp, in_c) != 0) "
                         "{ ++failures; }",
                         "              free(pp); }",
                         f'            check("{sig["prepare"]}", "c", in_c, {size}, k);']
                continue
            assert size <= points[arg].shape[1], (cname, arg, size)
            decl.append(f"            real *in_{arg} = arg_in(pt_{arg}[k], {size});")
        for out, rows, cols in sig["outputs"]:
            decl.append(f"            real *out_{out} = arg_out({rows * cols});")
        lines += decl
        args = [f"in_{a}" for a, _ in sig["inputs"]] + [f"out_{o}" for o, _, _ in sig["outputs"]]
        lines.append(f"            int status = {symbol}({', '.join(args)});")
        lines.append(f'            if (status != 0) {{ printf("STATUS {cname} %d at point %d\\n", status, k); '
                     f"++failures; }}")
        for out, rows, cols in sig["outputs"]:
            lines.append(f'            check("{cname}", "{out}", out_{out}, {rows * cols}, k);')
        for a, _ in sig["inputs"]:
            lines.append(f"            free(in_{a});")
        for o, _, _ in sig["outputs"]:
            lines.append(f"            free(out_{o});")
        lines.append("            ++calls;")
        lines.append("        }")
    lines += ["    }",
              '    printf("calls %ld failures %ld\\n", calls, failures);',
              "    return failures != 0;",
              "}", ""]
    return "\n".join(lines), n * len(funcs)


@pytest.fixture(scope="module")
def objects(sanitizers, tmp_path_factory):
    """The generated sources compiled with sanitizers, once per (model, precision)."""
    out = tmp_path_factory.mktemp("sanitized_objects")
    cache = {}

    def get(model_name, precision):
        if (model_name, precision) not in cache:
            obj = out / f"{model_name}_{precision}.o"
            build = subprocess.run([HOST_CC, *STRICT, *SANITIZE, "-c", str(source(model_name, precision)),
                                    "-o", str(obj)], capture_output=True, text=True)
            assert build.returncode == 0 and build.stderr == "", build.stderr[-3000:]
            cache[(model_name, precision)] = obj
        return cache[(model_name, precision)]
    return get


def build_and_run(model_name, precision, text, obj, tmp_path):
    driver = tmp_path / "sanitize_driver.c"
    driver.write_text(text)
    exe = tmp_path / "driver"
    build = subprocess.run([HOST_CC, *STRICT, *SANITIZE, "-I", str(GENERATED / model_name / "c"), str(driver),
                            str(obj), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert build.returncode == 0 and build.stderr == "", build.stderr[-3000:]
    return subprocess.run([str(exe)], capture_output=True, text=True, timeout=600, env={**os.environ, **SAN_ENV})


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model_name", SANITIZED_MODELS)
def test_c_is_clean_under_sanitizers(objects, model_name, precision, tmp_path):
    model = wmrgen.Model(model_name)
    points = sample_points(model, np.random.default_rng(99))
    text, expected_calls = driver_source(model_name, precision, points)
    proc = build_and_run(model_name, precision, text, objects(model_name, precision), tmp_path)
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-3000:])
    assert proc.stderr == "", proc.stderr[-3000:]
    assert proc.stdout.splitlines()[-1] == f"calls {expected_calls} failures 0", proc.stdout[-3000:]
    print(f"{model_name} {precision}: {expected_calls} sanitized calls "
          f"({len(manifest(model_name)['c_functions'])} functions x {len(points['x'])} points), clean")


def test_harness_catches_a_too_small_output(objects, tmp_path):
    """The harness is able to fail: with one output block one element short, the
    generated function's last store is reported as a heap-buffer-overflow."""
    model = wmrgen.Model("paper")
    points = {k: v[:2] for k, v in sample_points(model, np.random.default_rng(1)).items()}
    text, _ = driver_source("paper", "double", points)
    first = "real *out_xdot = arg_out(13);"
    assert first in text
    text = text.replace(first, "real *out_xdot = arg_out(12);", 1)
    proc = build_and_run("paper", "double", text, objects("paper", "double"), tmp_path)
    assert proc.returncode != 0 and "heap-buffer-overflow" in proc.stderr, proc.stderr[-2000:]


def test_harness_catches_a_nonfinite_output(objects, tmp_path):
    """... and an output left unwritten (still NaN) or non-finite is reported."""
    model = wmrgen.Model("paper")
    points = {k: v[:2] for k, v in sample_points(model, np.random.default_rng(1)).items()}
    text, calls = driver_source("paper", "double", points)
    text = text.replace("            ++calls;", "            { real *o = arg_out(1); check(\"probe\", \"o\", o, 1, k); "
                        "free(o); }\n            ++calls;", 1)
    proc = build_and_run("paper", "double", text, objects("paper", "double"), tmp_path)
    assert proc.returncode == 1 and "NONFINITE probe.o[0] at point 0" in proc.stdout, proc.stdout[-2000:]
    assert proc.stdout.splitlines()[-1] == f"calls {calls} failures 2"


# --- the hybrid core: the fixed-step stepper (the example) and the adaptive run -----------

RUN_DRIVER = r"""#include <stdio.h>
#include <stdlib.h>
#include "@P@_hybrid.h"
/* Case II at mu 0.1 (stick-slip cycles) with @P@_run, the record in heap blocks of exactly
 * their capacity; then the same as a batch of two. */
int main(void)
{
    @P@_config cfg;
    @P@_state st;
    @P@_law law;
    @P@_run_options o = {1e-8, 1e-12, 0.01, 10000000L};
    @P@_record rec;
    @P@_summary sum, sums[2];
    @P@_config cfgs[2];
    @P@_law laws[2];
    double x0[@PU@_NX] = {0}, x0s[2 * @PU@_NX] = {0}, u0[@PU@_NU] = {0}, kt[1] = {0.0}, kv[1] = {0.0};
    const long cap = 1100, swcap = 50;
    int i, rc;
    @P@_config_adaptive(&cfg);
    cfg.p[@PU@_P_MU] = 0.1;
    for (i = 0; i < @PU@_NU; ++i) {
        law.n_knots[i] = 1; law.knot_t[i] = kt; law.knot_v[i] = kv;
        law.amp[i] = 4.0; law.omega[i] = 1.0; law.phase[i] = 0.0;
    }
    rec.capacity = cap; rec.sw_capacity = swcap;
    rec.t = malloc(cap * sizeof(double)); rec.x = malloc(cap * @PU@_NX * sizeof(double));
    rec.work = malloc(cap * 2 * sizeof(double)); rec.mode = malloc(cap * sizeof(int));
    rec.sw_t = malloc(swcap * sizeof(double)); rec.sw_energy = malloc(swcap * sizeof(double));
    rec.sw_from = malloc(swcap * sizeof(int)); rec.sw_to = malloc(swcap * sizeof(int));
    rec.sw_crossing = malloc(swcap * sizeof(int));
    if (@P@_init(&cfg, &st, x0, u0) != @PU@_OK) return 3;
    rc = @P@_run(&cfg, &st, &law, 10.0, &o, &rec, &sum);
    printf("run %d samples %ld switches %ld x %.6f\n", rc, rec.n, rec.n_switches, sum.x[0]);
    cfgs[0] = cfg; cfgs[1] = cfg; cfgs[1].p[@PU@_P_MU] = 0.2;
    laws[0] = law; laws[1] = law;
    rc = @P@_run_batch(2, cfgs, x0s, laws, 10.0, &o, sums);
    printf("batch %d switches %ld %ld\n", rc, sums[0].n_switches, sums[1].n_switches);
    free(rec.t); free(rec.x); free(rec.work); free(rec.mode); free(rec.sw_t); free(rec.sw_energy);
    free(rec.sw_from); free(rec.sw_to); free(rec.sw_crossing);
    return sums[0].n_switches == sum.n_switches ? 0 : 4;
}
"""


@pytest.mark.parametrize("model_name", C_HEAVY_MODELS)
def test_hybrid_core_is_clean_under_sanitizers(objects, model_name, tmp_path):
    """The core (and the example and batch drivers) instrumented; the dynamics object is the
    sanitized one for SANITIZED_MODELS and a plain -O1 build for the others (their emitted
    code is of the same kinds; instrumenting a 2 MB file costs minutes)."""
    m = manifest(model_name)
    prefix = m["c_prefix"]
    c_dir = GENERATED / model_name / "c"

    def dynamics(precision):
        if model_name in SANITIZED_MODELS:
            return objects(model_name, precision)
        obj = tmp_path / f"dynamics_{precision}.o"
        if not obj.exists():
            build = subprocess.run([HOST_CC, *STRICT, "-O1", "-c", str(source(model_name, precision)), "-o", str(obj)],
                                   capture_output=True, text=True)
            assert build.returncode == 0 and build.stderr == "", build.stderr[-3000:]
        return obj

    runs = []
    for precision, define in (("double", []), ("float", ["-DWMRGEN_EXAMPLE_FLOAT"])):
        sfx = "_f" if precision == "float" else ""
        exe = tmp_path / f"example{sfx}"
        srcs = [c_dir / f"example_{model_name}.c", c_dir / f"{prefix}_hybrid{sfx}.c", dynamics(precision)]
        build = subprocess.run([HOST_CC, *STRICT, *SANITIZE, *define, "-I", str(c_dir), "-I", str(RUNTIME_C),
                                *map(str, srcs), "-o", str(exe), "-lm"], capture_output=True, text=True)
        assert build.returncode == 0 and build.stderr == "", build.stderr[-3000:]
        runs.append(subprocess.run([str(exe)], capture_output=True, text=True, timeout=600,
                                   env={**os.environ, **SAN_ENV}))
    if "mu" in [q["symbol"] for q in m["parameters"]]:
        driver = tmp_path / "run_driver.c"
        driver.write_text(RUN_DRIVER.replace("@P@", prefix).replace("@PU@", prefix.upper()))
        exe = tmp_path / "run_driver"
        build = subprocess.run([HOST_CC, *STRICT, *SANITIZE, "-I", str(c_dir), "-I", str(RUNTIME_C), str(driver),
                                str(c_dir / f"{prefix}_hybrid.c"), str(dynamics("double")), "-o", str(exe),
                                "-lm"], capture_output=True, text=True)
        assert build.returncode == 0 and build.stderr == "", build.stderr[-3000:]
        runs.append(subprocess.run([str(exe)], capture_output=True, text=True, timeout=600,
                                   env={**os.environ, **SAN_ENV}))
        assert "switches 6" in runs[-1].stdout or model_name != "paper", runs[-1].stdout
    for proc in runs:
        assert proc.returncode == 0 and proc.stderr == "", (proc.stdout[-2000:], proc.stderr[-3000:])
