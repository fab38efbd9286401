"""The generated C simulation step (generated/<model>/c/wmrgen_<model>_step{,_f}.{c,h}):
strict C99 in double and float, clean under sanitizers, and the same trajectories,
mode sequences and switching times as the Python hybrid simulator
(wmrgen.hybrid.Simulator with its default Options) for the paper's cases and for runs
that slip.

The C stepper is driven by a small test program (DRIVER below) that reads a scenario on
stdin (a torque law T_i = c_i + a_i sin(omega t), x0, p, the step h and the output times),
steps with h (shortened to land on each output time) and prints the state at the output
times and every switch.  The output times are the Python run's samples."""

from __future__ import annotations

import math
import os
import subprocess
import warnings

import numpy as np
import pytest

import wmrgen
from wmrgen.hybrid import Simulator
from wmrgen.torques import Constant, Sinusoid
from .c_support import HOST_CC, STRICT, manifest, run
from .conftest import GENERATED

pytestmark = [pytest.mark.compiler, pytest.mark.slow]

FLOAT_FLAGS = ["-Wdouble-promotion", "-Wfloat-conversion"]
SANITIZE = ["-fsanitize=address,undefined", "-fsanitize=float-divide-by-zero", "-fno-sanitize-recover=all",
            "-g", "-O1", "-fno-omit-frame-pointer"]
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:detect_stack_use_after_return=1",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
H = 1e-3
DOUBLE_LIBM = {"sin", "cos", "tan", "sincos", "sqrt", "fabs", "fmax", "fmin", "pow", "exp", "log", "atan2",
               "hypot", "floor", "ceil", "copysign"}

DRIVER = r"""/* Test driver for @P@_step (tests/test_c_stepper.py). */
#include <math.h>
#include <stdio.h>
#ifdef DRIVER_FLOAT
#include "@P@_step_f.h"
typedef float real;
#define CAT(a, b) a##b
#define API(name) CAT(name, _f)
#define RD "%f"
#define SIN sinf
#else
#include "@P@_step.h"
typedef double real;
#define API(name) name
#define RD "%lf"
#define SIN sin
#endif
#define NX @PU@_NX
#define NP @PU@_NP

typedef struct { real a[2], omega, c[2]; } law_t;

static void law(real t, const real x[NX], void *context, real u[2])
{
    const law_t *L = (const law_t *)context;
    (void)x;
    u[0] = L->c[0] + L->a[0] * SIN(L->omega * t);
    u[1] = L->c[1] + L->a[1] * SIN(L->omega * t);
}

int main(void)
{
    API(@P@_sim) sim;
    law_t L;
    real x0[NX], p[NP], h;
    int k, n_out, status, np, constant, max_switches;
    double t_prev = 0.0;
    if (scanf(RD RD RD RD RD, &L.a[0], &L.a[1], &L.omega, &L.c[0], &L.c[1]) != 5) return 10;
    for (k = 0; k < NX; ++k) if (scanf(RD, &x0[k]) != 1) return 11;
    if (scanf("%d", &np) != 1 || np != NP) return 12;
    for (k = 0; k < NP; ++k) if (scanf(RD, &p[k]) != 1) return 13;
    if (scanf(RD "%d%d", &h, &max_switches, &n_out) != 3) return 14;
    /* constant torques: the u API (held over each step), else the torque-law API */
    constant = L.a[0] == 0 && L.a[1] == 0;
    status = constant ? API(@P@_sim_init)(&sim, x0, L.c, p) : API(@P@_sim_init_law)(&sim, x0, law, &L, p);
    printf("I %d %s\n", status, API(@P@_mode_name)((int)sim.mode));
    if (status != @PU@_SIM_OK) return 0;
    if (max_switches >= 0) sim.max_switches_per_step = max_switches;
    if (!(h > 0)) { /* one call with the bad step */
        status = constant ? API(@P@_sim_step)(&sim, L.c, p, h) : API(@P@_sim_step_law)(&sim, law, &L, p, h);
        printf("E %s %.17g\n", API(@P@_status_name)(status), (double)sim.t);
        return 0;
    }
    for (k = 0; k < n_out; ++k) {
        double t_next;
        long n, j;
        if (scanf("%lf", &t_next) != 1) return 15;
        n = (long)ceil((t_next - t_prev) / (double)h - 1e-6);
        for (j = 0; j < n; ++j) {
            const real hk = (real)((t_next - t_prev) / (double)n);
            int q;
            status = constant ? API(@P@_sim_step)(&sim, L.c, p, hk) : API(@P@_sim_step_law)(&sim, law, &L, p, hk);
            for (q = 0; q < sim.step_switches && q < @PU@_SIM_SWITCH_LOG; ++q) {
                printf("S %.17g %s %s %s\n", (double)sim.switch_log[q].t,
                       API(@P@_mode_name)((int)sim.switch_log[q].from), API(@P@_mode_name)((int)sim.switch_log[q].to),
                       API(@P@_guard_label)((int)sim.switch_log[q].from, sim.switch_log[q].guard));
            }
            if (status != @PU@_SIM_OK && status != @PU@_SIM_SWITCHED) {
                printf("E %s %.17g %s %s\n", API(@P@_status_name)(status), (double)sim.t,
                       API(@P@_mode_name)((int)sim.mode), API(@P@_guard_label)((int)sim.mode, sim.tip_guard));
                return 0;
            }
        }
        t_prev = t_next;
        printf("X %.17g %s", (double)sim.t, API(@P@_mode_name)((int)sim.mode));
        for (j = 0; j < NX; ++j) printf(" %.17g", (double)sim.x[j]);
        printf("\n");
    }
    printf("E OK %.17g %ld %ld %ld %ld\n", (double)sim.t, sim.steps, sim.switches, sim.rhs_evaluations, sim.substeps);
    return 0;
}
"""


