"""The hybrid spec of a model, read from its manifest (written by derive/hybrid/spec.py).

Plain data: the modes with the rows they hold and the wheels that slide, each mode's
crossing values with their roles, the selection order and the thresholds.  The
routes read roles and thresholds from here and call the generated functions
(``<mode>_crossing``, ``select``); none decodes a role from a label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..base.errors import GeneratedMismatch

STICK_MARGIN, SLIP_SPEED, LOAD = "stick_margin", "slip_speed", "load"


@dataclass(frozen=True)
class Crossing:
    label: str
    role: str
    contact: str
    guard: int


@dataclass(frozen=True)
class Mode:
    name: str
    index: int
    held: tuple[int, ...]
    sliding: tuple[str, ...]
    crossings: tuple[Crossing, ...]
    lateral: tuple[str | None, ...] = ()  # per sliding wheel: the lateral row it slides along too (or None)


@dataclass(frozen=True)
class HybridSpec:
    rows: tuple[str, ...]
    wheels: tuple[str, ...]
    contacts: tuple[str, ...]
    modes: tuple[Mode, ...]
    order: tuple[str, ...]
    threshold_names: tuple[str, ...]
    thresholds: dict[str, tuple[float, ...]]  # "adaptive" | "fixed_step" -> tuple of values
    record_fields: tuple[str, ...] = ()  # per-sample fields of a record row, after u
    statuses: tuple[str, ...] = ()  # the compiled core's status names, by code (derive/hybrid/spec.py)
    status_mask: int = 15  # status & status_mask is a code of statuses
    approximate: int = 16  # the bit of a fixed step that hit its work bound

    def status(self, name: str) -> int:
        """The code of a core status by name (OK, SWITCHED, TIPPED, ...)."""
        return self.statuses.index(name)

    def status_name(self, code: int) -> str:
        """The name of a core status (the APPROXIMATE bit ignored); "?" for an unknown code."""
        c = int(code) & self.status_mask
        return self.statuses[c] if 0 <= c < len(self.statuses) else "?"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    def mode(self, name: str) -> Mode:
        return self.modes[self.names.index(name)]

    def h(self, kind: str = "adaptive", **overrides: float) -> list[float]:
        """The threshold vector for adaptive or fixed-step integration, with named
        overrides (e.g. v_stick=1e-7)."""
        values = list(self.thresholds[kind])
        for k, v in overrides.items():
            values[self.threshold_names.index(k)] = float(v)
        return values


def load_spec(manifest: dict[str, Any], where: str = "manifest") -> HybridSpec:
    try:
        h = manifest["hybrid"]
        modes = tuple(Mode(m["name"], k, tuple(m["held_rows"]), tuple(s["wheel"] for s in m["sliding"]),
                           tuple(Crossing(c["label"], c["role"], c["contact"], int(c["guard"]))
                                 for c in m["crossings"]),
                           tuple(f"lat_{s['axle']}" if s["lateral"] else None for s in m["sliding"]))
                      for k, m in enumerate(h["modes"]))
        names = tuple(t["name"] for t in h["thresholds"])
        thresholds = {k: tuple(float(t[k]) for t in h["thresholds"]) for k in ("adaptive", "fixed_step")}
        statuses = [(int(st["code"]), str(st["name"])) for st in h["statuses"]]
        if [c for c, _ in statuses] != list(range(len(statuses))):
            raise ValueError("status codes are not 0, 1, ...")  # GeneratedMismatch, just below
        return HybridSpec(tuple(h["rows"]), tuple(h["wheels"]), tuple(h["contacts"]), modes,
                          tuple(h["selection_order"]), names, thresholds, tuple(h["record_fields"]),
                          tuple(n for _, n in statuses), int(h["status_mask"]), int(h["approximate_bit"]))
    except (KeyError, TypeError, ValueError) as e:
        raise GeneratedMismatch(f"{where} has no valid hybrid spec ({type(e).__name__}: {e}); run `wmrgen derive`") \
            from None
