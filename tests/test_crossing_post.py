"""<mode>_crossing_post(x, u, p, h, normal_load, contact_force): a mode's crossing values and
wheel forces from its normal loads and row forces given as inputs (derive/hybrid/functions.py)
equal the closed form's <mode>_crossing(x, u, p, h) in every mode of every shipped model, with
N and Lambda from the mode's closed form (<mode>_outputs) and from the structured kernel's
numeric solve (wmrgen/structured.py); and they hold no solve (a fraction of the closed form's C)."""

from __future__ import annotations

import numpy as np
import pytest

from wmrgen.model import Model
from wmrgen.sim.spec import load_spec
from wmrgen.structured import mode_function

from .conftest import GENERATED, STRUCTURES
from .test_structured import _points, _rel


@pytest.mark.parametrize("name", STRUCTURES)
def test_crossing_post_equals_the_closed_form(name):
    model = Model(GENERATED / name)
    spec = load_spec(model.manifest)
    hs = [np.array(spec.h(kind)) for kind in ("adaptive", "fixed_step")]
    worst_closed, worst_structured, n = {}, {}, {}
    for k, mode in enumerate(spec.names):
        cross, post = model.function(f"{mode}_crossing"), model.function(f"{mode}_crossing_post")
        outs, solve = model.function(f"{mode}_outputs"), mode_function(model, mode)
        for i, (x, u, p) in enumerate(_points(model, seed=200 + k)):
            h = hs[i % 2]
            want = cross(x=x, u=u, p=p, h=h)
            ref, sol = outs(x=x, u=u, p=p), solve(x=x, u=u, p=p)
            for N, Lam, worst in ((ref["normal_load"], ref["contact_force"], worst_closed),
                                  (sol["normal_load"], sol["contact_force"], worst_structured)):
                got = post(x=x, u=u, p=p, h=h, normal_load=N, contact_force=Lam)
                err = max(_rel(got[o], want[o]) for o in ("crossing", "wheel_force"))
                worst[mode] = max(worst.get(mode, 0.0), err)
            n[mode] = n.get(mode, 0) + 1
    assert min(n.values()) >= 30 and set(n) == set(spec.names)
    assert max(worst_closed.values()) < 1e-12, worst_closed
    assert max(worst_structured.values()) < 1e-10, worst_structured


@pytest.mark.parametrize("name", STRUCTURES)
def test_crossing_post_takes_the_solves_outputs(name):
    """Its loads and row forces are the structured solve's outputs (the sizes of
    <mode>_outputs' normal_load and contact_force), it goes to C, and it holds no solve: its C
    does a fraction of the closed form's operations."""
    model = Model(GENERATED / name)
    man = model.manifest
    spec = load_spec(man)
    ops_closed, ops_post = 0, 0
    for mode in spec.names:
        post, outs = model.function(f"{mode}_crossing_post"), model.function(f"{mode}_outputs")
        assert post.name_in() == ["x", "u", "p", "h", "normal_load", "contact_force"]
        for o in ("normal_load", "contact_force"):
            assert post.size1_in(post.index_in(o)) == outs.size1_out(outs.index_out(o)), (mode, o)
        sig, closed = man["c_functions"][f"{mode}_crossing_post"], man["c_functions"][f"{mode}_crossing"]
        assert sig["reference"] == {o: [f"{mode}_crossing_post", o] for o in ("crossing", "wheel_force")}
        assert [o for o, _, _ in sig["outputs"]] == [o for o, _, _ in closed["outputs"]]
        labels = {o["name"]: o["labels"] for o in man["functions"][f"{mode}_crossing_post"]["outputs"]}
        assert labels == {o["name"]: o["labels"] for o in man["functions"][f"{mode}_crossing"]["outputs"]}
        ops_closed += closed["operations_double"]
        ops_post += sig["operations_double"]
    assert ops_post < ops_closed / 2, (ops_post, ops_closed)
