"""The magic-formula tyre law (models/magic.toml) against first principles written out here.

Nothing here takes an expected value from derive/: the law is written by hand in numpy
(magic_ratio, hand_force), the robot's numbers are read from the TOML file with tomllib
(tests/hand_robot.py), and the straight-line run is integrated by hand (scipy).

The law (per wheel, body frame; w the contact-point velocity, w_lon = rho_dot - r thetadot):
V_ref = sqrt(V_x^2 + v_low^2) with V_x = w_lon + r thetadot, kappa = -w_lon / V_ref,
tan(alpha) = -w_lat / V_ref, s = (B kappa, B_lat tan alpha), lam = |s|,
|F| = mu N sin(C atan(lam - E (lam - atan lam))) along s.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

import wmrgen
from wmrgen.base.errors import InputError

from .conftest import ROOT
from .hand_robot import castor_robot
from .test_friction_laws import _refused_in_one_line, _write

MODEL = "magic"
TEXT = (ROOT / "models" / f"{MODEL}.toml").read_text(encoding="utf-8")
H = castor_robot(TEXT)
V = H["v"]
MU, B, B_LAT, C, E, V_LOW = (V[k] for k in ("mu", "B_t", "B_lat", "C_t", "E_t", "v_low"))


def magic_ratio(lam, C=C, E=E):
    """|F| / (mu N) at the combined slip lam: sin(C atan(lam - E (lam - atan lam)))."""
    return np.sin(C * np.arctan(lam - E * (lam - np.arctan(lam))))


def hand_force(N, w_lon, w_lat, roll, mu=MU, B=B, B_lat=B_LAT, C=C, E=E, v_low=V_LOW):
    """(F_lon, F_lat) of one contact, roll = r thetadot."""
    v_ref = math.hypot(w_lon + roll, v_low)
    s = np.array([-B * w_lon / v_ref, -B_lat * w_lat / v_ref])
    lam = np.linalg.norm(s)
    if lam == 0.0:
        return np.zeros(2)
    return mu * N * magic_ratio(lam, C, E) * s / lam


@pytest.fixture(scope="module")
def model():
    return wmrgen.Model(MODEL)


def state(model, **values) -> np.ndarray:
    labels = list(model.state_labels)
    x = np.zeros(len(labels))
    for k, v in values.items():
        x[labels.index(k)] = v
    return x


def straight(model, v: float, w_lon: float, ydot: float = 0.0) -> np.ndarray:
    """Heading 0, no turning, forward speed v, both wheels at contact velocity w_lon."""
    omega = (v - w_lon) / H["r"]
    return state(model, xdot_c=v, ydot_c=ydot, thetadot_r=omega, thetadot_l=omega)


def wheel_ratio(model, x, u=(0.0, 0.0)):
    """(F_Lo / N, F_La / N) of wheel r from the generated outputs."""
    out = model.outputs("slip", x, u)
    F, N = np.ravel(out["traction"]), np.ravel(out["normal_load"])
    return F[0] / N[0], F[1] / N[0]


# ---- 1. small-slip stiffness ----------------------------------------------------------------
@pytest.mark.parametrize("dk", [1e-6, 2e-5])  # inside the Taylor branch (lam^2 < 1e-8), and outside
def test_small_slip_stiffness(model, dk):
    """d(F_lon/N)/dkappa = mu B C and d(F_lat/N)/d(tan alpha) = mu B_lat C at zero slip."""
    v = 1.0
    v_ref = math.hypot(v, V_LOW)
    # kappa = -w_lon / V_ref with V_x = v (w_lon + r thetadot = v)
    up = wheel_ratio(model, straight(model, v, -dk * v_ref))[0]
    down = wheel_ratio(model, straight(model, v, dk * v_ref))[0]
    k_lon = (up - down) / (2 * dk)
    assert k_lon == pytest.approx(MU * B * C, rel=1e-6)
    # laterally: tan(alpha) = -w_lat / V_ref, w_lat = ydot (no turning, heading 0)
    up = wheel_ratio(model, straight(model, v, 0.0, ydot=-dk * v_ref))[1]
    down = wheel_ratio(model, straight(model, v, 0.0, ydot=dk * v_ref))[1]
    k_lat = (up - down) / (2 * dk)
    assert k_lat == pytest.approx(MU * B_LAT * C, rel=1e-6)
    assert abs(k_lat - k_lon) > 0.1 * k_lon  # B_lat != B in the shipped file: the two are told apart


def test_taylor_form_of_g():
    """g(lam) = sin(C atan(phi(lam))) / lam = C - (C (1 + E) / 3 + C^3 / 6) lam^2 + O(lam^4),
    the form the law uses at tiny slip (wmrgen/base/friction/magic.py), by sympy's series."""
    from wmrgen.base.friction.magic import g_series
    lam, c, e = sp.symbols("lam C E", positive=True)
    g = sp.sin(c * sp.atan(lam - e * (lam - sp.atan(lam)))) / lam
    series = sp.series(g, lam, 0, 4).removeO()
    assert sp.simplify(series - (c - (c * (1 + e) / 3 + c ** 3 / 6) * lam ** 2)) == 0
    assert sp.simplify(g_series(lam ** 2, c, e) - series) == 0


