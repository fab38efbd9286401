"""What the Python routes (CVODES, scipy) share: the generated functions they call and
the protocol at an event, the same as the C core's (derive/backends/c/templates/hybrid.c.in):

* a crossing value triggers when it goes from > 0 to <= 0; a value that is <= 0 when a
  mode is entered is armed only once it has been > 0;
* at a trigger: a load crossing ends the run (the robot tips); otherwise the generated
  ``select`` chooses the mode and the reset state -- the same mode means no switch, and
  the crossing is disarmed until it is > 0 again;
* a slip-speed crossing that select answered with the same mode (a wheel whose slip fell
  below v_stick cannot roll yet) lingers: select is asked again at the end of every step
  while it is <= 0, so the wheel rolls as soon as rolling fits.

No switching rule is here: the rules are in ``select`` and the crossing functions.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import Model
from .spec import LOAD, SLIP_SPEED, HybridSpec

Values = np.ndarray | Sequence[float]  # what the CasADi functions take: an array or a list of numbers
Maps = dict[tuple[int, int], tuple[ca.Function, ca.Function]]  # (id of a function, width) -> (it, its map)

BLOCK = 64  # the most points one mapped call of a generated function evaluates (Hybrid.many)


@dataclass
class Hybrid:
    """The generated functions of a model the Python routes call, as CasADi functions."""

    model: Model
    spec: HybridSpec

    def __post_init__(self) -> None:
        m = self.model
        self.select = m.function("select")
        self.crossing = {mode.name: m.function(f"{mode.name}_crossing") for mode in self.spec.modes}
        self.rhs_power = {mode.name: m.function(f"{mode.name}_rhs_power") for mode in self.spec.modes}
        self.reset = m.function("velocity_reset")
        self.slip = m.function("slip_velocities")
        self.energy = m.function("energy")
        self.first = m.function("first_crossing")
        self.maxc = self.first.size1_in(0)
        nr = len(self.spec.rows)
        self.held = {mode.name: np.array([1.0 if k in mode.held else 0.0 for k in range(nr)])
                     for mode in self.spec.modes}
        self._maps: Maps = {}  # (id of a function, width) -> (the function, its map over width points)

    def many(self, f: ca.Function, *args: np.ndarray, maps: Maps | None = None) -> list[np.ndarray]:
        """f (a CasADi function) at many points at once: each argument is a matrix with one
        column per point, or a vector the same for all; one call of f.map per block of
        points (blocks of BLOCK, the last padded with its last point).  The maps are kept
        in `maps` (by default this object's, for the model's generated functions; a run's
        own torque law passes its own)."""
        maps = self._maps if maps is None else maps
        n = max(a.shape[1] for a in args if getattr(a, "ndim", 1) == 2)
        width = min(BLOCK, 1 << max(n - 1, 0).bit_length())
        entry = maps.get((id(f), width))
        if entry is None or entry[0] is not f:  # (f is kept: its id is not reused meanwhile)
            entry = maps[(id(f), width)] = (f, f.map(width))
        mapped = entry[1]
        outs: list[list[np.ndarray]] = [[] for _ in range(f.n_out())]
        for start in range(0, n, width):
            stop = min(start + width, n)
            block = []
            for a in args:
                if getattr(a, "ndim", 1) == 2:
                    b = a[:, start:stop]
                    if stop - start < width:
                        b = np.hstack([b, np.repeat(b[:, -1:], width - (stop - start), axis=1)])
                    block.append(b)
                else:
                    block.append(a)
            res = mapped(*block)
            res = res if isinstance(res, (list, tuple)) else [res]
            for o, r in zip(outs, res):
                o.append(np.array(r).reshape(-1, width)[:, :stop - start])
        return [np.hstack(o) for o in outs]

    def crossings(self, mode: str, x: Values, u: Values, p: Values, h: Values
                  ) -> tuple[np.ndarray, np.ndarray]:
        c, f = self.crossing[mode](x, u, p, h)
        return np.array(c).ravel(), np.array(f).ravel()

    def first_crossing(self, c: np.ndarray, armed: np.ndarray, h: Values, passage: np.ndarray | None = None
                       ) -> tuple[float, int]:
        """The smallest armed crossing value (or slip passage, per crossing: passage_values)
        and its index (-1: none armed), by the generated first_crossing (its tie rule)."""
        n = len(c)
        cc = np.full(self.maxc, 1e30)
        aa = np.zeros(self.maxc)
        pp = np.full(self.maxc, 1e30)
        cc[:n], aa[:n] = c, armed
        if passage is not None:
            pp[:n] = passage
        v, k = self.first(cc, aa, pp, h)
        return float(v), int(float(k))

    def choose(self, x: Values, u: Values, p: Values, h: Values, f_prev: Values,
               prev: int) -> tuple[int, np.ndarray, tuple[int, int]]:
        """The generated select: (mode, reset state, tip); mode -1 with tip = (mode, load
        crossing), both >= 0: the robot tips there (select's tip mode, and its smallest load
        crossing at x, as the C core's tip_mode); tip (-1, -1): no mode is consistent."""
        mode, x_new, _, tip = self.select(x, u, p, h, f_prev, float(prev))
        m, tm = int(float(mode)), int(float(tip))
        lost = -1
        if m < 0 and 0 <= tm < len(self.spec.modes):
            name = self.spec.modes[tm].name
            c, _ = self.crossings(name, x, u, p, h)
            loads = [k for k, cr in enumerate(self.spec.modes[tm].crossings) if cr.role == LOAD]
            lost = min(loads, key=lambda k: (c[k], k)) if loads else -1
        return m, np.array(x_new).ravel(), (tm if lost >= 0 else -1, lost)

    def slips(self, x: Values, p: Values) -> np.ndarray:
        return np.array(self.slip(x, p)).ravel()

    def project_samples(self, ys: list[np.ndarray], modes: list[int], p: Values,
                        skip: Iterable[int] = ()) -> None:
        """Project each sample's state (in place; the work integrals after it untouched) onto
        the rows its mode holds, by the generated velocity_reset to zero slip there: a
        sample of an interpolant inside a long step then does not show the interpolant's
        error as a held row's slip (the compiled core records its samples the same way).  skip:
        the indices of samples kept as they are (the sample of a mode it tips entering)."""
        nx, nr = self.reset.size1_in(0), len(self.spec.rows)
        skipped = set(skip)
        for k in {int(m) for m in modes}:
            held = self.held[self.spec.modes[k].name]
            idx = [i for i, m in enumerate(modes) if int(m) == k and i not in skipped]
            if not held.any() or not idx:
                continue
            X = np.array([ys[i][:nx] for i in idx]).T
            out = self.many(self.reset, X, held, np.zeros(nr), np.asarray(p, float))[0]
            for j, i in enumerate(idx):
                ys[i][:nx] = out[:, j]

    def kinetic(self, x: Values, p: Values) -> float:
        return float(self.energy(x, p))


def passage_values(spec: HybridSpec, mode: str, s0: np.ndarray, s1: np.ndarray, h: list[float]) -> np.ndarray:
    """The C core's passage(): per crossing of the mode, the closest approach to zero of the
    chord between two slip vectors of the sliding wheel whose slip-speed crossing it is, as
    a crossing value; 1e30 for the other crossings and where no slip comes near.  The
    generated first_crossing takes it."""
    rows = {r: k for k, r in enumerate(spec.rows)}
    m = spec.mode(mode)
    v_stick, v_seed = h[spec.threshold_names.index("v_stick")], h[spec.threshold_names.index("v_seed")]
    out = np.full(len(m.crossings), 1e30)
    for w, lat in zip(m.sliding, m.lateral):
        k = next((j for j, cr in enumerate(m.crossings) if cr.role == SLIP_SPEED and cr.contact == w), -1)
        kl = rows[f"lon_{w}"]
        ka = rows[lat] if lat else None
        a = np.array([s0[kl], s0[ka] if ka is not None else 0.0])
        d = np.array([s1[kl], s1[ka] if ka is not None else 0.0]) - a
        dd = float(d @ d)
        if k < 0 or not dd > 0:
            continue
        tau = -float(a @ d) / dd
        if not 0 < tau < 1:
            continue
        out[k] = (float(np.hypot(*(a + tau * d))) - v_stick) / v_seed
    return out


def is_load(spec: HybridSpec, mode: str, k: int) -> bool:
    return spec.mode(mode).crossings[k].role == LOAD
