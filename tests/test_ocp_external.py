"""wmrgen.ocp.build_external: CasADi's own codegen of generated and exported functions, compiled,
loads with casadi.external, and agrees with the .casadi functions in values and Jacobians."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import InputError
from wmrgen.ocp import build_external, export_model

pytestmark = pytest.mark.compiler


def random_inputs(f, rng):
    return [rng.normal(size=f.sparsity_in(i).shape) for i in range(f.n_in())]


def test_external_matches_casadi_functions(tmp_path):
    m = wmrgen.Model("paper")
    om = export_model(m, mode="noslip")
    cones = om.friction_cones()
    names = ["noslip_rhs", "noslip_outputs", "slip_rhs", "velocity_reset"]
    lib = build_external(m, functions=[*names, cones], out_dir=tmp_path, flags=("-O0",))
    assert lib.is_file() and lib.suffix == ".so"
    # the same code is not rebuilt
    assert build_external(m, functions=[*names, cones], out_dir=tmp_path, flags=("-O0",)) == lib
    rng = np.random.default_rng(1)
    for ref in [m.function(n) for n in names] + [cones]:
        ext = ca.external(ref.name(), str(lib))
        # same signature, names included
        assert ext.name_in() == ref.name_in() and ext.name_out() == ref.name_out()
        assert [ext.sparsity_in(i).shape for i in range(ext.n_in())] == \
               [ref.sparsity_in(i).shape for i in range(ref.n_in())]
        for _ in range(5):
            args = random_inputs(ref, rng)
            for a, b in zip(ext(*args) if ext.n_out() > 1 else [ext(*args)],
                            ref(*args) if ref.n_out() > 1 else [ref(*args)]):
                np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-13, atol=1e-13)
        # Jacobians through the external (its generated jac_<name>) equal CasADi's AD of the .casadi
        syms = [ca.MX.sym(f"a{i}", *ref.sparsity_in(i).shape) for i in range(ref.n_in())]
        oe, orf = ext.call(syms), ref.call(syms)
        wrt = ca.vertcat(*[ca.vec(s) for s in syms])
        je = ca.Function("je", syms, [ca.jacobian(ca.vertcat(*[ca.vec(o) for o in oe]), wrt)])
        jr = ca.Function("jr", syms, [ca.jacobian(ca.vertcat(*[ca.vec(o) for o in orf]), wrt)])
        for _ in range(3):
            args = random_inputs(ref, rng)
            np.testing.assert_allclose(np.array(je(*args)), np.array(jr(*args)), rtol=1e-11, atol=1e-11)


def test_external_jacobian_is_not_finite_differences(tmp_path):
    m = wmrgen.Model("paper")
    lib = build_external(m, functions=["noslip_rhs"], out_dir=tmp_path, derivatives=0, flags=("-O0",))
    ext = ca.external("noslip_rhs", str(lib), {"enable_fd": False})
    x = ca.MX.sym("x", 13)
    with pytest.raises(RuntimeError):  # without jac_noslip_rhs in the library there is no derivative
        ca.Function("j", [x], [ca.jacobian(ext(x, np.ones(2), m.parameters()), x)])(np.zeros(13))


def test_build_external_rejects_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="no generated function 'nonsense'"):
        build_external("paper", functions=["nonsense"], out_dir=tmp_path)
    with pytest.raises(InputError, match="derivatives"):
        build_external("paper", functions=["noslip_rhs"], out_dir=tmp_path, derivatives=3)
    with pytest.raises(InputError, match="functions"):
        build_external("paper", functions=[3.0], out_dir=tmp_path)
    with pytest.raises(InputError, match="twice"):
        build_external("paper", functions=["noslip_rhs", "noslip_rhs"], out_dir=tmp_path)
