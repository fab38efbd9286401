"""The MPC's closed loop: the hybrid simulator as the plant, one control interval per run
(``wmrgen.ocp.mpc`` describes the plant), and the record of a run (``ClosedLoop``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..validate import scalar
from .controller import Controller
from .friction_estimate import FrictionEstimator
from .scenario import Floor


@dataclass
class ClosedLoop:
    """One closed-loop run: per control interval k (start times t[k]), torques U[k], the mu
    under the robot mu_plant[k], the estimate mu_hat[k] and the mu of the controller's cones
    mu_cone[k] (mu_hat less the backoff while sliding; nan for the slip-unaware controller),
    the end state X[k + 1]; the plant's fine trajectory (t_fine, x_fine, mode_fine)."""
    name: str
    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    mu_plant: np.ndarray
    mu_hat: np.ndarray
    mu_cone: np.ndarray
    ref: np.ndarray
    t_fine: np.ndarray
    x_fine: np.ndarray
    mode_fine: np.ndarray
    time_slipping: float
    slip_intervals: int
    boundary_mode_changes: int
    solve_times: np.ndarray
    step_times: np.ndarray
    iterations: np.ndarray
    statuses: list

    def tracking_error(self) -> np.ndarray:
        """|C - C_ref| [m] at the interval boundaries."""
        return np.hypot(self.X[:, 0] - self.ref[:, 0], self.X[:, 1] - self.ref[:, 1])

    def summary(self) -> dict:
        e = self.tracking_error()
        return {"rms_error_m": float(np.sqrt(np.mean(e ** 2))), "max_error_m": float(e.max()),
                "final_error_m": float(e[-1]), "time_slipping_s": self.time_slipping,
                "median_solve_ms": float(1e3 * np.median(self.solve_times)),
                "max_solve_ms": float(1e3 * np.max(self.solve_times)),
                "median_step_ms": float(1e3 * np.median(self.step_times)),
                "max_step_ms": float(1e3 * np.max(self.step_times)),
                "median_iterations": float(np.median(self.iterations)),
                "not_converged": sum(1 for s in self.statuses if s not in ("Solve_Succeeded",
                                                                           "Solved_To_Acceptable_Level"))}


def run_closed_loop(controller: Controller, floor: Floor, t_end: float, estimator: FrictionEstimator | None = None,
                    simulator=None, name: str = "") -> ClosedLoop:
    """Run the plant (wmrgen.Simulator, one control interval per run) under `controller`
    from rest at the origin for t_end seconds; the estimator (if any) updates mu_hat after
    every interval."""
    import wmrgen  # the public simulator API
    m = controller.om.model
    sim = simulator if simulator is not None else wmrgen.Simulator(m)
    dt = controller.dt
    steps = round(scalar(t_end, "t_end", minimum=0, exclusive=True) / dt)
    nx = len(m.state_labels)
    ix, iy = m.state_labels.index("x_c"), m.state_labels.index("y_c")
    x = np.zeros(nx)
    X, U, mus, muh, muc, refs = [x.copy()], [], [], [], [], [controller.reference(0.0)]
    tf, xf, mf = [np.zeros(1)], [x[None, :]], [np.array([m.all_roll])]
    slipping, slip_int, changes, last_mode = 0.0, 0, 0, None
    for k in range(steps):
        t = k * dt
        if estimator is not None:
            u = controller.step(x, t, estimator.mu_hat, estimator.sliding_mode(x) is not None)
        else:
            u = controller.step(x, t)
        mu_k = floor(x[ix], x[iy])
        res = sim.run(x0=x, torques=wmrgen.Constant(float(u[0]), float(u[1])), t_end=dt, mu=mu_k)
        modes = np.asarray(res.mode).astype(str)
        if last_mode is not None and modes[0] != last_mode:
            changes += 1
        last_mode = modes[-1]
        tim = res.time_in_mode()
        s = sum(v for mode, v in tim.items() if str(mode) != m.all_roll)
        slipping += s
        slip_int += s > 0
        x_next = np.asarray(res.x[-1], float)
        if estimator is not None:
            estimator.update(x, u, x_next, dt)
        tf.append(t + np.asarray(res.t)[1:])
        xf.append(np.asarray(res.x)[1:])
        mf.append(modes[1:])
        x = x_next
        X.append(x.copy())
        U.append(u)
        mus.append(mu_k)
        muh.append(controller.mu_hat if estimator is not None else np.nan)
        muc.append(controller.mu_used if controller.aware else np.nan)
        refs.append(controller.reference((k + 1) * dt))
    return ClosedLoop(name, dt * np.arange(steps + 1), np.array(X), np.array(U), np.array(mus), np.array(muh),
                      np.array(muc), np.array(refs), np.concatenate(tf), np.concatenate(xf), np.concatenate(mf),
                      float(slipping), int(slip_int), changes, np.array(controller.solve_times),
                      np.array(controller.step_times), np.array(controller.iterations), list(controller.statuses))
