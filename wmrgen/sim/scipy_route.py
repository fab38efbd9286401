"""The scipy route: scipy.integrate.DOP853 stepped by hand, each accepted step a piece
with the solver's dense output (a cross-check of the C core's own DOP853; any torque law).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..base.errors import SimulationError
from ..model import Model
from ..torques import TorqueLaw
from .loop import Piece
from .ode import rhs_function
from .options import Options
from .spec import HybridSpec


class ScipyRoute:
    def __init__(self, model: Model, spec: HybridSpec, law: TorqueLaw, options: Options, p: ArrayLike):
        from scipy import integrate  # only this route needs scipy

        self.solver_class = getattr(integrate, options.scipy.method)
        self.model, self.spec, self.law, self.o = model, spec, law, options
        self.p = np.asarray(p, float)
        self._f = {m.index: rhs_function(model, m, law, options.gamma) for m in spec.modes}
        self.evaluations = 0

    def pieces(self, mode: int, t: float, y: np.ndarray, t_stop: float) -> Iterator[Piece]:
        f, p = self._f[mode], self.p

        cap = t_stop - 1e-12 * max(1.0, abs(t_stop))  # the torques before a jump at t_stop

        def fun(tt: float, yy: np.ndarray) -> np.ndarray:
            self.evaluations += 1
            return np.array(f(min(tt, cap), yy, p)).ravel()

        solver = self.solver_class(fun, t, np.array(y, float), t_stop, rtol=self.o.rtol, atol=self.o.atol)
        while solver.status == "running":
            ta, ya = solver.t, solver.y.copy()
            msg = solver.step()
            if solver.status == "failed" or not np.all(np.isfinite(solver.y)):
                for tq in np.linspace(ta, max(solver.t, ta + 1e-9), 201):
                    self.law(float(tq), ya[:len(self.model.state_labels)])  # a non-finite law: say so
                raise SimulationError(f"scipy {self.o.scipy.method} failed in mode {self.spec.modes[mode].name} "
                                      f"at t = {ta:.9g} s: {msg}")
            dense = solver.dense_output()
            tb, yb = solver.t, solver.y.copy()

            def at(tq: float, dense: Any = dense, ta: float = ta, ya: np.ndarray = ya, tb: float = tb,
                   yb: np.ndarray = yb) -> np.ndarray:
                if tq >= tb:
                    return yb
                if tq <= ta:
                    return ya
                return np.asarray(dense(tq), float)
            yield Piece(ta, ya, tb, yb, at)
