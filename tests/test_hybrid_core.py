"""One hybrid automaton on every route (issue 9).

The corpus below runs on the compiled core (adaptive DOP853), on CVODES, on scipy's
DOP853 and on the fixed-step stepper of the core in double and in float.  All routes
call the same generated crossing and select functions, so they must give the same mode
sequence with the same crossing labels; switch times agree to each route's accuracy
(the adaptive routes to their tolerances, the 1 ms fixed-step stepper to a few steps).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pytest

from wmrgen.base.errors import FallbackWarning, InputError, SimulationError, SwitchLimitWarning, TippingWarning
from wmrgen.sim import Options, Simulator
from wmrgen.sim.core import load_stepper
from wmrgen.torques import Constant, Expression, Ramp, Sinusoid, Step

pytestmark = pytest.mark.compiler

ADAPTIVE = ("c", "cvodes", "scipy")
STEP = 1e-3


@dataclass(frozen=True)
class Scenario:
    name: str
    torques: object
    t_end: float
    params: dict = field(default_factory=dict)
    x0: tuple | None = None
    model: str = "paper"
    unchecked: bool = False  # parameters beyond the model's own checks (to drive a robot into tipping)
    step_tol: float = 0.01  # switch-time agreement of the fixed-step stepper [s]
    state_tol: float = 0.0  # final-pose agreement of the stepper [m, rad] (0: the default per precision)


def _grazing_amplitude() -> float:
    """The torque amplitude at which Case II's friction demand just touches its limit."""
    sim = Simulator("paper")
    r = sim.run(torques=Sinusoid(1.0), t_end=2 * math.pi, mu=0.3, )
    dem, lim = r.friction_demand[:, :2], r.friction_limit[:, :2]
    return 1.0 / float(np.max(dem / lim))


A_GRAZE = _grazing_amplitude()

CORPUS = [
    Scenario("case_I", Sinusoid(4.0), 10.0, {"mu": 0.7}),
    Scenario("case_II", Sinusoid(4.0), 10.0, {"mu": 0.3}),
    Scenario("case_III", Constant(3.0, 5.0), 10.0, {"mu": 0.7}),
    Scenario("stick_slip_cycles", Sinusoid(4.0), 10.0, {"mu": 0.1}),
    Scenario("equal_torques_onset", Constant(6.0, 6.0), 3.0, {"mu": 0.1}),
    Scenario("grazing_below", Sinusoid(0.99 * A_GRAZE), 7.0, {"mu": 0.3}),
    Scenario("grazing_above", Sinusoid(1.02 * A_GRAZE), 7.0, {"mu": 0.3}),
    Scenario("turn_slip", Constant(3.0, 5.0), 5.0, {"mu": 0.2}),
    Scenario("one_wheel_spinning", Constant(0.0, 9.0), 3.0, {"mu": 0.3}),
    Scenario("spinning_start", Constant(3.0, 5.0), 3.0, {"mu": 0.7},
             x0=(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 15.0, 15.0)),
    Scenario("torque_steps", Step(1.0, (0.0, 0.0), (8.0, -8.0)), 3.0, {"mu": 0.3}),
    Scenario("tipping", Constant(-8.0, 8.0), 5.0, {"mu": 1.0, "h": 0.35}, unchecked=True),
    Scenario("unequal_wheels", Constant(3.0, 5.0), 5.0, {"mu": 0.25}, model="unequal_wheels"),
    # four wheels, two axles, one torque per side: a turn that skids the front axle, and
    # four wheels breaking away together on the spot (tests/test_skid_steer.py: by hand)
    # (the front axle skids at a few cm/s for 2 s: the Coulomb direction w/|w| turns on a time
    # scale of |w| / (mu g), so the 1 ms stepper's pose drifts by up to 1 cm from the adaptive one)
    Scenario("skid_steer_turn", Step(1.0, (8.0, 8.0), (20.0, -16.0)), 3.0, model="skid_steer", state_tol=0.02),
    # (likewise the first tenths of a second of the spin, whose slip speeds start from the seed: the
    # stepper's yaw after 0.67 s of spinning is within 2 % of the adaptive one)
    # the friction laws and drives of issue 11 on every route and in both precisions: static and
    # kinetic Coulomb (Case II slides from 4.40 s and sticks again), the regularized law (one mode),
    # DC motors (voltage inputs: the left wheel faster)
    Scenario("coulomb_static_case_II", Sinusoid(4.0), 8.0, model="coulomb_static"),
    Scenario("smooth_case_III", Constant(3.0, 5.0), 5.0, model="smooth"),
    Scenario("dc_motor_voltages", Constant(3.0, 4.5), 3.0, model="dc_motor"),
    # the magic-formula tyres: one mode, no switches; the stepper in float follows the smooth law
    Scenario("magic_case_III", Constant(3.0, 5.0), 5.0, model="magic"),
    Scenario("skid_steer_breakaway", Ramp(0.0, 2.5, (0.0, 0.0), (25.0, -25.0)), 2.5, model="skid_steer",
             state_tol=0.02),
]
IDS = [s.name for s in CORPUS]

