"""Hybrid simulation: the generated switching functions driven by one of three routes
(the compiled C core, CVODES, scipy); see simulator.py."""

from .options import CvodesSettings, Options, ScipySettings
from .simulator import Simulator, simulate

__all__ = ["CvodesSettings", "Options", "ScipySettings", "Simulator", "simulate"]
