"""The torque laws a sweep varies: each law's per-run fields, how a specification names them,
and the law of one run rebuilt from its row."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..base.errors import InputError
from .values import number

# torque law -> the per-run parameter vector of the law (the chunk contract's `torque` columns)
LAW_FIELDS: dict[str, tuple[str, ...]] = {
    "constant": ("T_r", "T_l"),
    "sinusoid": ("amplitude_r", "amplitude_l", "omega", "phase_r", "phase_l", "offset_r", "offset_l"),
    "step": ("time", "before_r", "before_l", "after_r", "after_l"),
    "ramp": ("t_start", "t_end", "start_r", "start_l", "end_r", "end_l"),
}
# fields given for both wheels at once (name -> name_r, name_l)
LAW_PAIRS = {"constant": ("T",), "sinusoid": ("amplitude", "phase", "offset"), "step": ("before", "after"),
             "ramp": ("start", "end")}
LAW_DEFAULTS = {"sinusoid": {"amplitude_r": 4.0, "amplitude_l": 4.0, "omega": 1.0, "phase_r": 0.0, "phase_l": 0.0,
                             "offset_r": 0.0, "offset_l": 0.0}}


def torque_law(torque, where: str):
    """(law, its fixed values) of a sweep's torque specification: a law's name, a table
    {law = ..., field = value} (a pair [right, left] for a field of both wheels) or a torque
    object of wmrgen.torques; the law's defaults filled in."""
    from ..torques import Constant, Ramp, Sinusoid, Step
    if isinstance(torque, (Constant, Sinusoid, Step, Ramp)):
        law = {Constant: "constant", Sinusoid: "sinusoid", Step: "step", Ramp: "ramp"}[type(torque)]
        prof = {f: getattr(torque, f) for f in torque.__dataclass_fields__}
        torque = {"law": law, **prof}
    if isinstance(torque, str):
        torque = {"law": torque}
    if not isinstance(torque, Mapping) or "law" not in torque:
        raise InputError(f"{where}torque: give the law (torque.law = constant | sinusoid | step | ramp) and its "
                         f"values, got {torque!r}")
    law = str(torque["law"]).strip().lower()
    if law not in LAW_FIELDS:
        raise InputError(f"{where}torque.law: unknown law {torque['law']!r}; laws: {', '.join(LAW_FIELDS)}")
    values = dict(LAW_DEFAULTS.get(law, {}))
    for k, v in torque.items():
        if k == "law":
            continue
        w = f"{where}torque.{k}"
        if isinstance(v, (tuple, list)) and k in LAW_PAIRS[law]:
            if len(v) != 2:
                raise InputError(f"{w}: a pair (right, left), got {len(v)} values")
            values[f"{k}_r"], values[f"{k}_l"] = number(v[0], w), number(v[1], w)
            continue
        for f in law_targets(law, k, w):
            values[f] = number(v, w)
    return law, values


def law_targets(law: str, key: str, where: str) -> list[str]:
    """The fields of `law` a key sets: itself, or both wheels' fields of a pair name."""
    if key in LAW_FIELDS[law]:
        return [key]
    if key in LAW_PAIRS[law]:
        return [f"{key}_r", f"{key}_l"]
    fields = sorted(set(LAW_FIELDS[law]) | set(LAW_PAIRS[law]))
    raise InputError(f"{where}: the {law} law has no field {key!r}; fields: {', '.join(fields)}")


def law_from_row(law: str, row) -> Any:
    """The torque law of one run from its row of the contract's `torque` array."""
    from ..torques import Constant, Ramp, Sinusoid, Step
    v = dict(zip(LAW_FIELDS[law], map(float, row)))
    if law == "constant":
        return Constant(v["T_r"], v["T_l"])
    if law == "sinusoid":
        return Sinusoid((v["amplitude_r"], v["amplitude_l"]), v["omega"], (v["phase_r"], v["phase_l"]),
                        (v["offset_r"], v["offset_l"]))
    if law == "step":
        return Step(v["time"], (v["before_r"], v["before_l"]), (v["after_r"], v["after_l"]))
    return Ramp(v["t_start"], v["t_end"], (v["start_r"], v["start_l"]), (v["end_r"], v["end_l"]))