_SIMS: dict = {}
_RUNS: dict = {}


def simulator(model: str, route: str) -> Simulator:
    key = (model, route)
    if key not in _SIMS:
        _SIMS[key] = Simulator(model, Options(integrator=route))
    return _SIMS[key]


def params(sim: Simulator, sc: Scenario) -> np.ndarray:
    if not sc.unchecked:
        return sim.model.parameters(**sc.params)
    p = sim.model.parameters()
    for k, v in sc.params.items():
        p[sim.model.parameter_names.index(k)] = v
    return p


def adaptive_run(sc: Scenario, route: str):
    key = (sc.name, route)
    if key not in _RUNS:
        sim = simulator(sc.model, route)
        p = params(sim, sc)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if sc.unchecked:
                check, sim.model.check_parameters = sim.model.check_parameters, lambda q: np.asarray(q, float)
                try:
                    r = sim.run(x0=sc.x0, torques=sc.torques, t_end=sc.t_end, p=p)
                finally:
                    sim.model.check_parameters = check
            else:
                r = sim.run(x0=sc.x0, torques=sc.torques, t_end=sc.t_end, p=p)
        _RUNS[key] = (r, [w.category for w in caught])
    return _RUNS[key][0]


@dataclass
class StepRun:
    switches: list  # (t, from, to, reason)
    status: str
    t: float
    x: np.ndarray
    approximate: int


def stepper_run(sc: Scenario, precision: str) -> StepRun:
    key = (sc.name, precision)
    if key in _RUNS:
        return _RUNS[key]
    sim = simulator(sc.model, "c")
    stp = load_stepper(sim.model, precision)
    spec = sim.spec
    p = params(sim, sc)
    cfg = stp.config(p)
    law = sc.torques
    x0 = np.zeros(len(sim.model.state_labels)) if sc.x0 is None else np.asarray(sc.x0, float)
    rc, st = stp.init(cfg, x0, law(0.0, x0))
    assert rc == 0
    sw, status, approx = [], "completed", 0
    n = round(sc.t_end / STEP)
    for k in range(n):
        u = law((k + 0.5) * STEP, x0)  # the torque at the step's midpoint, held over the step
        rc = stp.step(cfg, st, u, STEP)
        approx += bool(rc & spec.approximate)
        for q in range(min(st.step_switches, 16)):
            e = st.switch_log[q]
            label = spec.modes[e.from_].crossings[e.crossing].label
            sw.append((float(e.t), spec.names[e.from_], spec.names[e.to], label))
        code = spec.status_name(rc)
        if code == "TIPPED":
            status = "tipped"
            break
        assert code in ("OK", "SWITCHED"), (sc.name, precision, rc, float(st.t))
    out = StepRun(sw, status, float(st.t), np.array(st.x[:], float), approx)
    _RUNS[key] = out
    return out


def sequence(switches) -> list[tuple[str, str, str]]:
    return [(s.from_mode, s.to_mode, s.reason) if hasattr(s, "from_mode") else tuple(s[1:]) for s in switches]


def times(switches) -> np.ndarray:
    return np.array([s.time if hasattr(s, "time") else s[0] for s in switches])


