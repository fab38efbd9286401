"""The checked values of a sweep specification: numbers, counts, grid axes and TOML tables.

Each check raises InputError naming where the value was given (``where``: the file and key)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..base.errors import InputError


def number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{where}: {v!r} is not finite")
    return v


def count(value, where: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{where}: expected a whole number, got {value!r}")
    v = int(value)
    if v < 0:
        raise InputError(f"{where}: a negative count ({v})")
    if v < minimum:
        raise InputError(f"{where}: must be at least {minimum}, got {v}")
    return v



def grid_values(spec, where: str) -> list[float]:
    """A list of numbers, {start, stop, num [, scale = "log"]} or {start, stop, step}."""
    if isinstance(spec, np.ndarray):
        spec = spec.tolist()
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys - {"start", "stop", "num", "step", "scale"} or not {"start", "stop"} <= keys or \
                ("num" in keys) == ("step" in keys):
            raise InputError(f"{where}: a range is {{start, stop, num}} (optionally scale = \"log\") or "
                             f"{{start, stop, step}}; got keys {sorted(keys)}")
        a, b = number(spec["start"], f"{where}.start"), number(spec["stop"], f"{where}.stop")
        scale = spec.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise InputError(f"{where}.scale: 'linear' or 'log', got {scale!r}")
        if "num" in spec:
            n = spec["num"]
            if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n == 0:
                raise InputError(f"{where}: an empty range (num = 0)")
            n = count(n, f"{where}.num")
            if n > 1 and a == b:
                raise InputError(f"{where}: an empty range (start = stop = {a:g}); give a list for one value")
            if scale == "log":
                if a <= 0 or b <= 0:
                    raise InputError(f"{where}: a log range needs start and stop > 0")
                return np.geomspace(a, b, n).tolist()
            return np.linspace(a, b, n).tolist()
        if scale != "linear":
            raise InputError(f"{where}: scale = \"log\" goes with num, not step")
        step = number(spec["step"], f"{where}.step")
        if step == 0 or (b - a) * step < 0 or a == b:
            raise InputError(f"{where}: an empty range (from {a:g} to {b:g} in steps of {step:g})")
        n = math.floor((b - a) / step * (1 + 1e-12) + 1e-9) + 1
        return [a + k * step for k in range(n)]
    if isinstance(spec, (Sequence,)) and not isinstance(spec, str):
        if len(spec) == 0:
            raise InputError(f"{where}: an empty list of values")
        return [number(v, f"{where}[{k}]") for k, v in enumerate(spec)]
    raise InputError(f"{where}: a grid axis is a list of numbers, {{start, stop, num}} or {{start, stop, step}}; "
                     f"got {spec!r}")


def flatten(table: Mapping, where: str, prefix: str = "") -> dict[str, Any]:
    """TOML dotted keys (torque.amplitude = ...) arrive as nested tables; a value that is
    itself a range or distribution table stays whole."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping) and k in ("torque", "x0") and not prefix:
            out.update(flatten(v, where, f"{name}."))
        else:
            out[name] = v
    return out