def c_dir(model):
    return GENERATED / model / "c"


def prefix(model):
    return manifest(model)["c_prefix"]


def step_sources(model, precision):
    sfx = "_f" if precision == "float" else ""
    return [c_dir(model) / f"{prefix(model)}_step{sfx}.c", c_dir(model) / f"{prefix(model)}{sfx}.c"]


@pytest.fixture(scope="module")
def cc():
    if HOST_CC is None:
        pytest.skip("no host C compiler (gcc/cc) on PATH")
    return HOST_CC


@pytest.fixture(scope="module")
def drivers(cc, tmp_path_factory):
    """The test driver, built against the stepper and the dynamics (strict flags), per
    (model, precision, kind) with kind "O2" or "sanitized"; built on first use."""
    out = tmp_path_factory.mktemp("stepper")
    built = {}

    def get(model, precision, kind="O2"):
        key = (model, precision, kind)
        if key not in built:
            src = out / f"driver_{model}.c"
            src.write_text(DRIVER.replace("@PU@", prefix(model).upper()).replace("@P@", prefix(model)))
            exe = out / f"driver_{model}_{precision}_{kind}"
            flags = STRICT + (FLOAT_FLAGS + ["-DDRIVER_FLOAT"] if precision == "float" else [])
            flags += SANITIZE if kind == "sanitized" else ["-O2"]
            proc = run([cc, *flags, "-I", str(c_dir(model)), str(src), *map(str, step_sources(model, precision)),
                        "-o", str(exe), "-lm"])
            assert proc.stderr == "", proc.stderr
            built[key] = exe
        return built[key]
    return get


# --- running a scenario in C and in Python ------------------------------------------------

class Scenario:
    def __init__(self, name, torques, t_end=10.0, x0=None, model="paper", **params):
        self.name, self.torques, self.t_end, self.model, self.params = name, torques, t_end, model, params
        self.x0 = np.zeros(13) if x0 is None else np.asarray(x0, float)

    def law(self):
        """(a_r, a_l, omega, c_r, c_l) of T_i = c_i + a_i sin(omega t)."""
        if isinstance(self.torques, Constant):
            return (0.0, 0.0, 0.0, self.torques.T_r, self.torques.T_l)
        s = self.torques
        a, ph, o = s._pair(s.amplitude), s._pair(s.phase), s._pair(s.offset)
        assert ph == (0.0, 0.0)
        return (*a, s.omega, *o)

    def __repr__(self):
        return self.name


