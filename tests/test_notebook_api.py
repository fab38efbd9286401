"""The helpers the notebooks added to the API: piecewise-constant torques
(wmrgen.piecewise), the EKF's sensor model and filter (wmrgen.estimation), and
building/calling the generated C (wmrgen.cbuild)."""

from __future__ import annotations

import numpy as np
import pytest

import wmrgen
from wmrgen import cbuild
from wmrgen.base.errors import InputError
from wmrgen.estimation import measurement, resample, sensor_values


def test_piecewise_constant_levels_and_layouts():
    law = wmrgen.PiecewiseConstant([0.0, 1.0, 3.0], [[1.0, 2.0], [3.0, 4.0]])
    x = np.zeros(13)
    for t, want in ((-1.0, (1, 2)), (0.0, (1, 2)), (0.999, (1, 2)), (1.0, (3, 4)), (2.9, (3, 4)), (3.0, (0, 0))):
        np.testing.assert_array_equal(law(t, x), want)
    held = wmrgen.PiecewiseConstant([0, 1, 2, 3], np.array([[1, 2, 3], [4, 5, 6]]), after="last", before=(9, 9))
    np.testing.assert_array_equal(held(-0.5, x), (9, 9))
    np.testing.assert_array_equal(held(1.5, x), (2, 5))  # a (2, N) array is read per row
    np.testing.assert_array_equal(held(7.0, x), (3, 6))
    assert law.key() != held.key() and law.key() == wmrgen.PiecewiseConstant([0, 1, 3], [[1, 2], [3, 4]]).key()
    for times, values in (([0.0], [[1, 2]]), ([0, 1, 1], [[1, 2], [3, 4]]), ([0, 1], [[1, 2], [3, 4]]),
                          ([0, 1], [[np.nan, 0]])):
        with pytest.raises(InputError):
            wmrgen.PiecewiseConstant(times, values)


def test_piecewise_constant_replays_in_the_simulator():
    # constant 2 N m on both wheels for 1 s, then nothing: the same as a Constant law up to 1 s
    law = wmrgen.PiecewiseConstant([0.0, 0.5, 1.0], [[2.0, 2.0], [2.0, 2.0]])
    sim = wmrgen.Simulator("paper")
    a = sim.run(torques=law, t_end=1.5)
    b = sim.run(torques=(2.0, 2.0), t_end=1.0)
    np.testing.assert_allclose(np.interp(1.0, a.t, a.x[:, 0]), b.x[-1, 0], rtol=1e-6)
    assert a.u[-1].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("mode", wmrgen.MODES)
def test_measurement_jacobians_match_finite_differences(mode, rng):
    m = wmrgen.Model("paper")
    p = m.parameters(mu=0.4)
    x = np.r_[rng.normal(size=8), 0.6, -0.2, 0.4, 7.0, 5.0]
    u = np.array([1.5, -0.7])
    y, Hx, Hp = measurement(m, mode, x, u, p, jacobians=True)
    np.testing.assert_allclose(y, measurement(m, mode, x, u, p))
    h = 1e-6
    Hx_fd = np.column_stack([(measurement(m, mode, x + h * e, u, p) - measurement(m, mode, x - h * e, u, p)) / (2 * h)
                             for e in np.eye(13)])
    k = m.parameter_names.index("mu")
    e = np.zeros(len(p))
    e[k] = h
    Hmu_fd = (measurement(m, mode, x, u, p + e) - measurement(m, mode, x, u, p - e)) / (2 * h)
    np.testing.assert_allclose(Hx, Hx_fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(Hp[:, k], Hmu_fd, rtol=1e-5, atol=1e-6)
    if mode == "noslip":
        assert np.all(Hp[:, k] == 0)  # rolling: the sensors carry no information on mu


def test_ekf_learns_mu_while_sliding_and_not_while_rolling():
    m = wmrgen.Model("paper")
    p_true = m.parameters(mu=0.1)
    run = wmrgen.Simulator(m).run(torques=wmrgen.Sinusoid(4.0, 1.0), t_end=2.0, p=p_true)  # rolls, then slides
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)
    truth = resample(m, run, t, p_true)
    y = sensor_values(m, truth)
    ekf = wmrgen.SlipEKF(m, m.parameters(mu=0.4), np.zeros(13), np.full(13, 1e-6), 0.2 ** 2,
                         q_state=np.r_[np.full(8, 1e-8), np.full(5, 1e-3)], q_param=1e-4,
                         r=np.array([0.05, 0.05, 0.01, 0.05, 0.05]) ** 2)
    first_slide = t[np.argmax(truth.mode != "noslip")]
    for k in range(1, len(t)):
        ekf.step(truth.u[k - 1], y[k], 0.01)
        if t[k] < first_slide - 0.02:
            assert ekf.parameters[7] == pytest.approx(0.4)  # nothing to learn while rolling
    assert ekf.parameters[7] == pytest.approx(0.1, abs=0.01)
    assert ekf.mode != "noslip"


@pytest.mark.compiler
def test_cbuild_calls_the_generated_c(tmp_path, rng):
    m = wmrgen.Model("paper")
    lib = cbuild.load(m, "double", tmp_path)
    p = m.parameters()
    for _ in range(5):
        x, u = rng.normal(size=13), rng.normal(size=2)
        np.testing.assert_allclose(lib("noslip_rhs", x=x, u=u, p=p)["xdot"], m.rhs("noslip", x, u, p),
                                   rtol=1e-12, atol=1e-12)
        o = lib("slip_outputs", x=x, u=u, p=p)
        np.testing.assert_allclose(o["normal_load"], m.outputs("slip", x, u, p)["normal_load"], rtol=1e-12,
                                   atol=1e-10)
    with pytest.raises(InputError, match="no C function"):
        lib("no_such_function", x=x)
    with pytest.raises(InputError, match="entries"):
        lib("noslip_rhs", x=x[:5], u=u, p=p)
