"""wmrgen.ocp friction cones: finite values, gradients and Hessians everywhere (at rest, on the
cone, at random points, every mode, both tractions, both models), and the same feasible set as
the generated rolling test (the margins the hybrid simulator switches on)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import wmrgen
from wmrgen.ocp import export_model

VARIANTS = [("noslip", "coulomb"), ("slip", "coulomb"), ("slip", "smooth"), ("slip_r", "coulomb"),
            ("slip_l", "coulomb")]
MODELS = ["paper", "unequal_wheels"]


def derivatives(om):
    """(x, u, p, lat) -> values, Jacobian, and the Hessian of every row, w.r.t. (x, u, lat)."""
    rows = ca.vertcat(om.cone_sq_expr, om.cone_margin_expr, om.lat_balance_expr)
    w = ca.vertcat(om.x, om.u, om.lat)
    hess = [ca.hessian(rows[i], w)[0] for i in range(rows.numel())]
    return ca.Function("d", [om.x, om.u, om.p, om.lat], [rows, ca.jacobian(rows, w), *hess])


def all_finite(values):
    return all(np.all(np.isfinite(np.array(v))) for v in values)


def on_cone(om, x, u0, p, lat0, wheel):
    """Scale the torques (and the lateral split) so that `wheel`'s cone_sq is 0 (bisection)."""
    f = om.friction_cones()
    k = om.cone_labels.index(f"cone_{wheel}")

    def g(s):
        return float(np.array(f(x, s * u0, p, s * lat0)[0]).ravel()[k])

    lo, hi = 0.0, 1.0
    while g(hi) > 0:
        hi *= 2
        assert hi < 1e6
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
    return hi * u0, hi * lat0


@pytest.mark.parametrize("model_name", MODELS)
@pytest.mark.parametrize("mode, traction", VARIANTS)
def test_cones_are_smooth_everywhere(model_name, mode, traction):
    m = wmrgen.Model(model_name)
    om = export_model(m, mode=mode, traction=traction, eps=0.05)
    nx, nu, nl = om.x.numel(), om.u.numel(), om.lat.numel()
    assert om.cone_labels == [f"cone_{w}" for w in m.manifest["wheels"]]
    assert om.cone_rolling == tuple(w in m.manifest["modes"][mode]["rolling"] for w in m.manifest["wheels"])
    # a free lateral split exactly when an axle has two rolling wheels (both models: one axle)
    assert nl == (2 if mode == "noslip" else 0) and om.lat_balance_expr.numel() == (1 if nl else 0)
    d = derivatives(om)
    p = om.p_default.copy()
    p[[i for i, n in enumerate(om.p_labels) if n.startswith("mu")]] = 0.15
    rng = np.random.default_rng(7)
    # at rest
    rest = d(np.zeros(nx), np.zeros(nu), p, np.zeros(nl))
    assert all_finite(rest), "non-finite cone derivatives at rest"
    limits = om.cone_scale(p)
    np.testing.assert_allclose(np.array(rest[0]).ravel()[: len(limits)], limits ** 2, rtol=1e-12)
    # random points (the lateral split too)
    for _ in range(15):
        x, u = rng.normal(size=nx), rng.normal(size=nu) * 3
        lat = rng.normal(size=nl) * 20
        assert all_finite(d(x, u, p, lat)), (x, u, lat)
    # on the cone of each rolling wheel (where the generated margin_lateral turns NaN)
    for w, rolling in zip(m.manifest["wheels"], om.cone_rolling):
        if not rolling:
            continue
        x = rng.normal(size=nx) * 0.5
        lat0 = np.full(nl, 10.0)
        u, lat = on_cone(om, x, np.array([3.0, -2.0]), p, lat0, w)
        vals = d(x, u, p, lat)
        assert all_finite(vals)
        k = om.cone_labels.index(f"cone_{w}")
        lim = float(np.array(om.friction_cones()(x, u, p, lat)[4]).ravel()[k])
        assert abs(float(np.array(vals[0]).ravel()[k])) < 1e-9 * lim ** 2
        # on the cone the C^2 margin is -(delta^2 / (2 mu N)) to first order: conservative, tiny
        margin = float(np.array(vals[0]).ravel()[len(om.cone_labels) + k])
        assert -om.cone_delta ** 2 / lim < margin < 0


