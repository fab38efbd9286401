"""The generated stepper on an emulated Cortex-M4F (issue 12): embedded/Makefile builds
the library, the example firmware (embedded/example/main.c) and a size program; QEMU's
mps2-an386 runs the firmware; its numbers are compared with the host's stepper and the
adaptive reference; size, stack, heap and double-precision code are checked.

Tolerances (the firmware computes in float; the bits it prints are exact):
  - against the host's **float** stepper (the same C and the same arithmetic; only newlib's
    sinf/cosf/expm1f/hypotf and GCC for ARM differ from glibc and GCC for x86 in the last
    bit): the same switches within 20 us (20 event_tol) and the pose every second within
    0.2 mm and 2e-5 rad.  Measured: identical switch times, 26 um and 2.3e-6 rad.
  - against the host's **double** stepper: the same mode sequence and crossing labels,
    switch times within one step (1 ms: the float state reaches a crossing's threshold a
    little earlier or later; measured 0.1 ms), the pose within 5 mm and 2e-4 rad (float
    has 24 bits: at 75 m from the origin one rounding is 3.8 um, and the position takes
    10,000 of them; measured 1.3 mm and 4.3e-5 rad after 74.6 m, the same as the host's
    float build: it is the precision, not the target).
  - against the **adaptive reference** (Simulator, DOP853 with event location): the same
    sequence, switch times within 2 ms and the pose within 5 mm and 2e-4 rad (the
    fixed-step stepper's own error in double is 0.5 ms and 0.8 mm on Case II).

Markers: arm (the toolchain), qemu (the emulator), compiler (the host stepper); the whole
file takes about 15 s.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys

import numpy as np
import pytest

from .conftest import ROOT

EMBEDDED = ROOT / "embedded"
CODE_LIMIT = 16 * 1024  # bytes of code: dynamics + stepper
STACK_LIMIT = 2 * 1024  # bytes: the worst path through _step

pytestmark = [pytest.mark.arm]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"embedded_{name}", EMBEDDED / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


fw = _load("firmware")
size_report = _load("size_report")


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.fail("arm-none-eabi-gcc is not on PATH; install gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    if shutil.which("make") is None:
        pytest.fail("make is not on PATH; install it (apt-get install make)")
    out = tmp_path_factory.mktemp("embedded") / "paper-float"
    fw.build(out, MODEL="paper", PRECISION="float")
    return out


@pytest.fixture(scope="module")
def report(build_dir):
    return size_report.report(build_dir, "wmrgen_paper", "_f")


_RUNS: dict = {}


def target(build_dir, bound: int | None = None) -> dict:
    """The firmware's report on QEMU (both cases), once per bound."""
    if bound not in _RUNS:
        if shutil.which("qemu-system-arm") is None:
            pytest.fail("qemu-system-arm is not on PATH; install qemu-system-arm")
        args = [] if bound is None else [f"bound={bound}"]
        _RUNS[bound] = fw.parse(fw.run_qemu(build_dir / "fw.elf", args, timeout=300))
    return _RUNS[bound]


_HOST: dict = {}


def host(name: str, precision: str, bound: int | None = None):
    key = (name, precision, bound)
    if key not in _HOST:
        _HOST[key] = fw.host_run(name, precision, bound)
    return _HOST[key]


def reference(name: str):
    key = (name, "reference")
    if key not in _HOST:
        _HOST[key] = fw.reference_run(name)
    return _HOST[key]


def poses(case) -> np.ndarray:
    return np.array([p[:4] for p in case.poses])


def seq(switches) -> list:
    return [tuple(s[1:]) for s in switches]


def switch_times(switches) -> np.ndarray:
    return np.array([s[0] for s in switches])


# ---- the build ---------------------------------------------------------------------------

def test_makefile_builds_library_firmware_and_size_program(build_dir):
    for f in ("libwmrgen_paper_f.a", "fw.elf", "size.elf", "fw.map", "size.map"):
        assert (build_dir / f).is_file(), f
    members = subprocess.run(["arm-none-eabi-ar", "t", str(build_dir / "libwmrgen_paper_f.a")], capture_output=True,
                             text=True, check=True).stdout.split()
    assert members == ["wmrgen_paper_f.o", "wmrgen_paper_hybrid_f.o"]
    make_log = fw.make(build_dir, "-n", "lib", "MODEL=paper").stdout  # nothing to do: up to date
    assert "arm-none-eabi-gcc" not in make_log


