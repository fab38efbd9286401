"""Errors raised by the wmrgen runtime.  Each names what is wrong and where."""


class WmrgenError(Exception):
    """Base class of every error wmrgen raises on purpose."""


class InputError(WmrgenError, ValueError):
    """A caller passed a value of the wrong shape, length, type or range."""


class GeneratedMismatch(WmrgenError):
    """Files in generated/ do not belong to the model they are loaded for."""


class ModelValidityError(WmrgenError):
    """A state left the model's validity (e.g. a wheel lost contact)."""
