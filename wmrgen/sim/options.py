"""Options of a simulation: what every route shares, and each route's own."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from ..base.errors import InputError
from ..validate import scalar

ROUTES = ("auto", "c", "cvodes", "scipy")
SCIPY_METHODS = ("DOP853", "RK45", "Radau", "BDF", "LSODA")  # solve_ivp methods the scipy route runs


@dataclass(frozen=True)
class CvodesSettings:
    """The CVODES route (a cross-check; no compiler needed).

    chunk: output points of the first integrator call after an event, growing to max_chunk
    while nothing happens; max_steps: steps per integrator call (a chunk), at most."""

    chunk: int = 100        # output points of the first integrator call after an event
    max_chunk: int = 1000   # ... growing to this many while nothing happens
    max_steps: int = 100000  # steps per integrator call (a chunk), at most


@dataclass(frozen=True)
class ScipySettings:
    """The scipy route (solve_ivp with terminal events; a cross-check); method: solve_ivp's
    method."""

    method: str = "DOP853"


@dataclass(frozen=True)
class Options:
    """The options of a simulation (frozen; ``dataclasses.replace`` or
    ``Simulator.with_options`` make changed copies).

    rtol, atol: the integrators' error test; dt_output: the output grid [s] (the
    crossings are watched on it too); event_tol: a switch is located to this width [s];
    max_switches: a run stops after this many switches (0: no limit); gamma: the
    drift-correction rate [1/s]; thresholds: overrides of the hybrid spec's thresholds by
    name (e.g. {"v_stick": 1e-7}); integrator: the route, "auto" (the compiled core
    where a C compiler exists and the torque law is a time law, else CVODES, with a
    one-line notice), "c", "cvodes" or "scipy"; progress: report to stderr; cvodes, scipy:
    the settings of those routes (CvodesSettings, ScipySettings); max_steps: the accepted and
    rejected steps of the compiled core in one run, at most (a run that needs more ends with
    status MAX_STEPS); max_samples: a run whose output grid (t_end / dt_output + 1 samples, all kept in
    memory with their fields) would be longer is refused before it starts (1,000,000
    samples: 10,000 s at the default dt_output, about 0.5 GB with the fields)."""

    rtol: float = 1e-8
    atol: float = 1e-12
    dt_output: float = 0.01
    event_tol: float = 1e-10
    max_switches: int = 200
    gamma: float = 50.0
    thresholds: dict[str, float] = field(default_factory=dict)
    integrator: str = "auto"
    progress: bool = False
    cvodes: CvodesSettings = field(default_factory=CvodesSettings)
    scipy: ScipySettings = field(default_factory=ScipySettings)
    max_steps: int = 10_000_000  # accepted + rejected steps of the compiled core per run
    max_samples: int = 1_000_000  # output samples of one run, at most (t_end / dt_output + 1)

    def checked(self, threshold_names: Sequence[str] = ()) -> Options:
        """These options, checked (an InputError naming the first bad one); threshold_names:
        the names ``thresholds`` may override (the hybrid spec's)."""
        for name in ("rtol", "atol", "dt_output", "event_tol"):
            scalar(getattr(self, name), f"option {name}", minimum=0, exclusive=True)
        scalar(self.gamma, "option gamma", minimum=0)
        if not (isinstance(self.max_switches, int) and self.max_switches >= 0):
            raise InputError(f"option max_switches must be a non-negative integer, got {self.max_switches!r}")
        if self.integrator not in ROUTES:
            raise InputError(f"option integrator must be one of {', '.join(ROUTES)}, got {self.integrator!r}")
        for name in ("max_steps", "max_samples"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise InputError(f"option {name} must be a positive integer, got {v!r}")
        if self.scipy.method not in SCIPY_METHODS:
            raise InputError(f"option scipy.method must be one of {', '.join(SCIPY_METHODS)}, "
                             f"got {self.scipy.method!r}")
        for name in ("chunk", "max_chunk", "max_steps"):
            v = getattr(self.cvodes, name)
            if not (isinstance(v, int) and v >= 1):
                raise InputError(f"option cvodes.{name} must be a positive integer, got {v!r}")
        if not isinstance(self.thresholds, dict):
            raise InputError(f"option thresholds must be a dict of name: value, got {type(self.thresholds).__name__}")
        for k, v in self.thresholds.items():
            if threshold_names and k not in threshold_names:
                raise InputError(f"option thresholds: unknown threshold {k!r}; thresholds: "
                                 f"{', '.join(threshold_names)}")
            scalar(v, f"threshold {k}", minimum=0, exclusive=True)
        return self