# ---- the corpus ------------------------------------------------------------------------

@pytest.mark.parametrize("route", ["cvodes", "scipy"])
@pytest.mark.parametrize("sc", CORPUS, ids=IDS)
def test_adaptive_routes_agree(sc, route):
    ref, other = adaptive_run(sc, "c"), adaptive_run(sc, route)
    assert sequence(other.switches) == sequence(ref.switches)
    assert other.status == ref.status
    if ref.switches:
        assert np.max(np.abs(times(other.switches) - times(ref.switches))) < 1e-5
    assert other.t[-1] == pytest.approx(ref.t[-1], abs=1e-5)
    assert np.allclose(other.x[-1, :3], ref.x[-1, :3], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("sc", CORPUS, ids=IDS)
def test_fixed_step_stepper_agrees(sc, precision):
    ref, s = adaptive_run(sc, "c"), stepper_run(sc, precision)
    assert sequence(s.switches) == sequence(ref.switches), (s.switches, ref.switches)
    assert s.status == ref.status
    if ref.switches:
        assert np.max(np.abs(times(s.switches) - times(ref.switches))) < sc.step_tol
    tol = sc.state_tol or (2e-3 if precision == "double" else 5e-3)
    if ref.status == "completed":
        assert np.allclose(s.x[:3], ref.x[-1, :3], rtol=tol, atol=tol)


def test_the_corpus_covers_every_mode_and_kind_of_switch():
    seen_modes, reasons, statuses = set(), set(), set()
    for sc in CORPUS:
        r = adaptive_run(sc, "c")
        seen_modes |= set(r.mode)
        statuses.add(r.status)
        for s in r.switches:
            reasons.add(next(c.role for c in simulator(sc.model, "c").spec.mode(s.from_mode).crossings
                             if c.label == s.reason))
    assert seen_modes == {"noslip", "slip", "slip_r", "slip_l", "slip_fr_fl"}  # (the last: the skid-steer's)
    assert reasons == {"stick_margin", "slip_speed"}
    assert statuses == {"completed", "tipped"}


# ---- physics at the switches ---------------------------------------------------------------

@pytest.mark.parametrize("sc", CORPUS, ids=IDS)
def test_no_reset_adds_energy_and_no_switch_to_itself(sc):
    for route in ADAPTIVE:
        r = adaptive_run(sc, route)
        ke = r.kinetic_energy[:, 0]
        for s in r.switches:
            assert s.from_mode != s.to_mode
            before = float(ke[np.nonzero(r.t == s.time)[0][0]])
            # a seed from rest (less kinetic energy than the seed needs) may add the seed's
            # energy, 1/2 t^T G^-1 t ~ 1e-9 J; from motion a reset never adds energy
            from_rest = before < s.energy_jump <= 1e-8
            assert s.energy_jump <= 1e-12 * max(1.0, float(ke.max())) or from_rest, (route, str(s), s.energy_jump)


@pytest.mark.parametrize("sc", [s for s in CORPUS if not s.unchecked], ids=[s.name for s in CORPUS if not s.unchecked])
def test_power_balance(sc):
    """Kinetic energy change = work of the torques + work of the ground forces + the
    reset jumps, along the whole run (the compiled core's work integrals)."""
    r = adaptive_run(sc, "c")
    ke = r.kinetic_energy[:, 0]
    jumps = sum(s.energy_jump for s in r.switches)
    scale = max(1.0, float(np.abs(r.work).max()))
    assert abs(ke[-1] - ke[0] - r.work[-1].sum() - jumps) < 1e-5 * scale


def test_symmetric_onset_goes_to_slip_directly():
    """Equal torques: both wheels reach their limits together and slide together, with no
    one-wheel mode in between, on every route (a step of equal torques from rest starts
    sliding at once)."""
    for name in ("case_II", "equal_torques_onset", "stick_slip_cycles"):
        sc = next(s for s in CORPUS if s.name == name)
        for route in ADAPTIVE:
            r = adaptive_run(sc, route)
            assert not {"slip_r", "slip_l"} & set(r.mode), (name, route)
            if r.switches:
                assert (r.switches[0].from_mode, r.switches[0].to_mode) == ("noslip", "slip"), name
            else:  # no switch: it rolls throughout (Case II, see docs) or slides from the start
                assert len(set(r.mode)) == 1, name
        for precision in ("double", "float"):
            assert not {"slip_r", "slip_l"} & {m for s in stepper_run(sc, precision).switches for m in s[1:3]}


ULP = 2.0 ** -52
MIRRORED = [Scenario(f"stick_slip_{side}_4ulp", Sinusoid(amp), 10.0, {"mu": 0.1})
            for side, amp in (("right", (4.0 * (1 + 4 * ULP), 4.0)), ("left", (4.0, 4.0 * (1 + 4 * ULP))))]


@pytest.mark.parametrize("sc", MIRRORED, ids=[s.name for s in MIRRORED])
def test_a_few_ulps_of_asymmetry_do_not_change_the_labels(sc):
    """Stick-slip cycles of the symmetric robot with one wheel's torque 4 ulps larger: both
    wheels reach their friction limits, and later their stick speeds, together to within
    rounding and each route's own error.  Such a tie is decided by the generated tie rule
    (equal within tie: the first crossing in the spec's order), not by the last bit: every
    route -- the compiled core, CVODES, scipy, the stepper in double and float -- reports the
    same switches with the right wheel's label, whichever side is perturbed."""
    spec = simulator("paper", "c").spec
    first = {m.name: {c.role: c.label for c in reversed(m.crossings)} for m in spec.modes}
    expected = None
    for route in ADAPTIVE:
        seq = sequence(adaptive_run(sc, route).switches)
        assert len(seq) == 6, (route, seq)
        for frm, _to, reason in seq:
            role = next(c.role for c in spec.mode(frm).crossings if c.label == reason)
            assert reason == first[frm][role], (route, seq)
        expected = expected or seq
        assert seq == expected, route
    for precision in ("double", "float"):
        assert sequence(stepper_run(sc, precision).switches) == expected, precision


def test_tipping_is_reported_on_every_route():
    sc = next(s for s in CORPUS if s.name == "tipping")
    ref = adaptive_run(sc, "c")
    assert ref.status == "tipped" and "N_r" in ref.message and ref.t[-1] < sc.t_end
    assert TippingWarning in _RUNS[(sc.name, "c")][1]
    for route in ("cvodes", "scipy"):
        assert adaptive_run(sc, route).t[-1] == pytest.approx(ref.t[-1], abs=1e-5)
    for precision in ("double", "float"):
        s = stepper_run(sc, precision)
        assert s.status == "tipped" and abs(s.t - ref.t[-1]) < 0.01


# ---- the runtime around the core ------------------------------------------------------------

def test_record_fields_in_c_equal_casadi():
    """The lazily computed fields of a run: the core's C record_fields and the generated
    CasADi outputs give the same numbers."""
    sc = next(s for s in CORPUS if s.name == "stick_slip_cycles")
    r = adaptive_run(sc, "c")
    from wmrgen.sim import core
    from wmrgen.sim.simulator import _fields_casadi, _torques_at
    sim = simulator("paper", "c")
    modes = np.array([sim.spec.names.index(m) for m in r.mode])
    U = _torques_at(sc.torques, r.t, r.x, modes)
    p = sim.model.parameters(**sc.params)
    a = core.load(sim.model).fields(modes, r.x, U, p)
    b = _fields_casadi(sim, modes, r.x, U, p)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)