def test_makefile_double_library_for_another_cpu(tmp_path):
    """PRECISION=double and other CPU flags (a Cortex-M7 with a double-precision FPU)."""
    out = tmp_path / "m7"
    fw.make(out, "lib", MODEL="paper", PRECISION="double",
            CPU_FLAGS="-mcpu=cortex-m7 -mthumb -mfloat-abi=hard -mfpu=fpv5-d16")
    members = subprocess.run(["arm-none-eabi-ar", "t", str(out / "libwmrgen_paper.a")], capture_output=True,
                             text=True, check=True).stdout.split()
    assert members == ["wmrgen_paper.o", "wmrgen_paper_hybrid.o"]


# ---- size, stack, heap, double -------------------------------------------------------------

def test_dynamics_and_stepper_fit_in_16_kb(report):
    comps = report["sizes"]["components"]
    code = report["generated_code"]
    print(f"\ndynamics {comps['dynamics']['code']} B + stepper {comps['stepper']['code']} B = {code} B of code "
          f"(limit {CODE_LIMIT}); whole size program {report['sizes']['size']['text']} B text "
          f"(libm {comps.get('libm', {}).get('code', 0)} B, libc {comps.get('libc', {}).get('code', 0)} B)")
    assert code <= CODE_LIMIT, f"dynamics + stepper: {code} B of code, {code - CODE_LIMIT} B over 16 KB"
    # no static state in the generated code
    assert all(comps[c]["data"] == 0 and comps[c]["bss"] == 0 for c in ("dynamics", "stepper")), comps
    # the per-function table adds up to the components
    for c in ("dynamics", "stepper"):
        assert sum(e["bytes"] for e in report["sizes"]["per_function"] if e["component"] == c) == comps[c]["code"]
    names = {e["function"] for e in report["sizes"]["per_function"]}
    assert {"wmrgen_paper_step_f", "wmrgen_paper_init_f", "wmrgen_paper_noslip_rhs_f"} <= names
    assert "wmrgen_paper_noslip_implicit_f" not in names  # --gc-sections dropped what the stepper does not call


def test_stack_of_a_step_within_2_kb(report):
    st = report["stack"]
    print(f"\nworst stack path from {st['root']}: {st['bytes']} B: "
          + " > ".join(f"{e['function']} {e['frame']}" for e in st["path"]))
    assert not st["recursion"], st["recursion"]
    assert not st["dynamic_frames"], st["dynamic_frames"]  # every frame has a fixed size
    assert st["path"][0]["function"] == "wmrgen_paper_step_f" and st["path"][0]["source"] == "su"
    assert all(e["source"] != "unknown" for e in st["path"]), st["path"]
    assert st["bytes"] <= STACK_LIMIT, f"the step's worst stack path is {st['bytes']} B > {STACK_LIMIT} B"
    assert report["stack_init"]["bytes"] <= STACK_LIMIT


def test_no_heap_and_no_double_precision_code(build_dir, report):
    assert report["heap"] == [], report["heap"]
    assert report["double_code"] == [], report["double_code"]
    assert size_report.heap_symbols(build_dir, "fw.elf") == []
    assert size_report.double_code(build_dir, "fw.elf") == []  # the firmware's own formatting neither


def test_double_check_bites(tmp_path):
    """The same check finds the soft-double helpers of the double build on an FPv4-SP."""
    out = tmp_path / "double"
    fw.make(out, str(out / "size.elf"), MODEL="paper", PRECISION="double")
    found = size_report.double_code(out, "size.elf")
    assert any(s.startswith("__aeabi_d") for s in found), found


# ---- on the emulator -----------------------------------------------------------------------

@pytest.mark.qemu
def test_firmware_runs_both_cases_on_the_emulator(build_dir):
    r = target(build_dir)
    assert r["done"] == {"rc": "0"}
    # the counter's unit: 40 instructions per SysTick tick under -icount shift=0 (25 MHz)
    assert fw.insns_per_tick(r["calib"]) == pytest.approx(40.0, rel=0.01), r["calib"]
    assert set(r["cases"]) == {"case_III", "case_II"}
    for name, c in r["cases"].items():
        assert c.end["status"] == "OK" and c.end["steps"] == "10000", (name, c.end)
        assert [round(p[0], 3) for p in c.poses] == [float(k) for k in range(11)]
        assert c.cost["worst"] >= c.cost["p99"] >= c.cost["median"] > 0
    k = fw.insns_per_tick(r["calib"])
    for name, c in r["cases"].items():
        print(f"\n{name}: instructions per step median {c.cost['median'] * k:.0f}, worst {c.cost['worst'] * k:.0f} "
              f"(step {c.cost['worst_k']}), sub-steps at most {c.end['work_max']}; stack used {c.stack['used']} B")
    assert r["cases"]["case_III"].switches == []  # Case III rolls throughout
    assert seq(r["cases"]["case_II"].switches)[:2] == [("noslip", "slip", "margin_lon_r"),
                                                       ("slip", "noslip", "speed_r")]


