"""wmrgen runtime: simulate and linearize the generated slip dynamics.

Needs only CasADi and numpy; the SymPy derivation lives in ``derive/`` and writes
the generated model folders, which this package loads.  Names are imported on
first use, so ``import wmrgen`` (and ``import wmrgen.base.errors``) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .base.version import __version__

# public name -> module that defines it
_ERRORS = ("WmrgenError", "InputError", "ModelFileError", "GeneratedMismatch", "SimulationError", "CBuildError",
           "CodegenError", "OwnershipError", "VersionMismatch", "UrdfImportError", "WmrgenWarning",
           "SwitchLimitWarning", "ChatteringWarning", "TippingWarning", "StaleModelWarning", "FallbackWarning",
           "ImplausibleInputWarning")
_EXPORTS = {
    "Model": "model", "MODES": "model", "available_models": "model",
    "Options": "hybrid", "Simulator": "hybrid", "simulate": "hybrid",
    "Results": "results", "Switch": "results",
    "CASES": "cases", "run_case": "cases",
    "TorqueLaw": "torques", "Constant": "torques", "Sinusoid": "torques", "Step": "torques", "Ramp": "torques",
    "TimeSeries": "torques", "PerWheel": "torques", "Expression": "torques",
    "PiecewiseConstant": "piecewise",
    "export_model": "ocp",
    "SlipEKF": "estimation", "MEASUREMENT_LABELS": "estimation", "friction_lower_bound": "estimation",
    "measurement": "estimation",
    "CLibrary": "cbuild",
    **{name: "base.errors" for name in _ERRORS},  # the error tree (wmrgen/base/errors.py)
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wmrgen' has no attribute {name!r}")  # the protocol of a module __getattr__
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from .base.errors import (
        CBuildError,
        ChatteringWarning,
        FallbackWarning,
        GeneratedMismatch,
        ImplausibleInputWarning,
        InputError,
        ModelFileError,
        OwnershipError,
        SimulationError,
        StaleModelWarning,
        SwitchLimitWarning,
        TippingWarning,
        UrdfImportError,
        VersionMismatch,
        WmrgenError,
        WmrgenWarning,
    )
    from .cases import CASES, run_case
    from .cbuild import CLibrary
    from .estimation import MEASUREMENT_LABELS, SlipEKF, friction_lower_bound, measurement
    from .hybrid import Options, Simulator, simulate
    from .model import MODES, Model, available_models
    from .ocp import export_model
    from .piecewise import PiecewiseConstant
    from .results import Results, Switch
    from .torques import Constant, Expression, PerWheel, Ramp, Sinusoid, Step, TimeSeries, TorqueLaw