def test_batch_equals_single_runs():
    sim = simulator("paper", "c")
    rng = np.random.default_rng(0)
    mus = rng.uniform(0.05, 0.3, 12)
    P = np.array([sim.model.parameters(mu=m) for m in mus])
    out = sim.run_batch(P, Sinusoid(4.0), 10.0, threads=2)
    for k, m in enumerate(mus):
        r = sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=m)
        assert out["n_switches"][k] == len(r.switches)
        assert np.allclose(out["x"][k], r.x[-1], rtol=1e-12, atol=1e-12)
        first = next((s.time for s in r.switches if s.from_mode == "noslip"), -1.0)
        assert out["first_slip"][k] == pytest.approx(first, abs=1e-12)
        assert out["work_torque"][k] == pytest.approx(r.work[-1, 0], rel=1e-12, abs=1e-12)
        tim = r.time_in_mode()
        for j, name in enumerate(sim.spec.names):
            assert out["time_in_mode"][k, j] == pytest.approx(tim.get(name, 0.0), abs=1e-9)


def test_forced_initial_mode():
    sim = simulator("paper", "c")
    r = sim.run(torques=(0.0, 0.0), t_end=0.5, mode="slip")
    assert r.mode[0] == "slip"
    for name in r.data.keys():
        assert np.all(np.isfinite(r.data[name])), name
    with pytest.raises(InputError, match="unknown mode"):
        sim.run(torques=(0.0, 0.0), t_end=0.5, mode="skid")


