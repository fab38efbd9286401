"""Closed-loop nonlinear MPC with do-mpc on the generated no-slip model; the hybrid simulator is the plant.

Why do-mpc (and not rockit): do-mpc takes a CasADi model as it is (a discrete-time SX
model: our RK4 step of the generated right-hand side), has time-varying parameters
(the reference and the online friction estimate enter through ``set_tvp_fun`` without
rebuilding the NLP), soft nonlinear constraints (``set_nl_cons(..., soft_constraint=True)``:
the cones stay feasible when the measured state already violates them) and warm starts
IPOPT with the previous primal and dual solution on every ``make_step``.  rockit would
serve for the transcription too, but its strength is the problem specification
(free end time, stage/point constraints, several transcriptions); a fixed-horizon
tracking MPC with changing parameters is do-mpc's home ground.

The controllers (``make_controller``, ``wmrgen.ocp.controller``):

* **slip-aware**: the no-slip model with the per-wheel squared friction cones
  (``OcpModel.cone_sq_expr``; the lateral split as an extra input, the last wheel's
  share eliminated because do-mpc has no equality path constraints) evaluated with the
  friction coefficient mu_hat of an online estimator (a time-varying parameter);
* **slip-unaware**: the same no-slip model and cost, no friction limits.

Both predict with the states the pose needs (``reduced_indices``: x, y, phi, the three
platform velocities and the two wheel rates), one RK4 step per 50 ms interval, and
warm start IPOPT from the previous solution shifted by one interval (do-mpc's own warm
start is the unshifted previous solution).  The slip-aware cones have a friction reserve
(radius (1 - reserve) mu_hat N) and shrink by ``backoff`` more while the plant slides:
planning on the cone itself leaves the plant on the knife edge, and a sliding wheel grips
again only if the torques leave it friction to spare.  The IPOPT settings that make a
step fast (``make_controller``): the adaptive barrier update, tol 1e-5, a small initial
barrier and bound push for the warm start; ``benchmarks/bench_ocp.py`` compares them with
IPOPT's defaults.

The plant (``run_closed_loop``, ``wmrgen.ocp.closed_loop``): ``wmrgen.Simulator.run`` one
control interval at a time, with x0 = the previous end state, constant torques, and the friction coefficient of the
patch under the robot's reference point at the start of the interval (the simulator
takes a time-varying parameter only segment by segment; the robot moves at most a few
cm per interval).  The contact mode at an interval boundary is *not* carried over: every
interval starts with the simulator's own mode selection from the state (as at any switch:
the mode holding the most contacts whose stick is consistent -- a wheel that slides
faster than the seed speed keeps sliding, a rolling wheel whose constraint forces leave
the cone, e.g. because the torques or mu just changed, starts to slide).
``ClosedLoop.boundary_mode_changes`` counts the boundaries where that selection differs
from the mode the previous interval ended in (it may: torques jump at boundaries).

The controllers get the state measured exactly (full state feedback), mapped onto the
no-slip model's manifold with the generated mass-metric projection ``velocity_reset``
(the rolling state closest in kinetic energy) when the plant slides.

The friction estimate (``FrictionEstimator``, ``wmrgen.ocp.friction_estimate``) uses only
the measured states and the applied torques, with the estimation baseline's rules for what
rolling and a slip onset prove, and fits mu while a wheel slides.

The parts: ``scenario`` (the reference and the floor), ``friction_estimate``, ``controller``
(``make_controller``, ``Controller``) and ``closed_loop`` (``run_closed_loop``, ``ClosedLoop``);
this module gathers their names.
"""

from .closed_loop import ClosedLoop, run_closed_loop
from .controller import Controller, make_controller
from .friction_estimate import FrictionEstimator, friction_symbols, friction_top, with_mu
from .scenario import Floor, Patch, Reference

__all__ = ["ClosedLoop", "Controller", "Floor", "FrictionEstimator", "Patch", "Reference", "friction_symbols",
           "friction_top", "make_controller", "run_closed_loop", "with_mu"]