@pytest.mark.parametrize("model_name", MODELS)
def test_margin_implies_cone(model_name):
    om = export_model(model_name, mode="noslip", cone_delta=0.5)
    f = om.friction_cones()
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for _ in range(300):
        x, u, lat = rng.normal(size=om.x.numel()), rng.normal(size=2) * 8, rng.normal(size=2) * 150
        sq, margin, _, load, lim = (np.array(v).ravel() for v in f(x, u, om.p_default, lat))
        force = np.sqrt(np.maximum(lim ** 2 - sq, 0))
        for k in range(2):
            if margin[k] >= 0:
                assert sq[k] >= 0 and load[k] > 0
            # the margin is mu N - |F| within delta
            assert abs(margin[k] - (lim[k] - force[k])) <= om.cone_delta + 1e-12
            seen[bool(margin[k] >= 0)] += 1
    assert seen[True] > 20 and seen[False] > 20  # both sides of the cone were sampled


@pytest.mark.parametrize("model_name", MODELS)
def test_some_split_fits_iff_the_generated_margins_allow_rolling(model_name):
    """The smooth cones with a free split describe the feasible set of the generated rolling
    test: margin_lon_r, margin_lon_l, margin_lateral >= 0 iff some split keeps both wheels in
    their cones.  The generated split (capacity-proportional, in the traction output) is one
    such split whenever any exists."""
    m = wmrgen.Model(model_name)
    om = export_model(m, mode="noslip")
    f, out, guess = om.friction_cones(), om.outputs(), om.lat_guess()
    labels = m.labels("noslip_outputs", "guard")
    tl = m.labels("noslip_outputs", "traction")
    p = m.parameters(mu=0.2)
    rng = np.random.default_rng(11)
    grid = np.linspace(-1.0, 1.0, 4001)
    fmap = f.map(len(grid))
    counts = {True: 0, False: 0}
    for _ in range(120):
        x, u = rng.normal(size=om.x.numel()) * 1.5, rng.normal(size=2) * 3
        o = out(x=x, u=u, p=p)
        g = dict(zip(labels, np.array(o["guard"]).ravel()))
        rolls = min(g["margin_lon_r"], g["margin_lon_l"], g["margin_lateral"]) >= 0
        total = float(np.array(o["contact_force"]).ravel()[m.manifest["contact_rows"].index("lat_axle")])
        # lat_guess splits the total (the balance holds)
        lg = np.array(guess(x, u, p)).ravel()
        assert np.array(f(x, u, p, lg)[2]).ravel()[0] == pytest.approx(0.0, abs=1e-9 * (1 + abs(total)))
        # the best split on a fine grid of lat_r (lat_l = total - lat_r)
        lim = np.array(f(x, u, p, lg)[4]).ravel()
        span = lim.max() + abs(total)
        s = grid * span
        sq = np.array(fmap(x, u, p, np.vstack([s, total - s]))[0])
        best = float(np.max(np.minimum(sq[0] / lim[0] ** 2, sq[1] / lim[1] ** 2)))
        if abs(best) < 1e-4:
            continue  # on the boundary within the grid's resolution
        assert (best > 0) == rolls, (g, best)
        if rolls:
            tr = np.array(o["traction"]).ravel()
            split = [tr[tl.index("F_LaR")], tr[tl.index("F_LaL")]]
            assert np.all(np.array(f(x, u, p, split)[0]).ravel() >= -1e-9 * lim ** 2)
        counts[rolls] += 1
    assert counts[True] > 10 and counts[False] > 10
