"""Optimal control and MPC on the generated model (CasADi + numpy; do-mpc only for ``wmrgen.ocp.mpc``).

- ``export_model``: one mode's dynamics and friction cones as CasADi expressions (acados conventions);
- ``solve_min_time``: the fast minimum-time point-to-point problem on the no-slip model with cones;
- ``build_external``: CasADi's own C code of generated/exported functions, compiled for ``casadi.external``;
- ``wmrgen.ocp.mpc``: closed-loop nonlinear MPC with do-mpc, the hybrid simulator as the plant (its parts:
  ``scenario``, ``friction_estimate``, ``controller``, ``closed_loop``).
"""

from .export import ACADOS_FIELDS, OcpModel, export_model, wheel_axles
from .external import build_external
from .transcription import Plan, Replay, path_guess, reduced_indices, rk4, solve_min_time

__all__ = ["ACADOS_FIELDS", "OcpModel", "Plan", "Replay", "build_external", "export_model", "path_guess",
           "reduced_indices", "rk4", "solve_min_time", "wheel_axles"]
