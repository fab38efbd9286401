"""wmrgen runtime: simulate and linearize the generated slip dynamics.

Needs only CasADi and numpy; the SymPy derivation lives in ``derive/`` and writes
``generated/``, which this package loads."""

__version__ = "0.1.0"

from .errors import GeneratedMismatch, InputError, ModelValidityError, WmrgenError  # noqa: E402,F401
from .model import MODES, Model, available_models  # noqa: E402,F401
