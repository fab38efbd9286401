"""The Python routes watch a batch of pieces at once (Loop._points: mapped calls of the
generated crossing, slip and first_crossing functions).  It must give, point by point,
what the one-point protocol (Loop._watch) gives with the crossings armed as the
point-by-point loop arms them: at each piece's end, what is > 0 there."""

from __future__ import annotations

import numpy as np
import pytest

import wmrgen
from wmrgen.sim.loop import Loop, Piece
from wmrgen.sim.options import Options


def _loop(model: str, mu: float, dt: float):
    sim = wmrgen.Simulator(model, Options(integrator="cvodes"))
    p = sim.model.parameters(mu=mu)
    law = wmrgen.Sinusoid(4.0)
    ufun = law.function(len(sim.model.state_labels))
    u = lambda t, x: np.array(ufun(t, x)).ravel()  # noqa: E731
    loop = Loop(sim.hybrid, p, sim.h, u, None, [], dt, 1e-10, 1000, u_function=ufun)
    return sim, loop


def _pieces(rng, nx: int, t0: float, lengths) -> list[Piece]:
    """Consecutive pieces with straight-line states between random end points (at(t) is any
    state function: the protocol only evaluates it)."""
    out, t, y = [], t0, rng.normal(size=nx + 2)
    for h in lengths:
        y1 = y + rng.normal(size=nx + 2) * 0.5

        def at(tq, ta=t, tb=t + h, ya=y, yb=y1):
            return ya + (yb - ya) * (tq - ta) / (tb - ta)
        out.append(Piece(t, y, t + h, y1, at))
        t, y = t + h, y1
    return out


@pytest.mark.parametrize("model", ["paper", "castor"])
def test_batched_watch_equals_the_point_by_point_protocol(model, rng):
    sim, loop = _loop(model, 0.1, 0.01)
    nx = len(sim.model.state_labels)
    checked = {"sliding": 0, "rolling": 0, "armed_later": 0}
    for mode, m in enumerate(sim.spec.modes):
        for _ in range(6):
            # pieces of one grid interval and pieces spanning several grid samples
            pieces = _pieces(rng, nx, 0.0, rng.choice([0.01, 0.025, 0.004], size=int(rng.integers(1, 9))))
            armed0 = rng.integers(0, 2, size=len(m.crossings)).astype(bool)
            s0s, points = loop._points(mode, pieces, armed0, 1)
            armed, k_grid = armed0.copy(), 1
            for piece, s0, at in zip(pieces, s0s, points):
                want_s0 = sim.hybrid.slips(piece.y0[:nx], loop.p) if m.sliding else None
                assert (s0 is None) == (want_s0 is None) and (s0 is None or np.array_equal(s0, want_s0))
                for tp, yp, on_grid, v, k, c in at:
                    wv, wk, wc, _ = loop._watch(mode, tp, yp, armed, want_s0)
                    assert (v, k) == (wv, wk) and np.array_equal(c, wc), (m.name, tp)
                    if on_grid:
                        assert tp == k_grid * loop.dt
                        k_grid += 1
                new = armed | (at[-1][5] > 0)
                checked["armed_later"] += int((new != armed).any())
                armed = new
                if abs(piece.t1 - k_grid * loop.dt) <= 1e-12 * max(1.0, abs(piece.t1)):
                    k_grid += 1
            checked["sliding" if m.sliding else "rolling"] += 1
    # the comparison covered both kinds of modes and crossings armed inside a batch
    assert checked["sliding"] and checked["rolling"] and checked["armed_later"], checked