def test_law_module_in_one_dimension_and_in_each_backend(tmp_path):
    """The law's module (wmrgen/base/friction/magic.py) on its own, evaluated in SymPy: a contact
    sliding longitudinally only (w_lat None) feels the 1-D magic formula; the same steps evaluate
    alike in numpy (lambdify) and CasADi, at zero slip (the Taylor branch) and beyond; and B_lat
    defaults to B in the model file."""
    import casadi as ca

    from derive.backends.casadi_program import program_function
    from derive.friction import law_force
    from derive.program import Program, lambdify_program
    from wmrgen.base.friction import Contact
    from wmrgen.base.reader import load_model

    names = ("mu", "B", "C", "E", "v_low", "roll", "w_lon", "w_lat")
    syms = sp.symbols(names, real=True)
    val = dict(zip(names, syms))
    prog = Program("law", "", {"a": list(syms)})
    shape = {"B": val["B"], "B_lat": 0.5 * val["B"], "C": val["C"], "E": val["E"], "v_low": val["v_low"]}
    one = law_force(prog, "magic", Contact("one", val["mu"], val["w_lon"], None, shape, val["roll"]))
    two = law_force(prog, "magic", Contact("two", val["mu"], val["w_lon"], val["w_lat"], shape, val["roll"]))
    assert one.dir_lat == 0
    prog.output("dirs", [one.dir_lon, two.dir_lon, two.dir_lat])
    numpy_fn = lambdify_program(prog, ["dirs"])
    casadi_fn = program_function(prog, "law", ["dirs"])
    for w_lon, w_lat, roll in [(0.0, 0.0, 0.0), (-1e-9, 0.0, 1.0), (-0.02, 0.01, 1.0), (-0.5, -0.3, 0.2),
                               (3.0, 1.0, -2.0)]:
        args = [MU, B, C, E, V_LOW, roll, w_lon, w_lat]
        got = np.ravel(numpy_fn(*args)[0])
        got_ca = np.ravel(np.array(casadi_fn(ca.DM(args))))
        assert np.all(np.isfinite(got)) and got == pytest.approx(got_ca, rel=1e-13, abs=1e-15)
        f1 = hand_force(1.0, w_lon, 0.0, roll, B_lat=0.5 * B)  # F = -N dir, here N = 1
        f2 = hand_force(1.0, w_lon, w_lat, roll, B_lat=0.5 * B)
        assert -got == pytest.approx([f1[0], *f2], rel=1e-12, abs=1e-15)
    # without B_lat in the file the lateral factor is B
    text = TEXT.replace('B = "B_t", B_lat = "B_lat", ', 'B = "B_t", ')
    text = "\n".join(line for line in text.splitlines() if not line.startswith("B_lat "))
    spec = load_model(_write(tmp_path, text))
    assert all(w.friction.shape("B_lat") == w.friction.shape("B") for w in spec.wheels)