SCENARIOS = [
    Scenario("case_I", Sinusoid(4.0, 1.0), mu=0.7),  # the paper's Case I: no slip throughout
    Scenario("case_III", Constant(3.0, 5.0), mu=0.7),  # the paper's Case III: no slip throughout
    # Case I torques on a slippery floor: noslip -> slip at the friction limit, slip -> noslip
    # when the slip vanishes, six times
    Scenario("case_I_mu_0.1", Sinusoid(4.0, 1.0), mu=0.1),
    # wheels spinning on the spot: slip from the start, then both wheels stick
    Scenario("spinning_wheels", Constant(0.0, 0.0), x0=np.r_[np.zeros(11), 20.0, 20.0], mu=0.7),
    # unequal sinusoids: the right wheel slides first (slip_r), then both, and back
    Scenario("8_6_sin_t_mu_0.3", Sinusoid((8.0, 6.0), 1.0), mu=0.3),
    # thirteen switches: noslip, slip_r, slip, slip_r, slip, ... including slip -> slip_r
    Scenario("7_5_sin_t_mu_0.2", Sinusoid((7.0, 5.0), 1.0), mu=0.2),
    # Case III torques, mu = 0.2: starts in slip_l, slides with both wheels from t = 1.1 s
    Scenario("case_III_mu_0.2", Constant(3.0, 5.0), mu=0.2),
    # Case III torques, mu = 0.1: slides with both wheels from the start
    Scenario("case_III_mu_0.1", Constant(3.0, 5.0), mu=0.1),
    Scenario("unequal_wheels_case_III", Constant(3.0, 5.0), model="unequal_wheels", mu_r=0.7, mu_l=0.7),
]
SMOOTH = {"case_I", "case_III", "unequal_wheels_case_III"}


_SIMULATORS: dict = {}
_PY_RUNS: dict = {}


def simulator(model) -> Simulator:
    if model not in _SIMULATORS:
        _SIMULATORS[model] = Simulator(model)  # the default Options
    return _SIMULATORS[model]


def python_run(sc: Scenario):
    if sc.name not in _PY_RUNS:
        sim = simulator(sc.model)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            _PY_RUNS[sc.name] = sim.run(x0=sc.x0, torques=sc.torques, t_end=sc.t_end, **sc.params)
    return _PY_RUNS[sc.name]


def parameters(sc: Scenario) -> np.ndarray:
    return simulator(sc.model).model.parameters(**sc.params)


def run_c(exe, sc: Scenario, times, p=None, h=H, max_switches=-1, env=None):
    """The C stepper on a scenario: (times, modes, states, switches, end line)."""
    p = parameters(sc) if p is None else p
    lines = [" ".join(repr(float(v)) for v in sc.law()), " ".join(repr(float(v)) for v in sc.x0), str(len(p)),
             " ".join(repr(float(v)) for v in p), f"{h!r} {max_switches} {len(times)}",
             " ".join(repr(float(t)) for t in times)]
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=600,
                          env=env)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-3000:])
    assert proc.stderr == "", proc.stderr[-3000:]
    T, M, X, S, end = [], [], [], [], None
    for line in proc.stdout.splitlines():
        w = line.split()
        if w[0] == "I":
            assert w[1] == "0", line
        elif w[0] == "X":
            T.append(float(w[1]))
            M.append(w[2])
            X.append([float(v) for v in w[3:]])
        elif w[0] == "S":
            S.append((float(w[1]), w[2], w[3], w[4]))
        elif w[0] == "E":
            end = w
    return np.array(T), M, np.array(X).reshape(-1, 13), S, end


def common_times(r):
    """The Python run's sample times, without t = 0 and those within 1e-6 s of a switch
    (the two samples at each switch, and any that C, switching up to 1e-6 s apart, may
    see on the other side)."""
    keep = r.t > 0
    for s in r.switches:
        keep &= np.abs(r.t - s.time) > 1e-6
    return r.t[keep], r.x[keep], list(r.mode[keep])


def transitions(switches):
    """(time, from, to, guard) per switch, without degenerate self-switches: a mode
    re-entered at a switching point (its guard back at +0 after the velocity reset) and
    left within 1e-6 s (both simulators may do this, depending on rounding)."""
    out = list(switches)
    k = 0
    while k < len(out):
        t, a, b, g = out[k]
        if a == b and k + 1 < len(out) and out[k + 1][1] == a and out[k + 1][0] - t <= 1e-6:
            del out[k]
        else:
            k += 1
    return out


