"""The seeded random soak (tests/soak.py) in CI: a few hundred scenarios over every shipped
model, each checked for the invariants of issue 27 -- every run ends at t_end (or stops for a
reason it names), no non-finite sample, no positive work of the ground forces (1e-9 W), no
drift of a held row (1e-8 m/s) -- and the fallback routes agree with the compiled core's
final state on the paper model's scenarios.  benchmarks/bench_soak.py runs thousands."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from wmrgen import Options, Simulator

from .conftest import GENERATED
from .soak import check, scenario

# scenarios per model on the compiled core (seeds 0 .. n-1)
RUNS = {"paper": 120, "castor": 20, "payload": 20, "slope": 20, "combined": 20, "coulomb_static": 20,
        "dc_motor": 20, "unequal_wheels": 20, "magic": 10, "smooth": 10, "skid_steer": 8}
ROUTE_SEEDS = range(8)  # paper scenarios also run on the fallback routes


def _run(sim, sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # plausibility notes of random inputs; the invariants decide
        return sim.run(x0=sc.x0, torques=sc.torques, t_end=sc.t_end, **sc.params)


@pytest.mark.parametrize("model", sorted(RUNS))
def test_seeded_soak_keeps_the_invariants(model):
    sim = Simulator(GENERATED / model, Options(integrator="c"))
    failures = []
    for seed in range(RUNS[model]):
        sc = scenario(seed, sim.model)
        v = check(_run(sim, sc), sc, sim.model)
        if not v.ok:
            failures.append((seed, sc.start, v.problems))
    assert not failures, failures


@pytest.mark.parametrize("route", ["cvodes", "scipy"])
def test_seeded_soak_routes_agree(route):
    c = Simulator(GENERATED / "paper", Options(integrator="c"))
    other = Simulator(GENERATED / "paper", Options(integrator=route))
    for seed in ROUTE_SEEDS:
        sc = scenario(seed, c.model)
        a, b = _run(c, sc), _run(other, sc)
        v = check(b, sc, other.model)
        assert v.ok, (route, seed, v.problems)
        assert b.status == a.status and b.t[-1] == pytest.approx(a.t[-1], abs=1e-12)
        assert [s.to_mode for s in b.switches] == [s.to_mode for s in a.switches], (route, seed)
        np.testing.assert_allclose(b.x[-1], a.x[-1], atol=2e-5, rtol=1e-5, err_msg=f"{route} seed {seed}")


def test_the_scenarios_are_a_pure_function_of_the_seed():
    sim = Simulator(GENERATED / "castor", Options(integrator="c"))
    a, b, c = scenario(3, sim.model), scenario(3, sim.model), scenario(4, sim.model)
    assert (a.mu, a.t_end, a.start, a.torques.profile()) == (b.mu, b.t_end, b.start, b.torques.profile())
    np.testing.assert_array_equal(a.x0, b.x0)
    assert (a.mu, a.t_end) != (c.mu, c.t_end)
    starts = {scenario(s, sim.model).start for s in range(30)}
    assert starts == {"rest", "spin", "skid"}


@pytest.mark.parametrize("route", ["c", "cvodes"])
def test_a_wheel_that_cannot_roll_yet_rolls_once_rolling_fits(route):
    """Castor seed 47 (a spinning start at mu 0.29): at t = 1.2745 s the right wheel's slip falls
    below v_stick while rolling would still need 0.2 % more than its friction limit, so select
    keeps `slip`.  Its slip then lingers at 1e-8 m/s instead of passing through zero, and the
    rolling mode fits a fraction of a millisecond later.  The crossing used to be disarmed
    there for good: the compiled core crawled through 10 million steps of 1e-8 s to
    MAX_STEPS and CVODES did not finish in 600 s.  Now the lingering crossing asks select
    again after every step, and the wheel rolls."""
    sim = Simulator(GENERATED / "castor", Options(integrator=route))
    sc = scenario(47, sim.model)
    r = _run(sim, sc)
    v = check(r, sc, sim.model)
    assert v.ok, v.problems
    regrip = [s for s in r.switches if s.from_mode == "slip" and s.to_mode == "slip_l" and 1.27 < s.time < 1.28]
    assert len(regrip) == 1, r.switches
    assert r.stats.get("steps", 0) < 100_000
    # rolling fits where it was taken: the right wheel's stick force is inside its friction limit
    m, s = sim.model, regrip[0]
    k = int(np.searchsorted(r.t, s.time))
    while r.mode[k] != "slip_l":
        k += 1
    out = m.function("slip_l_outputs").call({"x": r.x[k], "u": r.u[k], "p": list(r.parameters.values())})
    friction = dict(zip(m.labels("slip_l_outputs", "friction"), np.array(out["friction"]).ravel()))
    demand_r, limit_r = friction["demand_r"], friction["limit_r"]
    assert demand_r < limit_r
    # and the two routes end in the same state
    if route == "cvodes":
        c = _run(Simulator(GENERATED / "castor", Options(integrator="c")), sc)
        np.testing.assert_allclose(r.x[-1], c.x[-1], atol=2e-5, rtol=1e-5)