# ---- 2. the peak ------------------------------------------------------------------------------
@pytest.mark.parametrize("E_t", [None, 0.0])
def test_peak_of_the_longitudinal_force(model, E_t):
    """F_lon / N over kappa peaks at mu, where the hand formula does: phi(B kappa*) =
    tan(pi / (2 C)) (E = 0: kappa* = tan(pi / (2 C)) / B)."""
    e = E if E_t is None else E_t
    p = model.parameters() if E_t is None else model.parameters(E_t=E_t)
    target = math.tan(math.pi / (2 * C))
    if e == 0.0:
        k_star = target / B
    else:
        k_star = brentq(lambda k: B * k - e * (B * k - math.atan(B * k)) - target, 1e-6, 10.0, xtol=1e-15)
    v = 1.0
    v_ref = math.hypot(v, V_LOW)

    def ratio(kappa):
        out = model.outputs("slip", straight(model, v, -kappa * v_ref), [0.0, 0.0], p)
        return np.ravel(out["traction"])[0] / np.ravel(out["normal_load"])[0]
    sweep = np.linspace(0.0, 1.0, 1001)
    values = np.array([ratio(k) for k in sweep])
    assert values.max() <= MU * (1 + 1e-12)
    assert abs(sweep[values.argmax()] - k_star) <= 1e-3  # the grid's spacing
    best = minimize_scalar(lambda k: -ratio(k), bounds=(0.5 * k_star, 1.5 * k_star), method="bounded",
                           options={"xatol": 1e-10})
    assert -best.fun == pytest.approx(MU, rel=1e-12)
    assert best.x == pytest.approx(k_star, rel=1e-4)  # (a flat maximum: its location to sqrt(eps))
    # beyond the peak the force falls (C > 1), to the hand's value at a locked wheel
    assert values[-1] == pytest.approx(MU * magic_ratio(B * 1.0, C, e), rel=1e-12)
    assert values[-1] < 0.8 * MU


# ---- 3. combined slip ----------------------------------------------------------------------------
def test_combined_slip_matches_the_hand_formula(model, rng):
    """Random states (turning, sliding sideways, spinning): each wheel's ground force is the
    hand formula of its own contact velocity, and never more than mu N."""
    r = H["r"]
    labels = list(model.state_labels)
    for _ in range(200):
        x = rng.normal(size=len(labels)) * rng.choice([0.05, 0.5, 3.0])
        out = model.outputs("slip", x, rng.normal(size=2))
        F, N = (np.ravel(out[k]) for k in ("traction", "normal_load"))
        # the contact velocities by hand: body-frame velocity of C, then the wheel's contact point
        # at (-d, -+b) on the ground, minus its rolling speed r thetadot
        phi, xd, yd, phid = (x[labels.index(n)] for n in ("phi", "xdot_c", "ydot_c", "phidot"))
        v_lon, v_lat = math.cos(phi) * xd + math.sin(phi) * yd, -math.sin(phi) * xd + math.cos(phi) * yd
        w_lat = v_lat - H["d"] * phid  # the axle's lateral velocity (x = -d)
        for k, (w, y_w) in enumerate((("r", -H["v"]["b"]), ("l", H["v"]["b"]))):
            roll = r * x[labels.index(f"thetadot_{w}")]
            w_lon = v_lon - y_w * phid - roll
            expected = hand_force(N[k], w_lon, w_lat, roll)
            assert F[2 * k:2 * k + 2] == pytest.approx(expected, rel=1e-9, abs=1e-9 * N[k])
            assert math.hypot(*F[2 * k:2 * k + 2]) <= MU * N[k] * (1 + 1e-12)