def relative_errors(a, b):
    """Per state component: max over time |a - b| / max(max over time |b|, 1)."""
    scale = np.maximum(np.abs(b).max(axis=0), 1.0)
    return (np.abs(a - b) / scale).max(axis=0)


# --- the files ---------------------------------------------------------------------------

@pytest.mark.parametrize("model", wmrgen.available_models())
def test_stepper_files_are_generated(model):
    man = manifest(model)
    p = prefix(model)
    files = {f"c/{p}_step.c", f"c/{p}_step.h", f"c/{p}_step_f.c", f"c/{p}_step_f.h", f"c/example_{model}.c"}
    assert files <= set(man["c_files"])
    for f in files:
        head = (GENERATED / model / f).read_text()[:600]
        assert "DO NOT MODIFY" in head and "derive/backends/c/templates/" in head, f
    for sfx in ("", "_f"):
        text = (c_dir(model) / f"{p}_step{sfx}.c").read_text()
        # no static state: file-scope statics are read-only tables or functions
        for line in text.splitlines():
            if line.startswith("static ") and not line.startswith("static const "):
                assert "(" in line, line
        assert "malloc" not in text and "free(" not in text


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("model", wmrgen.available_models())
def test_stepper_and_example_compile_strict_c99(cc, model, precision, tmp_path):
    flags = STRICT + ["-O2"] + (FLOAT_FLAGS if precision == "float" else [])
    proc = run([cc, *flags, "-c", str(step_sources(model, precision)[0]), "-o", str(tmp_path / "step.o")])
    assert proc.stderr == ""
    # the example, with exactly the documented command (in its folder)
    p = prefix(model)
    if precision == "double":
        cmd = [cc, *STRICT, "-O2", f"example_{model}.c", f"{p}_step.c", f"{p}.c", "-lm"]
    else:
        cmd = [cc, *STRICT, *FLOAT_FLAGS, "-O2", "-DWMRGEN_EXAMPLE_FLOAT", f"example_{model}.c", f"{p}_step_f.c",
               f"{p}_f.c", "-lm"]
    assert f"gcc {' '.join(cmd[1:])}".replace(" -Wdouble-promotion -Wfloat-conversion", "") in \
        (c_dir(model) / f"example_{model}.c").read_text()
    proc = run([*cmd, "-o", str(tmp_path / "example")], cwd=c_dir(model))
    assert proc.stderr == ""


def test_float_stepper_uses_single_precision_math_only(cc, tmp_path):
    obj = tmp_path / "step_f.o"
    run([cc, *STRICT, *FLOAT_FLAGS, "-O2", "-c", str(step_sources("paper", "float")[0]), "-o", str(obj)])
    undefined = {line.split()[-1] for line in run(["nm", "-u", str(obj)]).stdout.splitlines() if line.strip()}
    assert not (undefined & DOUBLE_LIBM), undefined & DOUBLE_LIBM
    assert "hypotf" in undefined or "sqrtf" in undefined, undefined


def test_example_prints_case_III(cc, tmp_path):
    """The example (double and float) prints the paper's Case III every 0.5 s; its final
    position is the Python simulator's."""
    p = prefix("paper")
    r = python_run(SCENARIOS[1])
    for precision, extra, tol in (("double", [], 1e-6), ("float", ["-DWMRGEN_EXAMPLE_FLOAT"], 1e-3)):
        sfx = "_f" if precision == "float" else ""
        exe = tmp_path / f"example_{precision}"
        run([cc, *STRICT, "-O2", *extra, "example_paper.c", f"{p}_step{sfx}.c", f"{p}{sfx}.c", "-lm", "-o", str(exe)],
            cwd=c_dir("paper"))
        out = run([str(exe)]).stdout.splitlines()
        rows = [line.split() for line in out if not line.startswith("#")]
        assert [float(row[0]) for row in rows] == pytest.approx(np.arange(0, 10.01, 0.5), abs=1e-6)
        assert {row[4] for row in rows} == {"noslip"}
        last = np.array([float(v) for v in rows[-1][1:4]])
        assert np.abs(last - r.x[-1][:3]).max() <= tol * np.abs(r.x[-1][:3]).max(), (precision, last, r.x[-1][:3])
        assert out[-1].startswith("# 10000 steps, 0 switches")


