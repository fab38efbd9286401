"""The generated C cross-compiles for a Cortex-M4F (single-precision FPU) with
strict warnings, and the float build needs no double-precision arithmetic.

Marked `arm`: skipped with the reason where arm-none-eabi-gcc is missing, and CI
(WMRGEN_REQUIRE_ALL=1) fails on any skip."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from .c_support import RUNTIME_C, manifest, source
from .conftest import C_HEAVY_MODELS, GENERATED

ARM_CC = "arm-none-eabi-gcc"
TARGET = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
FLAGS = ["-std=c99", *TARGET, "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
# Double-precision run-time helpers of the ARM EABI and double-precision libm.
# __aeabi_dadd, __aeabi_dcmplt, __aeabi_d2f, __aeabi_f2d, __aeabi_i2d, ...; GCC's generic __adddf3 etc.
# libgcc's double-precision soft-float helpers (newlib's float error helpers __math_*f are not)
DOUBLE_HELPER = re.compile(r"^__aeabi_(d\w+|\w+2d)$|^__(?!math_)\w*df\d?$|^__\w*(sfdf|dfsf|dfsi|sidf|dfdi|didf)\d?$")
DOUBLE_LIBM = {"sin", "cos", "tan", "sincos", "sqrt", "fabs", "fmax", "fmin", "pow", "exp", "log", "atan2",
               "atan", "asin", "acos", "floor", "ceil", "fmod", "hypot", "tanh", "sinh", "cosh", "copysign"}
MODELS = C_HEAVY_MODELS
# every (model, precision) cross-compiled; a structural model in float only (what a
# Cortex-M4F runs; its double object costs another minute of compiling and tests nothing new)
CROSS = [(m, p) for m in MODELS for p in ("double", "float") if p == "float" or m in ("paper", "unequal_wheels")]


pytestmark = pytest.mark.arm


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is not on PATH; install gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    return path


def run(cmd):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
    assert proc.stderr == "", proc.stderr  # -Werror aside, not even a note
    return proc.stdout


def symbols(obj, *nm_flags) -> set[str]:
    out = run([tool("arm-none-eabi-nm"), *nm_flags, obj])
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def size(obj) -> dict[str, int]:
    lines = run([tool("arm-none-eabi-size"), obj]).splitlines()
    head, values = lines[0].split(), lines[1].split()
    return dict(zip(head[:4], map(int, values[:4])))


def compile_object(model: str, precision: str, out_dir) -> object:
    obj = out_dir / f"{model}_{precision}.o"
    extra = ["-Wdouble-promotion", "-Wfloat-conversion"] if precision == "float" else []
    run([tool(ARM_CC), *FLAGS, *extra, "-I", GENERATED / model / "c", "-c", source(model, precision), "-o", obj])
    return obj


def c_symbols(model: str, precision: str) -> set[str]:
    man = manifest(model)
    suffix = "_f" if precision == "float" else ""
    return {f"{man['c_prefix']}_{name}{suffix}" for name in man["c_functions"]}


@pytest.mark.parametrize("model, precision", CROSS)
def test_cross_compiles_for_cortex_m4f(model, precision, tmp_path):
    obj = compile_object(model, precision, tmp_path)
    defined = symbols(obj, "--defined-only", "-g")
    assert defined == c_symbols(model, precision), defined ^ c_symbols(model, precision)
    s = size(obj)
    # No static state: everything is code and read-only constants.
    assert s["data"] == 0 and s["bss"] == 0, s
    print(f"\nCortex-M4F {model} {precision}: text {s['text']} B, data {s['data']} B, bss {s['bss']} B "
          f"({len(defined)} functions)")


@pytest.mark.parametrize("model", ["paper", "unequal_wheels"])
def test_float_object_uses_single_precision_only(model, tmp_path):
    obj = compile_object(model, "float", tmp_path)
    undefined = symbols(obj, "-u")
    helpers = {s for s in undefined if DOUBLE_HELPER.match(s)}
    assert not helpers, f"float build calls double-precision helpers: {sorted(helpers)}"
    libm = undefined & DOUBLE_LIBM
    assert not libm, f"float build calls double-precision libm: {sorted(libm)}"
    assert undefined <= {"sinf", "cosf", "sincosf", "sqrtf", "fabsf", "fmaxf", "fminf", "tanf", "atan2f",
                         "expf", "logf", "powf", "memset", "memcpy"}, undefined
    assert {"sinf", "cosf"} & undefined or "sincosf" in undefined, undefined
    # The check itself bites: the double build of the same model does need the helpers.
    double = symbols(compile_object(model, "double", tmp_path), "-u")
    assert {s for s in double if DOUBLE_HELPER.match(s)} and double & DOUBLE_LIBM, double


def test_float_build_links_without_double_arithmetic(tmp_path):
    """Linked with newlib's libm, a program calling every float function pulls in
    no double-precision code (sinf etc. are single-precision all the way down)."""
    model = "paper"
    man = manifest(model)
    calls, inputs, n_out = [], {}, 1
    for name, sig in man["c_functions"].items():
        for n, k in sig["inputs"]:
            inputs[n] = max(k, inputs.get(n, 0))
        n_out = max([n_out, *(rows * cols for _, rows, cols in sig["outputs"])])
        args = [f"in_{n}" for n, _ in sig["inputs"]] + ["out" for _ in sig["outputs"]]
        calls.append(f"    status |= {man['c_prefix']}_{name}_f({', '.join(args)});")
    main = "\n".join([
        f'#include "{man["c_prefix"]}_f.h"',
        "volatile float sink;",
        "int main(void)",
        "{",
        *(f"    static float in_{n}[{k}];" for n, k in inputs.items()),
        f"    static float out[{n_out}];",
        "    int status = 0;",
        *calls,
        "    sink = out[0];",
        "    return status;",
        "}", ""])
    (tmp_path / "main.c").write_text(main)
    elf = tmp_path / "firmware.elf"
    run([tool(ARM_CC), *FLAGS, "-ffunction-sections", "-fdata-sections", "-I", GENERATED / model / "c",
         tmp_path / "main.c", source(model, "float"), "--specs=nosys.specs", "-Wl,--gc-sections", "-lm", "-o", elf])
    linked = symbols(elf, "--defined-only")
    helpers = {s for s in linked if DOUBLE_HELPER.match(s)} | (linked & DOUBLE_LIBM)
    assert not helpers, f"the linked float program contains double-precision code: {sorted(helpers)}"
    assert c_symbols(model, "float") <= linked
    s = size(elf)
    print(f"\nCortex-M4F {model} float, linked with newlib: text {s['text']} B, data {s['data']} B, "
          f"bss {s['bss']} B")


# --- the hybrid core (wmrgen_<model>_hybrid{,_f}.c): the embedded stepper ----------------

CORE_API = ("config_default", "init", "step", "mode_name", "status_name", "crossing_label", "crossing_role",
            "state_size", "n_crossings")
RUN_API = ("config_adaptive", "run", "run_batch", "record_fields")  # the double build's adaptive run


def core_source(model: str, precision: str):
    suffix = "_f" if precision == "float" else ""
    return GENERATED / model / "c" / f"{manifest(model)['c_prefix']}_hybrid{suffix}.c"


def compile_core(model: str, precision: str, out_dir, extra=()) -> object:
    obj = out_dir / f"{model}_hybrid_{precision}.o"
    flags = ["-Wdouble-promotion", "-Wfloat-conversion"] if precision == "float" else []
    run([tool(ARM_CC), *FLAGS, *flags, *extra, "-I", GENERATED / model / "c", "-I", RUNTIME_C, "-c",
         core_source(model, precision), "-o", obj])
    return obj


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("model", MODELS)
def test_core_cross_compiles_for_cortex_m4f(model, precision, tmp_path):
    obj = compile_core(model, precision, tmp_path, ["-fstack-usage"])
    suffix = "_f" if precision == "float" else ""
    prefix = manifest(model)["c_prefix"]
    defined = symbols(obj, "--defined-only", "-g")
    api = CORE_API + (RUN_API if precision == "double" else ())
    assert defined == {f"{prefix}_{name}{suffix}" for name in api}, defined
    s = size(obj)
    assert s["data"] == 0 and s["bss"] == 0, s  # no static state
    undefined = symbols(obj, "-u")
    dyn = c_symbols(model, precision)
    assert {u for u in undefined if u.startswith(prefix)} <= dyn, undefined - dyn
    frames = {}
    for line in (tmp_path / f"{model}_hybrid_{precision}.su").read_text().splitlines():
        where, nbytes, _kind = line.rsplit("\t", 2)
        frames[where.rsplit(":", 1)[-1]] = int(nbytes)
    print(f"\nCortex-M4F {model} core {precision}: text {s['text']} B, data {s['data']} B, bss {s['bss']} B; "
          f"largest stack frame {max(frames.values())} B ({max(frames, key=frames.get)})")


@pytest.mark.parametrize("model", MODELS)
def test_float_core_uses_single_precision_only(model, tmp_path):
    undefined = symbols(compile_core(model, "float", tmp_path), "-u")
    helpers = {s for s in undefined if DOUBLE_HELPER.match(s)}
    assert not helpers, f"float core calls double-precision helpers: {sorted(helpers)}"
    assert not undefined & DOUBLE_LIBM, sorted(undefined & DOUBLE_LIBM)


def test_float_stepper_links_without_double_arithmetic(tmp_path):
    """A firmware that simulates Case III with the float stepper, linked with newlib:
    no double-precision code, and its size (core + the dynamics it needs)."""
    model = "paper"
    prefix = manifest(model)["c_prefix"]
    up = prefix.upper()
    main = "\n".join([
        f'#include "{prefix}_hybrid_f.h"',
        "volatile float sink;",
        "int main(void)",
        "{",
        f"    {prefix}_config_f cfg;",
        f"    {prefix}_state_f st;",
        f"    float x0[{up}_NX] = {{0}};",
        "    const float u[2] = {3.0F, 5.0F};",
        "    int k, status;",
        f"    {prefix}_config_default_f(&cfg);",
        f"    status = {prefix}_init_f(&cfg, &st, x0, u);",
        f"    for (k = 0; k < 1000 && (status & {up}_STATUS_MASK) <= {up}_SWITCHED; ++k) {{",
        f"        status = {prefix}_step_f(&cfg, &st, u, 1e-3F);",
        "    }",
        "    sink = st.x[0];",
        "    return status;",
        "}", ""])
    (tmp_path / "main.c").write_text(main)
    elf = tmp_path / "firmware.elf"
    run([tool(ARM_CC), *FLAGS, "-Wdouble-promotion", "-Wfloat-conversion", "-ffunction-sections", "-fdata-sections",
         "-I", GENERATED / model / "c", "-I", RUNTIME_C, tmp_path / "main.c", core_source(model, "float"),
         source(model, "float"),
         "--specs=nosys.specs", "-Wl,--gc-sections", "-lm", "-o", elf])
    linked = symbols(elf, "--defined-only")
    helpers = {s for s in linked if DOUBLE_HELPER.match(s)} | (linked & DOUBLE_LIBM)
    assert not helpers, f"the linked float stepper contains double-precision code: {sorted(helpers)}"
    assert f"{prefix}_step_f" in linked
    s = size(elf)
    print(f"\nCortex-M4F {model} float stepper firmware (core + dynamics, gc-sections, newlib): "
          f"text {s['text']} B, data {s['data']} B, bss {s['bss']} B")