def test_combined_slip_shares_one_friction_budget(model):
    """At a fixed combined slip lam the resultant is the same whichever way it points: pure
    longitudinal, pure lateral, and diagonal slips of equal lam feel mu N sin(C atan(phi))."""
    v = 1.0
    v_ref = math.hypot(v, V_LOW)
    lam = 0.8
    cases = [(lam / B, 0.0), (0.0, lam / B_LAT), (lam / B / math.sqrt(2), lam / B_LAT / math.sqrt(2))]
    for kappa, tan_alpha in cases:
        fx, fy = wheel_ratio(model, straight(model, v, -kappa * v_ref, ydot=-tan_alpha * v_ref))
        assert math.hypot(fx, fy) == pytest.approx(MU * magic_ratio(lam), rel=1e-12)


# ---- 4. at rest, and the Jacobian -------------------------------------------------------------
def _fd_jacobian(model, x, u, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h[i]
        cols.append((model.rhs("slip", x + e, u) - model.rhs("slip", x - e, u)) / (2 * h[i]))
    return np.column_stack(cols)


def test_at_rest_everything_is_finite(model, rng):
    x = state(model)
    for u in ([0.0, 0.0], [3.0, -2.0]):
        out = model.outputs("slip", x, u)
        assert all(np.all(np.isfinite(v)) for v in out.values())
        assert np.all(np.isfinite(model.rhs("slip", x, u)))
        A, Bu, P = model.linearize("slip", x, u)
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(Bu)) and np.all(np.isfinite(P))
    # a wheel spinning in place, a robot sliding sideways, very fast states: no NaN either
    for x in (state(model, thetadot_r=50.0), state(model, ydot_c=2.0), rng.normal(size=13) * 1e3):
        out = model.outputs("slip", x, [1.0, 1.0])
        assert all(np.all(np.isfinite(v)) for v in out.values())
        assert all(np.all(np.isfinite(a)) for a in model.linearize("slip", x, [1.0, 1.0]))


def test_jacobian_matches_finite_differences(model, rng):
    """df/dx from CasADi equals central differences, at rest (zero slip: the Taylor branch)
    and at random states."""
    u = np.array([2.0, 1.0])
    points = [state(model)] + [rng.normal(size=13) * s for s in (0.02, 0.3, 1.0, 2.0)]
    for x in points:
        A = model.linearize("slip", x, u)[0]
        h = 1e-6 * (1 + np.abs(x))
        A_fd = _fd_jacobian(model, x, u, h)
        assert np.abs(A - A_fd).max() <= 1e-6 * np.abs(A).max(), np.abs(A - A_fd).max() / np.abs(A).max()


# ---- 5. straight line from rest, integrated by hand ---------------------------------------------
def hand_straight_line(T: float, t_end: float):
    """v(t), omega(t) of the robot under equal torques T from rest, heading 0 (no turning).

    Balances (tests/test_friction_laws.py, with the magic force F = mu N_w f(kappa) at each
    wheel, kappa = (r omega - v) / sqrt(v^2 + v_low^2), and the castor's resistance
    c N_c v / sqrt(v^2 + eps_c^2)):
        M a - 2 F + c s N_c = 0,  I_w omegadot + r F = T,  2 N_w + N_c = W,
        mz a + 2 I_w omegadot + (L + d) N_c = W (x_G + d)."""
    r, I_w, c, LD = H["r"], H["I_w"], H["c"], H["L"] + H["d"]

    def rhs(_, y):
        v, omega = y
        kappa = (r * omega - v) / math.hypot(v, V_LOW)
        f = MU * np.sign(kappa) * magic_ratio(B * abs(kappa))  # F / N_w
        s = v / math.hypot(v, H["eps"])
        A = np.array([[H["M"], 0.0, -2 * f, c * s],
                      [0.0, I_w, r * f, 0.0],
                      [0.0, 0.0, 2.0, 1.0],
                      [H["mz"], 2 * I_w, 0.0, LD]])
        b = np.array([0.0, T, H["W"], H["W"] * (H["xG"] + H["d"])])
        a, omegadot, _, _ = np.linalg.solve(A, b)
        return [a, omegadot]
    t = np.linspace(0.0, t_end, 201)
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], method="Radau", t_eval=t, rtol=1e-11, atol=1e-13)
    assert sol.success
    return t, sol.y[0], sol.y[1]