# --- against the Python simulator -------------------------------------------------------------

@pytest.mark.parametrize("sc", SCENARIOS, ids=repr)
def test_c_stepper_equals_python(drivers, sc):
    """States at the Python run's sample times, the mode sequence and the switching times.

    RK4 with h = 1 ms is accurate to ~1e-8 here; the Python run (CVODES, rtol 1e-8) to
    about the same.  Positions (and the other configuration coordinates) agree to 1e-6 of
    their range (at least 1 m or 1 rad), velocities to 1e-5; switching times to 1e-6 s.
    The guard reported for a switch may differ where two guards cross together (the two
    wheels of a symmetric run), not its kind (margin_* / speed_*)."""
    r = python_run(sc)
    assert r.status == "completed"
    times, Xp, modes = common_times(r)
    T, M, X, S, end = run_c(drivers(sc.model, "double"), sc, times)
    assert end[1] == "OK" and len(T) == len(times), end
    assert np.allclose(T, times, rtol=0, atol=1e-9)
    assert M == modes
    err = relative_errors(X, Xp)
    print(f"\n{sc.name}: {len(r.switches)} switches; max relative error, configuration {err[:8].max():.2e}, "
          f"velocities {err[8:].max():.2e}; C: {end[3]} steps, {end[5]} rhs evaluations, {end[6]} sub-steps")
    assert err[:8].max() <= 1e-6, err
    assert err[8:].max() <= 1e-5, err
    py_sw = transitions([(s.time, s.from_mode, s.to_mode, s.reason) for s in r.switches])
    c_sw = transitions(S)
    assert [s[1:3] for s in py_sw] == [s[1:3] for s in c_sw], (r.switches, S)
    dt = [abs(c[0] - py[0]) for py, c in zip(py_sw, c_sw)]
    if dt:
        print(f"   {len(dt)} switches (Python {len(r.switches)}, C {len(S)} with self-switches); "
              f"switching times: max |C - Python| = {max(dt):.2e} s")
    assert all(d <= 1e-6 for d in dt), dt
    for py, c in zip(py_sw, c_sw):
        assert py[3].split("_")[0] == c[3].split("_")[0], (py, c)
    if sc.name in SMOOTH:
        assert not S


@pytest.mark.parametrize("sc", SCENARIOS, ids=repr)
def test_float_stepper_stays_close(drivers, sc):
    """The single-precision stepper follows the double one to 1e-3 of each quantity's range."""
    r = python_run(sc)
    times, _, modes = common_times(r)
    T, M, X, S, end = run_c(drivers(sc.model, "double"), sc, times)
    Tf, Mf, Xf, Sf, endf = run_c(drivers(sc.model, "float"), sc, times)
    assert endf[1] == "OK" and len(Tf) == len(times), endf
    assert np.allclose(Tf, T, rtol=0, atol=1e-5)
    err = relative_errors(Xf, X)
    agree = np.mean([a == b for a, b in zip(Mf, M)])
    print(f"\n{sc.name} float: max relative difference {err.max():.2e}, modes agree at {agree:.1%} of the samples, "
          f"{len(Sf)} switches (double {len(S)})")
    assert err.max() <= 1e-3, err
    assert agree >= 0.99


def test_tipping_is_reported_where_python_reports_it(drivers):
    """The tipping run of tests/test_simulation.py (parameters past the model's check:
    mu = 1, h = 0.35 m; a fast turn in place): the C stepper stops with TIPPED at the
    Python tipping time, on the right wheel's normal load."""
    sim = simulator("paper")
    names = sim.model.parameter_names
    p = sim.model.parameters()
    p[names.index("mu")], p[names.index("h")] = 1.0, 0.35
    sc = Scenario("tipping", Constant(-8.0, 8.0), t_end=5.0)
    check = sim.model.check_parameters
    sim.model.check_parameters = lambda q: np.asarray(q, float)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = sim.run(torques=sc.torques, t_end=5.0, p=p)
    finally:
        sim.model.check_parameters = check
    assert r.status == "tipped"
    times = np.arange(1, 501) * 0.01
    T, M, X, S, end = run_c(drivers("paper", "double"), sc, times, p=p)
    assert end[1] == "TIPPED" and end[4] == "N_r", end
    assert abs(float(end[2]) - r.t[-1]) <= 1e-6, (end, r.t[-1])
    assert [s[1:3] for s in transitions([(s.time, s.from_mode, s.to_mode, s.reason) for s in r.switches])] == \
        [s[1:3] for s in transitions(S)]
    print(f"\ntipping: C at t = {float(end[2]):.9f} s, Python at {r.t[-1]:.9f} s")


