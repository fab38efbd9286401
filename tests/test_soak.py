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
