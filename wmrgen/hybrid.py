"""The hybrid simulation's public names (the implementation is the package wmrgen.sim)."""

from .base.errors import SwitchLimitWarning, TippingWarning
from .sim import CvodesSettings, Options, ScipySettings, Simulator, simulate

__all__ = ["CvodesSettings", "Options", "ScipySettings", "Simulator", "SwitchLimitWarning", "TippingWarning",
           "simulate"]