def test_switch_limit_and_bad_input(drivers):
    """max_switches_per_step = 0 stops at the first switch (SWITCH_LIMIT, at the switching
    point); non-finite parameters, a step h <= 0 and non-finite torques are BAD_INPUT."""
    sc = SCENARIOS[3]  # spinning wheels: slip -> noslip at t = 0.0809 s
    exe = drivers("paper", "double")
    T, M, X, S, end = run_c(exe, sc, [0.1], max_switches=0)
    assert end[1] == "SWITCH_LIMIT" and abs(float(end[2]) - 0.0809473) < 1e-6 and not S, end
    p = parameters(sc)
    bad = p.copy()
    bad[0] = math.nan
    proc = run_c_raw(exe, sc, p=bad)
    assert proc.splitlines()[0].startswith("I 4 "), proc  # BAD_INPUT at init
    for h, law in ((0.0, sc.law()), (-1e-3, sc.law()), (1e-3, (0.0, 0.0, 0.0, math.inf, 0.0))):
        out = run_c_raw(exe, Scenario("bad", Constant(0.0, 0.0)), p=p, h=h, law=law)
        first = out.splitlines()[0]
        assert first.startswith("I 4 ") or "BAD_INPUT" in out, (h, law, out)


def run_c_raw(exe, sc, p, h=H, law=None):
    law = sc.law() if law is None else law
    lines = [" ".join(repr(float(v)) for v in law), " ".join(repr(float(v)) for v in sc.x0), str(len(p)),
             " ".join(repr(float(v)) for v in p), f"{h!r} -1 1", "0.01"]
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == "", (proc.stdout, proc.stderr)
    return proc.stdout


# --- sanitizers ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sanitizers(cc, tmp_path_factory):
    d = tmp_path_factory.mktemp("sanitizer_probe")
    (d / "probe.c").write_text("int main(void) { return 0; }\n")
    build = subprocess.run([cc, *SANITIZE, str(d / "probe.c"), "-o", str(d / "probe")], capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"{cc} lacks AddressSanitizer/UBSan support: {build.stderr.strip()[:300]}")
    if subprocess.run([str(d / "probe")], env={**os.environ, **SAN_ENV}).returncode != 0:
        pytest.skip("sanitized programs cannot run here")
    return True


@pytest.mark.parametrize("precision", ["double", "float"])
def test_stepper_is_clean_under_sanitizers(sanitizers, drivers, cc, precision, tmp_path):
    """The example and runs that switch between all four modes, under ASan and UBSan."""
    env = {**os.environ, **SAN_ENV}
    p = prefix("paper")
    sfx = "_f" if precision == "float" else ""
    extra = ["-DWMRGEN_EXAMPLE_FLOAT", *FLOAT_FLAGS] if precision == "float" else []
    exe = tmp_path / "example"
    run([cc, *STRICT, *SANITIZE, *extra, "example_paper.c", f"{p}_step{sfx}.c", f"{p}{sfx}.c", "-lm", "-o", str(exe)],
        cwd=c_dir("paper"))
    proc = subprocess.run([str(exe)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-3000:]
    driver = drivers("paper", precision, "sanitized")
    for sc in (SCENARIOS[3], SCENARIOS[5]):  # spinning wheels; noslip, slip_r, slip
        times = np.arange(1, 301) * 0.01
        T, M, X, S, end = run_c(driver, sc, times, env=env)
        assert end[1] == "OK" and len(T) == len(times) and S, end
        assert np.all(np.isfinite(X))