def test_state_feedback_law_falls_back_to_cvodes_with_a_notice():
    sim = Simulator("paper")  # integrator "auto"
    law = Expression(lambda t, x: (1.0 - 0.5 * x[8], 1.0 - 0.5 * x[8]), "speed feedback")
    with pytest.warns(FallbackWarning, match="depends on the state"):
        r = sim.run(torques=law, t_end=1.0)
    assert r.route == "cvodes"
    with pytest.raises(InputError, match="time laws only"):
        simulator("paper", "c").run(torques=law, t_end=1.0)
    r2 = simulator("paper", "scipy").run(torques=law, t_end=1.0)
    assert np.allclose(r2.x[-1], r.x[-1], rtol=1e-6, atol=1e-8)


def test_options_are_checked():
    for bad, match in ((dict(integrator="euler"), "integrator"), (dict(rtol=0.0), "rtol"),
                       (dict(thresholds={"v_stik": 1e-6}), "unknown threshold"),
                       (dict(thresholds={"v_stick": -1.0}), "v_stick"), (dict(max_switches=-1), "max_switches")):
        with pytest.raises(InputError, match=match):
            Simulator("paper", Options(**bad))


def test_thresholds_override_by_name_reaches_the_core():
    """A coarser stick threshold ends a slip episode earlier: the override is used."""
    sc = next(s for s in CORPUS if s.name == "stick_slip_cycles")
    fine = adaptive_run(sc, "c")
    coarse = Simulator("paper", Options(thresholds={"v_stick": 9e-6})).run(
        torques=sc.torques, t_end=sc.t_end, mu=0.1)
    stick = [s.time for s in fine.switches if s.to_mode == "noslip"]
    stick_coarse = [s.time for s in coarse.switches if s.to_mode == "noslip"]
    assert stick_coarse[0] < stick[0]


def test_switch_cap_message_tells_stick_slip_from_chattering():
    sim = Simulator("paper", Options(max_switches=2))
    with pytest.warns(SwitchLimitWarning, match="periodic stick-slip"):
        r = sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=0.1)
    assert r.status == "switch_limit" and len(r.switches) == 2 and r.t[-1] < 10.0


def test_stepper_statuses():
    sim = simulator("paper", "c")
    for precision in ("double", "float"):
        stp = load_stepper(sim.model, precision)
        cfg = stp.config(sim.model.parameters())
        rc, st = stp.init(cfg, np.zeros(13), np.array([3.0, 5.0]))
        assert rc == 0
        name = stp.spec.status_name
        assert name(stp.step(cfg, st, np.array([3.0, 5.0]), 0.0)) == "BAD_INPUT"  # h <= 0
        assert name(stp.step(cfg, st, np.array([math.nan, 5.0]), 1e-3)) == "BAD_INPUT"
        rc, st = stp.init(cfg, np.full(13, math.inf), np.array([3.0, 5.0]))
        assert name(rc) == "BAD_INPUT"
        # a work bound of one sub-step marks a step that needed more as approximate
        cfg1 = stp.config(sim.model.parameters(mu=0.2), max_substeps=1)
        rc, st = stp.init(cfg1, np.zeros(13), np.array([3.0, 5.0]))
        flags = [stp.step(cfg1, st, np.array([3.0, 5.0]), 1e-2) for _ in range(300)]
        assert any(f & stp.spec.approximate for f in flags)


