"""Every error and warning wmrgen raises on purpose, in one hierarchy.

Each message names what is wrong and where (the argument, the file and field,
the function), in one line, so the command line can print it as it is.

    WmrgenError
    |-- InputError          a caller passed a value of the wrong shape, type or range
    |-- ModelFileError      a model file is unreadable, incomplete or non-physical
    |-- UrdfImportError     a URDF cannot be read, or holds something a model file cannot say
    |-- GeneratedMismatch   generated files do not belong to the model, or are out of date
    |-- VersionMismatch     the installed SymPy/CasADi differ from the pinned ones
    |-- OwnershipError      the pipeline would overwrite a file it does not own
    |-- SimulationError     an integrator failed, or no contact mode is consistent
    |-- CodegenError        a function or expression has no C or CasADi translation (also NotImplementedError)
    |-- CBuildError         a compiler, linker or built program failed
    `-- SweepError          a chunk function failed on a worker
        |-- ContractError   a chunk function returned what the contract does not allow (also RuntimeError)
        `-- WorkerMismatch  a worker's wmrgen or model is not the client's (also RuntimeError)

    WmrgenWarning (UserWarning)
    |-- SwitchLimitWarning  a run stopped at its switch cap
    |-- TippingWarning      a wheel lost its load: the planar model no longer holds
    |-- StaleModelWarning   a model file's numbers differ from the manifest's defaults
    |-- ChatteringWarning   a run switched modes many times within a millisecond
    |-- FallbackWarning     a faster route was not available; a slower one was used
    |-- ImplausibleInputWarning  an input far beyond anything the robot's friction can transmit
    `-- SweepRepairWarning  a file of a sweep folder is damaged and is being rebuilt

A class also derives from the built-in exception of its kind (InputError is a ValueError,
CodegenError a NotImplementedError), so ``except ValueError`` keeps working for bad input.
(Since 0.2.0 a few raises changed kind: ``reproduce.state`` raises InputError, not KeyError,
and the C and CasADi translators CodegenError, not ValueError or KeyError.)  The few built-in exceptions still
raised (a module's ``__getattr__``'s AttributeError, an OSError of a system call, an
internal check that only a bug in wmrgen can fail) are listed with their reasons in
tests/test_errors_tree.py, which reads every ``raise`` of wmrgen/ and derive/.
"""

from __future__ import annotations

from pathlib import Path


class WmrgenError(Exception):
    """Base class of every error wmrgen raises on purpose."""


class InputError(WmrgenError, ValueError):
    """A caller passed a value of the wrong shape, length, type or range."""


class ModelFileError(WmrgenError, ValueError):
    """A model file is unreadable, incomplete, or describes a non-physical robot.

    The message starts with the file and the field (``table.key``) at fault: path, field
    and message are the file, the field and what is wrong with it."""

    def __init__(self, path: str | Path, field: str, message: str):
        self.path = str(path)
        self.field = field
        self.message = message
        where = f"{self.path}: {field}: " if field else f"{self.path}: "
        super().__init__(where + message)


class UrdfImportError(WmrgenError, ValueError):
    """A URDF cannot be read, or holds a construct a model file cannot express (a mesh-only
    wheel, a steered wheel, a prismatic joint ...): the message names the joint or link."""


class GeneratedMismatch(WmrgenError):
    """Files in a generated model folder do not belong to the model they are loaded
    for, are damaged, or are out of date with the model file."""


class VersionMismatch(WmrgenError):
    """The installed SymPy or CasADi version differs from the one generated/ is pinned to."""


class OwnershipError(WmrgenError):
    """The pipeline was asked to overwrite or delete a file it did not write."""


class SimulationError(WmrgenError):
    """The integrator failed or the hybrid logic found no consistent contact mode."""


class CodegenError(WmrgenError, NotImplementedError):
    """The code generator was handed a function or expression it cannot translate (a CasADi
    operation without a C form, a SymPy node without a CasADi one, a sparse or non-finite
    value): the message names the function and what it holds."""


class CBuildError(WmrgenError):
    """A compiler, the linker or a built program failed (the message carries its output)."""


class SweepError(WmrgenError):
    """A chunk function failed on a worker (not a run: those are recorded)."""


class ContractError(SweepError, RuntimeError):
    """A chunk function returned something other than the contract says (a bug in it)."""


class WorkerMismatch(SweepError, RuntimeError):
    """A worker's wmrgen or model is not the client's."""


class WmrgenWarning(UserWarning):
    """Base class of wmrgen's warnings."""


class SwitchLimitWarning(WmrgenWarning):
    """More switches than the switch cap: the run was stopped (results up to there are kept)."""


class ChatteringWarning(WmrgenWarning):
    """A completed run switched modes many times within a millisecond of each other: that is
    what made it slow, and its switch times say more about the thresholds (or an input that
    fast) than about the physics.  The message says how many, between which modes and when."""


class TippingWarning(WmrgenWarning):
    """A wheel's normal load reached zero: the planar model is no longer valid."""


class StaleModelWarning(WmrgenWarning):
    """The model file's numbers differ from the defaults recorded when it was derived."""


class FallbackWarning(WmrgenWarning):
    """A faster simulation route was not available, so a slower one was used."""


class ImplausibleInputWarning(WmrgenWarning):
    """An input (torque, voltage) whose wheel force is far beyond the most friction the ground
    can give the whole robot (wmrgen/sim/plausibility.py): the run goes on, but its numbers
    say nothing physical."""


class SweepRepairWarning(WmrgenWarning):
    """A file of a sweep folder failed its recorded SHA-256 or could not be read, and is being
    rebuilt (its chunks run again, or merged again from the parts)."""
