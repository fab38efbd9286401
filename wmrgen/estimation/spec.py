"""What an estimator needs to know of a model's contact modes, read from its manifest.

Nothing here names a wheel: the wheels, the contact rows and the modes come from
``model.manifest`` ("wheels", "contact_rows", "modes": per mode the rolling and
sliding wheels, the held rows and whether the lateral row slides), the friction
parameters and the all-rolling mode from its roles (``Model.friction_parameters``,
``Model.all_roll``).

Row conventions (those of the derivation, ``derive/contacts``): a longitudinal row
is named ``lon_<wheel>``, a lateral row ``lat_<axle>``; a sliding longitudinal row
carries a traction force along its slip velocity (F_Lo = +mu N delta_dot / |w|), a
lateral row against it (F_La = -mu N zeta_dot / |w|).  A model whose rows follow
another convention is refused (InputError) rather than estimated wrongly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import InputError
from ..model import Model

ROW_SIGN = {"lon": 1.0, "lat": -1.0}  # slip velocity direction along the friction force it carries


@dataclass(frozen=True)
class ModeSpec:
    name: str
    rolling: tuple[str, ...]
    sliding: tuple[str, ...]
    held_rows: tuple[int, ...]
    lateral_slides: bool

    def slides(self, wheel: str) -> bool:
        return wheel in self.sliding


@dataclass(frozen=True)
class HybridSpec:
    """The contact structure of a model: wheels, rows, modes, friction parameters."""

    model_name: str
    wheels: tuple[str, ...]
    rows: tuple[str, ...]
    row_sign: tuple[float, ...]
    row_wheels: tuple[tuple[str, ...], ...]  # the wheels whose contact a row belongs to
    modes: tuple[ModeSpec, ...]
    friction: dict  # friction parameter -> the wheels it governs
    all_rolling: str  # the mode that holds every row

    @classmethod
    def from_model(cls, model: Model, modes=None) -> HybridSpec:
        man = model.manifest
        try:
            wheels = tuple(man["wheels"])
            rows = tuple(man["contact_rows"])
            table = man["modes"]
        except KeyError as e:
            raise InputError(f"model {model.name!r}: its manifest has no {e} entry; regenerate it") from None
        names = tuple(modes) if modes is not None else tuple(table)
        for n in names:
            if n not in table:
                raise InputError(f"modes: unknown mode {n!r}; model {model.name!r} has {', '.join(table)}")
        if len(set(names)) != len(names) or not names:
            raise InputError(f"modes must name distinct modes of model {model.name!r}, got {names!r}")
        specs = []
        for n in names:
            entry = table[n]
            specs.append(ModeSpec(n, tuple(entry["rolling"]), tuple(entry["sliding"]),
                                  tuple(sorted(entry["held_rows"])), bool(entry["lateral_slides"])))
        axles = {}
        for w in (man.get("model", {}).get("structure", {}) or {}).get("wheels", []) or []:
            if isinstance(w, dict) and "name" in w:
                axles[w["name"]] = w.get("axle")
        signs, owners = [], []
        for r in rows:
            kind, _, what = r.partition("_")
            if kind not in ROW_SIGN or not what:
                raise InputError(f"model {model.name!r}: contact row {r!r} is neither lon_<wheel> nor lat_<axle>")
            signs.append(ROW_SIGN[kind])
            if kind == "lon":
                if what not in wheels:
                    raise InputError(f"model {model.name!r}: row {r!r} names no wheel of {wheels!r}")
                owners.append((what,))
            else:
                on_axle = tuple(w for w in wheels if axles.get(w) == what)
                owners.append(on_axle or wheels)
        if model.all_roll is None or model.all_roll not in names:
            raise InputError(f"the modes {names!r} of model {model.name!r} include none that holds every contact "
                             f"row (all wheels rolling); the estimator needs it")
        # the friction coefficients (the manifest's roles) that are a wheel's one coefficient mu
        friction = {s: model.friction_wheels(s) for s in model.friction_parameters() if model.friction_kind(s) == "mu"}
        if not friction:
            raise InputError(f"model {model.name!r} has no friction parameter (none is used in a wheel's friction)")
        return cls(model.name, wheels, rows, tuple(signs), tuple(owners), tuple(specs), friction, model.all_roll)

    # --- derived tables -------------------------------------------------------------
    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    def mode(self, name: str) -> ModeSpec:
        for m in self.modes:
            if m.name == name:
                return m
        raise InputError(f"unknown mode {name!r}; modes: {', '.join(self.mode_names)}")

    def sliding_rows(self, mode: ModeSpec) -> tuple[int, ...]:
        return tuple(k for k in range(len(self.rows)) if k not in mode.held_rows)

    def status(self, mode: ModeSpec) -> tuple[bool, ...]:
        """Per wheel: does it slide in this mode."""
        return tuple(w in mode.sliding for w in self.wheels)

    def transition_matrix(self, dt: float, rate_on: float, rate_off: float) -> np.ndarray:
        """Pi[i, j] = P(mode j at the end of a step of dt | mode i at its start).

        Each wheel starts to slide at rate rate_on [1/s] and sticks at rate_off,
        independently; modes with the same wheel statuses share their probability.
        Rows are normalised over the modes in the set."""
        return np.array(self._transition(dt, rate_on, rate_off, math.exp, lambda x: x), dtype=float)

    def _transition(self, dt, rate_on, rate_off, exp, wrap, onset=None):
        """The same with any arithmetic (numbers or CasADi SX); onset[i][w], if given, replaces
        the probability that wheel w, rolling in mode i, starts to slide within the step."""
        p_on_const = 1 - exp(-rate_on * dt)
        p_off = 1 - exp(-rate_off * dt)
        st = [self.status(m) for m in self.modes]
        share = [sum(1 for s in st if s == t) for t in st]
        out = []
        for i, si in enumerate(st):
            row = []
            for j, sj in enumerate(st):
                v = wrap(1.0 / share[j])
                for iw, (a, b) in enumerate(zip(si, sj)):
                    p_on = p_on_const if onset is None else onset[i][iw]
                    if not a and not b:
                        v = v * (1 - p_on)
                    elif not a and b:
                        v = v * p_on
                    elif a and not b:
                        v = v * p_off
                    else:
                        v = v * (1 - p_off)
                row.append(v)
            total = row[0]
            for v in row[1:]:
                total = total + v
            out.append([v / total for v in row])
        return out

    def wheel_rows(self, wheel: str) -> tuple[int, ...]:
        return tuple(k for k, ws in enumerate(self.row_wheels) if wheel in ws)
