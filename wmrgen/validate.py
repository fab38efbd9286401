"""Checking arguments before they reach CasADi: shapes, lengths, finiteness."""

from __future__ import annotations

import numpy as np

from .base.errors import InputError


def vector(value, name: str, labels, allow_batch: bool = False) -> np.ndarray:
    """A float vector of len(labels) entries (or, with allow_batch, an (N, n) array)."""
    n = len(labels)
    raw = None
    try:
        raw = np.asarray(value)
        # Real numbers only: a cast to float would drop imaginary parts or parse strings.
        if raw.dtype.kind not in "biufO":
            raise TypeError(raw.dtype)  # InputError, just below
        arr = raw.astype(float)
    except (TypeError, ValueError):
        kind = f" of dtype {raw.dtype}" if raw is not None and raw.dtype.kind != "O" else ""
        raise InputError(f"{name} must be {n} real numbers ({_describe(labels)}), "
                         f"got {type(value).__name__}{kind}") from None
    if arr.ndim == 2 and arr.shape[1] == 1 and arr.shape[0] == n:
        arr = arr[:, 0]
    if arr.ndim == 1 and arr.shape[0] == n:
        pass
    elif allow_batch and arr.ndim == 2 and arr.shape[1] == n:
        if arr.shape[0] == 0:
            raise InputError(f"{name} is an empty batch (shape {arr.shape}): give at least one row")
    else:
        expected = f"({n},)" + (f" or (N, {n})" if allow_batch else "")
        raise InputError(f"{name} must have shape {expected} ({_describe(labels)}), got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.argwhere(bad)[0]
        col = idx[-1]
        where = f"{name}[{labels[col]}]" + (f" in row {idx[0]}" if arr.ndim == 2 else "")
        raise InputError(f"{where} is {float(arr[tuple(idx)])}: inputs must be finite")
    return arr


def scalar(value, name: str, minimum=None, exclusive=False, maximum=None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{name} must be finite, got {v!r}")
    if minimum is not None and (v <= minimum if exclusive else v < minimum):
        raise InputError(f"{name} must be {'>' if exclusive else '>='} {minimum}, got {v!r}")
    if maximum is not None and v > maximum:
        raise InputError(f"{name} must be <= {maximum}, got {v!r}")
    return v


def finite_outputs(values: dict, where: str) -> dict:
    for key, val in values.items():
        arr = np.asarray(val)
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{where} produced a non-finite {key} for finite inputs "
                             f"(values out of the model's range?)")
    return values


def _describe(labels) -> str:
    labels = list(labels)
    if len(labels) <= 6:
        return ", ".join(labels)
    return ", ".join(labels[:3]) + ", ..., " + labels[-1]