# 2 N m ahead: under 1 % of slip.  -8 N m (backwards, which loads the castor and unloads the
# wheels): the wheels spin far past the peak (forwards the robot tips before they would)
@pytest.mark.parametrize("T", [2.0, -8.0])
def test_straight_line_from_rest(T):
    t, v, omega = hand_straight_line(T, 2.0)
    res = wmrgen.Simulator(MODEL).run(torques=(T, T), t_end=2.0)
    labels = list(res.state_labels)
    on = np.isin(np.round(res.t, 9), np.round(t, 9))
    assert on.sum() == len(t)
    vs = res.x[on, labels.index("xdot_c")]
    ws = res.x[on, labels.index("thetadot_r")]
    assert np.abs(vs - v).max() < 1e-6 * np.abs(v).max()
    assert np.abs(ws - omega).max() < 1e-6 * np.abs(omega).max()
    assert np.abs(res.x[:, labels.index("phi")]).max() < 1e-9
    kappa = (H["r"] * omega[-1] - v[-1]) / math.hypot(v[-1], V_LOW)
    k_star = 0.113  # the shipped law's peak slip (models/magic.toml)
    assert (0 < kappa < k_star) if T > 0 else (kappa < -3 * k_star)


# ---- 6. power balance along a turning run ----------------------------------------------------
@pytest.mark.parametrize("x0", [None, {"thetadot_r": 15.0, "thetadot_l": 15.0}])
def test_power_balance_turning(model, x0):
    """Kinetic energy change = work of the torques + work of the ground forces, and the ground
    forces never do positive work (Case III's torques 3 and 5 N m; also from spinning wheels)."""
    sim = wmrgen.Simulator(MODEL)
    start = None if x0 is None else state(model, **x0)
    res = sim.run(torques=(3.0, 5.0), t_end=10.0, x0=start)
    assert res.status == "completed" and not res.switches
    ke = res.kinetic_energy[:, 0]
    residual = ke - ke[0] - res.work[:, 0] - res.work[:, 1]
    assert np.abs(residual).max() < 1e-6 * max(1.0, np.abs(ke).max())
    assert np.all(res.power[:, 1] <= 1e-9)
    assert res.work[-1, 1] < 0.0
    assert np.abs(res.x[-1, list(res.state_labels).index("phi")]) > 1.0  # it turned
    assert model.energy(res.x[-1]) == pytest.approx(ke[-1], rel=1e-12)


# ---- 7. the paper's cases on the magic model ------------------------------------------------
@pytest.mark.parametrize("case", ["II", "III"])
def test_paper_cases_run(case):
    res = wmrgen.run_case(case, model=MODEL)
    ref = wmrgen.run_case(case, model="castor")
    assert res.status == "completed" and set(res.mode) == {"slip"} and not res.switches
    assert res.t[-1] == pytest.approx(ref.t[-1])
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.slip_velocities))
    # the tyre always slips a little (it has no stick phase) and never gains energy from the ground
    assert np.abs(res.slip_velocities).max() > 0 and res.work[-1, 1] < 0


# ---- bad input --------------------------------------------------------------------------------
LAW = 'friction = { law = "magic", mu = "mu", B = "B_t", B_lat = "B_lat", C = "C_t", E = "E_t", v_low = "v_low" }'


