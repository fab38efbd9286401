"""wmrgen runtime: simulate and linearize the generated slip dynamics.

Needs only CasADi and numpy; the SymPy derivation lives in ``derive/`` and writes
``generated/``, which this package loads."""

__version__ = "0.1.0"

from .errors import GeneratedMismatch, InputError, ModelValidityError, WmrgenError  # noqa: E402,F401
from .model import MODES, Model, available_models  # noqa: E402,F401
from .hybrid import Options, SimulationError, Simulator, simulate  # noqa: E402,F401
from .results import Results, Switch  # noqa: E402,F401
from .cases import CASES, run_case  # noqa: E402,F401
from .torques import Constant, Expression, Sinusoid, TorqueLaw  # noqa: E402,F401
from .ocp import export_model  # noqa: E402,F401
from .piecewise import PiecewiseConstant  # noqa: E402,F401
from .estimation import MEASUREMENT_LABELS, SlipEKF, friction_lower_bound, measurement  # noqa: E402,F401
from .cbuild import CBuildError, CLibrary  # noqa: E402,F401