@pytest.mark.parametrize("t_end, dt_output", [(0.005, 0.01), (0.0237, 0.01), (0.03, 0.01), (0.5, 0.07)])
def test_every_route_ends_at_t_end_with_a_sample_there(t_end, dt_output):
    """Off the output grid (0.005 with a 0.01 s grid, 0.0237) and on it (0.03): the last
    sample is at t_end on every route, only once, and the final states agree."""
    finals = {}
    for route in ("c", "cvodes", "scipy"):
        r = Simulator("paper", Options(integrator=route, dt_output=dt_output)).run(torques=(3.0, 5.0), t_end=t_end,
                                                                                  mu=0.3)
        assert r.t[-1] == pytest.approx(t_end, abs=1e-12), (route, r.t[-3:])
        assert np.all(np.diff(r.t) >= 0) and (len(r.t) < 2 or r.t[-2] < t_end - 1e-12), (route, r.t[-3:])
        finals[route] = r.x[-1]
    for route in ("cvodes", "scipy"):
        np.testing.assert_allclose(finals[route], finals["c"], atol=1e-6, rtol=1e-6, err_msg=route)


def test_each_failed_integration_names_its_cause():
    """Too many steps, a step-size underflow and a non-finite state are three statuses of the
    core, each with its own message naming the time, the mode and the step size."""
    from wmrgen.sim.loop import core_failure_message
    from wmrgen.torques import as_torque_law
    with pytest.raises(SimulationError, match=r"in mode noslip: more than max_steps = 3 steps") as e:
        Simulator("paper", Options(integrator="c", max_steps=3)).run(torques=(3.0, 5.0), t_end=1.0)
    assert "underflow" not in str(e.value) and "non-finite" not in str(e.value)
    # an error test no double step can pass: the step shrinks to 10 ulp of t_end and stops there
    with pytest.raises(SimulationError, match=r"in mode noslip: the step size underflowed \(the error test failed "
                                              r"down to h = [0-9.e-]+ s\)") as e:
        Simulator("paper", Options(integrator="c", rtol=1e-17, atol=1e-300)).run(torques=(3.0, 5.0), t_end=1.0)
    assert "max_steps" not in str(e.value)
    # torques of 1e200 N m overflow the work integral (the run's own check refuses such inputs
    # at the start; the core is called directly here)
    sim = simulator("paper", "c")
    o = sim.options
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = sim.core.run(sim.model.parameters(), sim.h, as_torque_law((1e200, -1e200)).profile(),
                           np.zeros(len(sim.model.state_labels)), 1.0, o.rtol, o.atol, o.dt_output, o.event_tol,
                           o.gamma, o.max_switches, o.max_steps)
    assert sim.spec.status_name(run.status) == "NOT_FINITE"
    assert run.summary.fail_index >= 0 and run.summary.h_fail > 0
    labels = (*sim.model.state_labels, "work_torque", "work_friction")
    msg = core_failure_message("NOT_FINITE", run.summary.t_end, "noslip", run.summary.h_fail,
                               run.summary.fail_index, labels, o.max_steps)
    assert f"({labels[run.summary.fail_index]} first)" in msg


@pytest.mark.parametrize("route", ["c", "scipy"])
def test_a_switch_at_a_torque_jump_on_the_grid_shows_each_mode_with_its_torque(route):
    """Step at 0.5 s, on the 0.01 s output grid: the samples there are the old mode with the
    torque before the jump, then the new mode (the switch's second sample and the grid
    sample) with the torque after it (review: the grid sample made the second look like a
    'before' sample)."""
    r = Simulator("paper", Options(integrator=route)).run(torques=Step(0.5, (1.0, 1.0), (40.0, -40.0)), t_end=0.6,
                                                          mu=0.3)
    at = np.nonzero(np.abs(r.t - 0.5) < 1e-12)[0]
    assert len(at) >= 2 and r.mode[at[0]] != r.mode[at[-1]], (r.t[at], r.mode[at])
    u = np.asarray(r.data["u"])
    np.testing.assert_allclose(u[at[0]], [1.0, 1.0])
    for k in at[1:]:
        np.testing.assert_allclose(u[k], [40.0, -40.0], err_msg=f"sample {k} in {r.mode[k]}")