@pytest.mark.qemu
@pytest.mark.compiler
@pytest.mark.parametrize("name", ["case_III", "case_II"])
def test_target_float_matches_host_float_stepper(build_dir, name):
    c, h = target(build_dir)["cases"][name], host(name, "float")
    assert seq(c.switches) == seq(h.switches)
    if c.switches:
        assert np.max(np.abs(switch_times(c.switches) - switch_times(h.switches))) <= 2e-5
    assert [p[4] for p in c.poses] == [p[4] for p in h.poses]
    d = np.abs(poses(c) - poses(h))
    assert np.max(d[:, 1:3]) <= 2e-4 and np.max(d[:, 3]) <= 2e-5, d.max(axis=0)


@pytest.mark.qemu
@pytest.mark.compiler
@pytest.mark.parametrize("name", ["case_III", "case_II"])
def test_target_float_matches_host_double_stepper(build_dir, name):
    c, h = target(build_dir)["cases"][name], host(name, "double")
    assert seq(c.switches) == seq(h.switches), (c.switches, h.switches)
    if c.switches:
        assert np.max(np.abs(switch_times(c.switches) - switch_times(h.switches))) <= 1e-3
    assert [p[4] for p in c.poses] == [p[4] for p in h.poses]
    d = np.abs(poses(c) - poses(h))
    assert np.max(np.abs(d[:, 0])) < 1e-6  # the same clock (float t with compensated summation)
    assert np.max(d[:, 1:3]) <= 5e-3 and np.max(d[:, 3]) <= 2e-4, d.max(axis=0)
    print(f"\n{name}: target float - host double: pose {d[:, 1:3].max():.2e} m, {d[:, 3].max():.2e} rad"
          + (f", switch times {np.max(np.abs(switch_times(c.switches) - switch_times(h.switches))):.2e} s"
             if c.switches else ""))


@pytest.mark.qemu
@pytest.mark.compiler
@pytest.mark.parametrize("name", ["case_III", "case_II"])
def test_target_float_matches_adaptive_reference(build_dir, name):
    c, ref = target(build_dir)["cases"][name], reference(name)
    assert seq(c.switches) == [(s.from_mode, s.to_mode, s.reason) for s in ref.switches]
    if c.switches:
        assert np.max(np.abs(switch_times(c.switches) - np.array([s.time for s in ref.switches]))) <= 2e-3
    p = poses(c)
    r = np.array([fw.pose_at(ref, t) for t in np.round(p[:, 0], 3)])
    d = np.abs(p[:, 1:] - r)
    assert np.max(d[:, :2]) <= 5e-3 and np.max(d[:, 2]) <= 2e-4, d.max(axis=0)


@pytest.mark.qemu
@pytest.mark.compiler
def test_a_smaller_work_bound_on_the_target(build_dir):
    """bound=8: Case II's switch steps hit the bound (APPROXIMATE), the results stay those
    of the host's float stepper with the same bound, and within the tolerances of the
    reference."""
    c = target(build_dir, 8)["cases"]["case_II"]
    h = host("case_II", "float", 8)
    assert c.header["bound"] == "8"
    assert int(c.end["approx"]) == h.end["approx"] > 0
    assert int(c.end["work_max"]) == h.end["work_max"]
    assert seq(c.switches) == seq(h.switches)
    assert np.max(np.abs(switch_times(c.switches) - switch_times(h.switches))) <= 2e-5
    ref = reference("case_II")
    assert np.max(np.abs(switch_times(c.switches) - np.array([s.time for s in ref.switches]))) <= 2e-3
    full = target(build_dir)["cases"]["case_II"]
    assert c.cost["worst"] < full.cost["worst"]  # the bound caps the work of the worst step


@pytest.mark.qemu
def test_work_per_step_stays_within_the_bound(build_dir):
    """The header's promise (wmrgen_paper_hybrid_f.h): one step does at most
    cfg.max_substeps RK4 sub-steps.  Every step that needed more than one sub-step is
    reported by the firmware ("work" lines)."""
    for bound in (8, None):
        limit = 64 if bound is None else bound
        for name, c in target(build_dir, bound)["cases"].items():
            worst = max([w["substeps"] for w in c.work] or [1])
            assert int(c.end["work_max"]) == worst
            assert worst <= limit, (f"{name}, max_substeps = {limit}: a step did {worst} RK4 sub-steps "
                                    f"({[w for w in c.work if w['substeps'] > limit]})")
