"""A sweep's axes against its model: what each name sets, and the checks of the axes together.

An axis is a model parameter by name (a per-wheel base name such as ``mu`` on a model with
``mu_r`` and ``mu_l`` sets both wheels), an initial-state entry ``x0.<label>`` or ``x0.speed``
(a straight rolling start, ``rolling_start``), a torque-law field ``torque.<field>``, or
``t_end``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..base.errors import InputError
from .chunk import column_name, result_columns
from .distributions import distribution
from .laws import LAW_FIELDS, law_targets
from .values import flatten, grid_values

ROLLING_BODY = ("xdot_c", "ydot_c", "phidot")  # with every wheel's thetadot_<w>: what x0.speed sets


def rolling_start(state_labels) -> tuple[str, ...]:
    """The states x0.speed sets: the body's velocities and every wheel's spin rate."""
    return ROLLING_BODY + tuple(n for n in state_labels if n.startswith("thetadot_"))


def parameter_targets(model, key: str, where: str) -> list[int]:
    """The indices of the parameters a name sets (Model.parameter_targets: the parameter itself,
    the friction coefficients of that kind, or the per-wheel <key>_<wheel>)."""
    names = model.parameter_names
    targets = model.parameter_targets(key)
    if not targets:
        raise InputError(f"{where}: unknown parameter {key!r} for model {model.name!r}; parameters: "
                         f"{', '.join(names)}")
    return targets


def check_axis_name(model, law: str, name: str, where: str) -> None:
    """An axis name is t_end, x0.<state label or speed>, torque.<field of the law> or a parameter."""
    labels = model.state_labels
    if name == "t_end":
        return
    if name.startswith("x0."):
        label = name[3:]
        if label != "speed" and label not in labels:
            raise InputError(f"{where}: unknown state entry {label!r}; entries: speed, {', '.join(labels)}")
        return
    if name.startswith("torque."):
        law_targets(law, name[7:], where)
        return
    parameter_targets(model, name, where)


def read_axes(model, law: str, grid, random, where: str) -> tuple[list[tuple[str, list[float]]],
                                                                  list[tuple[str, dict]]]:
    """The grid axes (name, values) and random axes (name, distribution) of the tables given
    (axis = values, or a list of (name, values) pairs), each name checked and given once."""
    axes: dict[str, list] = {"grid": [], "random": []}
    seen: set[str] = set()
    for kind, table in (("grid", grid), ("random", random)):
        if table is None:
            continue
        items = list(table.items()) if isinstance(table, Mapping) else list(table)
        flat: list[tuple[str, Any]] = []
        for item in items:
            if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str)):
                raise InputError(f"{where}{kind}: expected a table of axis = values, got {item!r}")
            flat += list(flatten({item[0]: item[1]}, where).items())
        for name, spec in flat:
            w = f"{where}{kind}.{name}"
            check_axis_name(model, law, name, w)
            if name in seen:
                raise InputError(f"{w}: the axis {name!r} is given twice")
            seen.add(name)
            axes[kind].append((name, grid_values(spec, w) if kind == "grid" else distribution(spec, w)))
    return axes["grid"], axes["random"]


def check_axes(model, law: str, names: set[str], base_x0, base_speed: float | None, base_torque: Mapping,
               where: str) -> dict[str, int] | None:
    """The axes together: distinct summary columns, x0.speed alone with what it sets, every
    field of the law given.  Returns wheel_radii where x0.speed is used (else None)."""
    radius = None
    reserved = set(result_columns(model.modes))
    cols: dict[str, str] = {}
    for n in sorted(names):
        c = column_name(n)
        if c in cols or c in reserved:
            raise InputError(f"{where}the axis {n!r} would share the summary column {c!r} with "
                             f"{cols.get(c, 'a result column')!r}")
        cols[c] = n
    speed = base_speed is not None or "x0.speed" in names
    if speed:
        start = rolling_start(model.state_labels)
        clash = sorted({f"x0.{s}" for s in start} & names) + \
            [f"x0.{s}" for s in start if base_x0[model.state_labels.index(s)] != 0.0]
        if clash:
            raise InputError(f"{where}x0.speed sets a straight rolling start ({', '.join(start)}; phidot = 0); "
                             f"do not give {', '.join(sorted(set(clash)))} as well")
        radius = wheel_radii(model, where)
    missing = [f for f in LAW_FIELDS[law] if f not in base_torque
               and not any(f in law_targets(law, n[7:], "")
                           for n in names if n.startswith("torque."))]
    if missing:
        raise InputError(f"{where}torque: the {law} law needs {', '.join(missing)} (a fixed value in "
                         f"[torque] or an axis torque.<field>)")
    return radius


def wheel_radii(model, where: str) -> dict[str, int]:
    """wheel -> the index of the parameter that is its radius."""
    wheels = [n[len("thetadot_"):] for n in model.state_labels if n.startswith("thetadot_")]
    idx = {}
    for k, info in enumerate(model.info):
        for use in info.used_in:
            for w in wheels:
                if use == f"wheels[{w}].radius":
                    idx[w] = k
    if set(idx) != set(wheels):
        raise InputError(f"{where}x0.speed: model {model.name!r} does not name its wheel radii")
    return idx