@pytest.mark.parametrize("edit, field, words", [
    (("C_t   = { value = 1.6,", "C_t   = { value = 1.0,"), "wheels[r].friction.C", "(no peak): need C > 1"),
    (("C_t   = { value = 1.6,", "C_t   = { value = 2.0,"), "wheels[r].friction.C", "slip): need C < 2"),
    (("C_t   = { value = 1.6,", "C_t   = { value = -1.6,"), "parameters.C_t.value", "> 0"),
    (('C = "C_t"', "C = 2.5"), "wheels[r].friction.C", "reverses"),
    (("E_t   = { value = 0.3,", "E_t   = { value = 1.2,"), "wheels[r].friction.E", "E < 1"),
    (("E_t   = { value = 0.3,", "E_t   = { value = 1.0,"), "wheels[r].friction.E", "misses its peak"),
    (("B_t   = { value = 15.0,", "B_t   = { value = 0.0,"), "parameters.B_t.value", "> 0"),
    (('B = "B_t"', 'B = "-B_t"'), "wheels[r].friction.B", "B > 0"),
    (("B_lat = { value = 10.0,", "B_lat = { value = -1.0,"), "parameters.B_lat.value", "> 0"),
    (("v_low = { value = 0.05,", "v_low = { value = 0.0,"), "parameters.v_low.value", "> 0"),
    (('v_low = "v_low" }', 'v_low = 0.0 }'), "wheels[r].friction.v_low", "> 0"),
    (("mu    = { value = 0.7,", "mu    = { value = -0.7,"), "parameters.mu.value", ">= 0"),
    ((', C = "C_t"', ""), "wheels[r].friction.C", "missing field"),
    ((', v_low = "v_low" }', " }"), "wheels[r].friction.v_low", "missing field"),
    (('E = "E_t"', 'E = "E_t", D = 1.0'), "wheels[r].friction.D", "unknown field"),
    (('law = "magic", mu = "mu"', 'law = "magic", mu_s = "mu"'), "wheels[r].friction.mu_s", "one coefficient"),
    (('mu = "mu", B', 'mu = "mu", mu_k = "mu", B'), "wheels[r].friction.mu_k", "one coefficient"),
    (('E = "E_t"', 'E = "E_t", eps = 0.01'), "wheels[r].friction.eps", "eps belongs to the smooth law"),
    ((LAW, 'friction = "mu"'), "wheels[l].friction.law", "every wheel"),
    ((LAW, 'friction = { law = "smooth", mu = "mu", eps = "v_low" }'), "wheels[l].friction.law", "mixed"),
])
def test_bad_magic_friction(tmp_path, edit, field, words):
    text = TEXT.replace(*edit, 1)
    assert text != TEXT
    _refused_in_one_line(tmp_path, text, field, words)


def test_magic_fields_refused_on_another_law(tmp_path):
    text = TEXT.replace(LAW, 'friction = { law = "coulomb", mu = "mu", B = "B_t" }')
    text = text.replace(LAW, 'friction = { law = "coulomb", mu = "mu" }')
    _refused_in_one_line(tmp_path, text, "wheels[r].friction.B", "belong to the magic law")


def test_cli_refuses_a_bad_shape(tmp_path):
    path = _write(tmp_path, TEXT.replace("C_t   = { value = 1.6,", "C_t   = { value = 2.5,"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "wheels[r].friction.C" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_runtime_parameters_keep_the_shape(model):
    """The generated condition (magic_shape) refuses a shape given at run time."""
    assert model.parameters(E_t=0.99, C_t=1.99) is not None
    for over, label in [({"C_t": 2.5}, "C_below_2_r"), ({"C_t": 1.0}, "C_above_1_r"), ({"E_t": 1.2}, "E_below_1_r"),
                        ({"E_t": 1.0}, "E_below_1_r")]:
        with pytest.raises(InputError, match=label):
            model.parameters(**over)
    with pytest.raises(InputError, match="C_below_2"):
        wmrgen.Simulator(MODEL).run(torques=(1.0, 1.0), t_end=0.1, C_t=2.5)
    with pytest.raises(InputError, match="v_low"):
        model.parameters(v_low=0.0)


def test_export_refuses_to_replace_the_tyre_law():
    """export_model's traction='smooth' is regularized Coulomb: on the magic model it would
    silently swap the tyre law, so it is refused in one line; the model's own law exports."""
    from wmrgen.ocp import export_model
    with pytest.raises(InputError, match="has magic friction, which the regularized Coulomb law") as info:
        export_model(MODEL, mode="slip", traction="smooth")
    assert "\n" not in str(info.value)
    om = export_model(MODEL, mode="slip")
    assert om.f_expl_expr.shape == (len(wmrgen.Model(MODEL).state_labels), 1)
