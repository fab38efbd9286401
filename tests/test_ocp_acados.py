"""The acados-style export follows acados' AcadosModel conventions (acados_template/acados_model.py:
attribute names, CasADi symbols that are valid inputs, column vectors, xdot shaped like x,
f_impl_expr(xdot, x, u, z, p) with nx + nz rows and xdot - f_expl_expr on the first nx,
constraint expressions in x, u, z, p only, a model name that is a C identifier).  acados itself
is not installable from the package index here, so its make_consistent checks are restated."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import wmrgen
from wmrgen.ocp import ACADOS_FIELDS, export_model

# the AcadosModel attributes of acados_template (0.4-0.5) that an export may set
ACADOS_MODEL_ATTRIBUTES = {
    "name", "x", "xdot", "u", "z", "p", "t", "p_global", "f_impl_expr", "f_expl_expr", "disc_dyn_expr",
    "dyn_ext_fun_type", "con_h_expr_0", "con_phi_expr_0", "con_r_expr_0", "con_r_in_phi_0", "con_h_expr",
    "con_phi_expr", "con_r_expr", "con_r_in_phi", "con_h_expr_e", "con_phi_expr_e", "con_r_expr_e",
    "con_r_in_phi_e", "cost_y_expr", "cost_y_expr_e", "cost_y_expr_0", "cost_expr_ext_cost",
    "cost_expr_ext_cost_e", "cost_expr_ext_cost_0", "x_labels", "u_labels", "t_label"}

VARIANTS = [("noslip", "coulomb"), ("slip", "coulomb"), ("slip", "smooth"), ("slip_r", "coulomb"),
            ("slip_l", "coulomb")]


def depends_only_on(expr, symbols):
    """expr is a function of `symbols` alone (Function() refuses free symbols)."""
    try:
        ca.Function("f", list(symbols), [expr])
    except RuntimeError:
        return False
    return True


@pytest.mark.parametrize("model_name", ["paper", "unequal_wheels"])
@pytest.mark.parametrize("mode, traction", VARIANTS)
@pytest.mark.parametrize("cones", [False, True])
def test_acados_model_conventions(model_name, mode, traction, cones):
    m = wmrgen.Model(model_name)
    om = export_model(m, mode=mode, traction=traction)
    fields = om.acados_fields(cones=cones)
    assert set(fields) == set(ACADOS_FIELDS) and set(fields) <= ACADOS_MODEL_ATTRIBUTES
    name = fields["name"]
    assert isinstance(name, str) and name.isidentifier() and name.isascii()
    x, xdot, u, z, p = (fields[k] for k in ("x", "xdot", "u", "z", "p"))
    for key, sym in (("x", x), ("xdot", xdot), ("u", u), ("z", z), ("p", p)):
        assert isinstance(sym, ca.SX), key
        assert sym.is_valid_input(), key
        assert sym.size2() == 1 or sym.numel() == 0, key  # column vectors (acados: is_column)
    nx, nz = x.numel(), z.numel()
    assert xdot.shape == x.shape and nx == len(m.state_labels)
    assert fields["f_expl_expr"].shape == (nx, 1)
    assert fields["f_impl_expr"].shape == (nx + nz, 1)
    assert len(fields["x_labels"]) == nx and len(fields["u_labels"]) == u.numel()
    # which symbols each expression may use
    assert depends_only_on(fields["f_expl_expr"], [x, u, p])
    assert depends_only_on(fields["f_impl_expr"], [xdot, x, u, z, p])
    # f_impl = xdot - f_expl on the first nx rows, identically
    diff = ca.simplify(fields["f_impl_expr"][:nx] - (xdot - fields["f_expl_expr"]))
    assert all(diff[i].is_zero() for i in range(nx))
    # index 1: d f_impl / d (xdot, z) is invertible (what acados' implicit integrators need)
    J = ca.Function("J", [xdot, x, u, z, p], [ca.jacobian(fields["f_impl_expr"], ca.vertcat(xdot, z))])
    rng = np.random.default_rng(5)
    Jv = np.array(J(rng.normal(size=nx), rng.normal(size=nx), rng.normal(size=u.numel()), rng.normal(size=nz),
                    om.p_default))
    assert np.linalg.matrix_rank(Jv) == nx + nz
    h = fields["con_h_expr"]
    rolling = sum(om.cone_rolling)
    if cones and rolling:
        lh, uh = om.con_h_bounds()
        assert h.shape == (rolling + om.lat_balance_expr.numel(), 1) and lh.shape == uh.shape == (h.numel(),)
        assert depends_only_on(h, [x, u, z, p])
        # u = (torques, free lateral forces)
        assert u.numel() == len(m.input_labels) + om.lat.numel()
        assert fields["u_labels"] == list(m.input_labels) + om.lat_labels
    else:
        assert h is None
        assert u.numel() == len(m.input_labels)
