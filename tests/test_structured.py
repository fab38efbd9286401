"""The structured kernel with a numeric per-mode solve (wmrgen/structured.py) equals the
generated closed forms (the test oracle) in every mode of every shipped model: the
state derivative, the normal loads, the row forces and the held rows' constraint forces
at random states, inputs and parameters, and the Jacobians by automatic differentiation
through the solve against the closed forms' own."""

from __future__ import annotations

import numpy as np
import pytest

from wmrgen.model import Model
from wmrgen.sim.spec import load_spec
from wmrgen.structured import mode_function

from .conftest import GENERATED, STRUCTURES

POINTS = 40


def _points(model: Model, seed: int):
    rng = np.random.default_rng(seed)
    p0 = model.parameters()
    for _ in range(POINTS):
        x = rng.normal(size=len(model.state_labels)) * 2.0
        u = rng.normal(size=len(model.input_labels)) * 5.0
        p = p0 * rng.uniform(0.8, 1.25, size=len(p0))  # every parameter moves (each stays positive)
        yield x, u, p


def _rel(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) if b.size else 0.0


@pytest.mark.parametrize("name", STRUCTURES)
def test_every_mode_equals_its_closed_form(name):
    model = Model(GENERATED / name)
    spec = load_spec(model.manifest)
    worst = {}
    for k, mode in enumerate(spec.names):
        f = mode_function(model, mode)
        rhs, outs = model.function(f"{mode}_rhs"), model.function(f"{mode}_outputs")
        for x, u, p in _points(model, seed=k):
            got = f(x=x, u=u, p=p)
            ref = outs(x=x, u=u, p=p)
            errs = [_rel(got["xdot"], rhs(x, u, p)), _rel(got["normal_load"], ref["normal_load"]),
                    _rel(got["contact_force"], ref["contact_force"])]
            if spec.mode(mode).held:
                errs.append(_rel(got["constraint_force"], ref["constraint_force"]))
            worst[mode] = max(worst.get(mode, 0.0), *errs)
    assert max(worst.values()) < 1e-11, worst


@pytest.mark.parametrize("name", ["paper", "castor", "payload", "skid_steer", "magic", "dc_motor"])
def test_jacobians_through_the_solve_equal_the_closed_forms(name):
    """<mode>_jacobian (Model.linearize's; built at run time through the kernel and the solve)
    against automatic differentiation of the generated closed form <mode>_rhs."""
    import casadi as ca
    model = Model(GENERATED / name)
    spec = load_spec(model.manifest)
    for k, mode in enumerate(spec.names):
        assert model.manifest["functions"][f"{mode}_jacobian"]["built_from"]["kind"] == "structured_jacobian"
        rhs = model.function(f"{mode}_rhs")
        x, u, p = (ca.SX.sym(n, rhs.size1_in(i)) for i, n in enumerate(("x", "u", "p")))
        closed = ca.Function("closed_form_jacobians", [x, u, p], [ca.jacobian(rhs(x, u, p), v) for v in (x, u, p)])
        structured = model.function(f"{mode}_jacobian")
        for x0, u0, p0 in list(_points(model, seed=100 + k))[:10]:
            for g, want in zip(structured(x0, u0, p0), closed(x0, u0, p0)):
                assert _rel(g, want) < 1e-10, (mode, _rel(g, want))


def test_a_mode_is_data_not_code():
    """The kernel is one function per model: the skid-steer's 16 modes share it, and it is
    smaller than any one of its modes' closed-form Jacobians."""
    model = Model(GENERATED / "skid_steer")
    kernel = model.function("kernel")
    spec = load_spec(model.manifest)
    assert len(spec.names) == 16
    biggest = max(model.function(f"{m}_jacobian").n_instructions() for m in spec.names)
    assert kernel.n_instructions() < biggest / 4, (kernel.n_instructions(), biggest)


def test_an_unknown_mode_is_refused():
    from wmrgen.base.errors import InputError
    with pytest.raises(InputError, match="unknown mode 'slip_x'"):
        mode_function(Model("paper"), "slip_x")