def test_a_run_whose_record_fills_up_runs_again_with_more_room():
    sim = simulator("paper", "c")
    o = sim.options
    law = Step(0.5, (3.0, 5.0), (-6.0, 8.0)).profile()
    args = (sim.model.parameters(mu=0.3), sim.h, law, np.zeros(len(sim.model.state_labels)), 2.0, o.rtol, o.atol,
            o.dt_output, o.event_tol, o.gamma, o.max_switches, o.max_steps)
    ref = sim.core.run(*args)
    small = sim.core.run(*args, capacity=5)  # 5, 20, 80, 320 samples: the fourth has room
    assert len(ref.t) > 80 and sim.spec.status_name(small.status) == sim.spec.status_name(ref.status)
    np.testing.assert_array_equal(small.t, ref.t)
    np.testing.assert_array_equal(small.x, ref.x)


def test_a_completed_run_that_chatters_says_so():
    """Issue 27 item 4: a run made slow by switches that come within a millisecond of each other
    tells the user (a ChatteringWarning and the message), with the count and the modes; a run
    whose stick-slip switches are seconds apart says nothing."""
    from wmrgen.base.errors import ChatteringWarning
    from wmrgen.sim.simulator import CHATTER, CHATTER_NOTICE

    sim = Simulator("paper", Options(max_switches=0))
    with pytest.warns(ChatteringWarning, match=r"chattering: \d+ of \d+ switches .* between noslip and slip"):
        r = sim.run(torques=Sinusoid((4.0, 4.0), 3000.0), t_end=0.2, mu=0.1)  # 477 Hz around the limit
    gaps = np.diff([s.time for s in r.switches])
    assert r.status == "completed" and r.message.startswith("chattering")
    assert (gaps < CHATTER).sum() >= CHATTER_NOTICE
    assert f" {(gaps < CHATTER).sum()} of {len(r.switches)} switches" in r.message
    with warnings.catch_warnings():
        warnings.simplefilter("error", ChatteringWarning)
        calm = sim.run(torques=Sinusoid(4.0), t_end=10.0, mu=0.1)  # stick-slip, switches seconds apart
    assert calm.status == "completed" and len(calm.switches) >= 2 and calm.message == ""


def test_a_structured_stepper_follows_a_parameter_change():
    """A structured core (skid_steer: manifest structured.core_rhs) keeps its mode's solve
    prepared for the parameters: changing cfg.p between steps prepares it again.  One step after
    mu halves, while every wheel slides (no held rows, no drift correction), equals RK4 on the
    CasADi closed form at the new mu (and not at the old one)."""
    from wmrgen.model import Model
    m = Model("skid_steer")
    assert m.manifest["structured"]["core_rhs"] == "structured"
    stp = load_stepper(m, "double")
    p0 = m.parameters()
    p1 = p0.copy()
    for k in m.parameter_targets("mu"):
        p1[k] *= 0.5
    cfg = stp.config(p0)
    u = np.array([40.0, -40.0])  # a spin beyond the cone: every wheel slides
    rc, st = stp.init(cfg, np.zeros(len(m.state_labels)), u)
    assert rc == 0 and stp.spec.names[st.mode] == "slip", stp.spec.names[st.mode]
    h = 1e-3
    for _ in range(50):  # (the spin's start may hit the step's work bound: APPROXIMATE, no switch)
        assert stp.spec.status_name(stp.step(cfg, st, u, h)) == "OK"
    x = np.array(st.x[:])

    def rk4(p):
        f = lambda y: np.asarray(m.rhs("slip", y, u, p), float).ravel()  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    cfg.p[:] = [float(v) for v in p1]
    assert stp.step(cfg, st, u, h) == 0 and stp.spec.names[st.mode] == "slip"  # (a whole RK4 step)
    new, old = np.array(st.x[:]), rk4(p0)
    assert np.max(np.abs(new - rk4(p1))) < 1e-9
    assert np.max(np.abs(new - old)) > 1e-5  # (the stale parameters would be seen)
