"""The distributions of a sweep's random axes: their specification, its check, and the draws.

Each random axis draws from its own stream, seeded by ``(seed, crc32(axis name))`` with
numpy's PCG64, and transforms the generator's uniform doubles itself, so that the values do
not depend on numpy's distribution code and adding an axis leaves the draws of the others
unchanged.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..base.errors import InputError
from .values import number

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice")


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def spec(self):
        return {"uniform": [self.low, self.high]}


@dataclass(frozen=True)
class LogUniform:
    low: float
    high: float

    def spec(self):
        return {"loguniform": [self.low, self.high]}


@dataclass(frozen=True)
class Normal:
    mean: float
    sd: float

    def spec(self):
        return {"normal": [self.mean, self.sd]}


@dataclass(frozen=True)
class Choice:
    values: tuple

    def spec(self):
        return {"choice": list(self.values)}


def distribution(spec, where: str) -> dict[str, list[float]]:
    if hasattr(spec, "spec") and callable(spec.spec):
        spec = spec.spec()
    if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise InputError(f"{where}: a random axis is one of {{uniform = [low, high]}}, {{loguniform = [low, high]}}, "
                         f"{{normal = [mean, sd]}}, {{choice = [v1, v2, ...]}}; got {spec!r}")
    kind, args = next(iter(spec.items()))
    if not isinstance(args, (Sequence, np.ndarray)) or isinstance(args, str):
        raise InputError(f"{where}: {kind} takes a list of numbers, got {args!r}")
    vals = [number(a, f"{where}.{kind}") for a in args]
    if kind == "choice":
        if not vals:
            raise InputError(f"{where}: choice from an empty list")
        return {kind: vals}
    if len(vals) != 2:
        raise InputError(f"{where}: {kind} takes 2 numbers, got {len(vals)}")
    a, b = vals
    if kind in ("uniform", "loguniform") and not a < b:
        raise InputError(f"{where}: {kind} [{a:g}, {b:g}] is an empty range (low must be < high)")
    if kind == "loguniform" and a <= 0:
        raise InputError(f"{where}: loguniform needs low > 0, got {a:g}")
    if kind == "normal" and not b > 0:
        raise InputError(f"{where}: normal needs sd > 0, got {b:g}")
    return {kind: vals}



def draw(seed: int, name: str, spec: dict, n: int) -> np.ndarray:
    """The n draws of the random axis `name` (a checked specification, ``distribution``)."""
    ss = np.random.SeedSequence(seed, spawn_key=(zlib.crc32(name.encode()),))
    u = np.random.Generator(np.random.PCG64(ss)).random(n)
    kind, a = next(iter(spec.items()))
    if kind == "uniform":
        return a[0] + (a[1] - a[0]) * u
    if kind == "loguniform":
        return np.exp(math.log(a[0]) + (math.log(a[1]) - math.log(a[0])) * u)
    if kind == "normal":
        # Box-Muller with a second stream of the same axis
        ss2 = np.random.SeedSequence(seed, spawn_key=(zlib.crc32(name.encode()), 1))
        u2 = np.random.Generator(np.random.PCG64(ss2)).random(n)
        return a[0] + a[1] * np.sqrt(-2.0 * np.log1p(-u)) * np.cos(2.0 * math.pi * u2)
    vals = np.array(a, dtype=float)  # choice
    return vals[np.minimum((u * len(vals)).astype(np.int64), len(vals) - 1)]
