"""The hybrid automaton as data: modes, guards with their roles, thresholds.

Every switching rule of wmrgen is here or in functions.py, and nowhere else: the
simulation routes (the C core, the CVODES and scipy cross-checks, the embedded
stepper) read this spec from the manifest (or the C tables written from it) and call
the generated functions; none decodes a role from a label or holds a threshold of its
own.

A guard's crossing value is dimensionless and positive while the mode is valid:

    stick_margin  (mu N - |F|) / (mu N + floor M g)   a rolling contact's friction margin
    slip_speed    (|w| - v_stick) / v_seed           a sliding wheel's slip speed
    load          N / (M g)                          a normal load (zero: the robot tips)

A guard triggers when its value goes from > 0 to <= 0 (a value that starts <= 0 is
armed only once it has been positive).  Ties are decided on these values, so that
margins in newtons and speeds in m/s are never compared.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..contacts.modes import held_rows, wheel_rows
from ..derivation import Derivation

ROLES = ("stick_margin", "slip_speed", "load")  # the guards that end a mode ("report" guards do not)
ROLE_CODE = {"stick_margin": 1, "slip_speed": 2, "load": 3}

# The thresholds of the mode selection and the guards, in the order of the vector h the
# generated functions take, with defaults per kind of integration: the adaptive routes
# (the C core's DOP853, CVODES, scipy) resolve slip speeds of 1e-6 m/s; a fixed-step
# integrator (the embedded stepper, double or float) cannot: a 2-D Coulomb direction
# relaxes at a rate ~ mu N |G| / |slip| (G the contacts' inverse mass), ~1e6 /s at a
# 1e-5 m/s seed, far beyond an explicit step of 1 ms; and single precision rounds the slip
# velocities of a robot at 10 m/s to about 1e-6 m/s.  So the stepper's thresholds sit
# 100x higher.  The tie tolerance is the same for both: it must lie well above the noise
# that tells mirror-image wheels apart where they are equal in exact arithmetic -- rounding,
# and a route's own error on the stiff relaxation of a small 2-D slip (scipy's DOP853 put
# 4e-6 between the two stick-speed crossing values of the symmetric stick-slip cycles, the
# compiled core 4e-10) -- and well below what tells real events apart (1e-4 is 1e-9 m/s of
# slip speed at the adaptive v_seed, 0.01 % of a friction limit).
THRESHOLDS = (
    ("v_stick", 1e-6, 1e-4, "m/s", "slip speed below which a sliding wheel is tested for rolling"),
    ("v_seed", 1e-5, 1e-3, "m/s", "seed slip of a wheel that starts to slide: the Coulomb direction there"),
    ("hold", 3.0, 3.0, "1", "a row a mode holds may slip by at most hold * v_seed when it is entered (hold * "
                            "v_stick if the row was free in the previous mode: a sliding contact rolls again only "
                            "when its own slip has vanished)"),
    ("seed_below", 2.0, 2.0, "1", "a wheel that slides in the new mode is seeded if its slip speed is below "
                                  "seed_below * v_seed"),
    ("tie", 1e-4, 1e-4, "1", "a mode is entered only with every crossing value at least tie: a guard nearer "
                             "zero would end it at once (two wheels at their limits together both slide); "
                             "crossing values and mode scores within tie of each other are equal: the first in "
                             "the spec's order is taken"),
    ("floor", 1e-6, 1e-6, "1", "friction limits are measured against mu N + floor M g (zero friction stays finite)"),
)
KINDS = ("adaptive", "fixed_step")  # the columns of THRESHOLDS
H_NAMES = tuple(t[0] for t in THRESHOLDS)

# The statuses of the compiled core (_init, _step, _run), in code order: the C enum, the
# status names and every route's reading of a status come from this table (the manifest's
# hybrid "statuses").  A status may carry the APPROXIMATE bit (a fixed step hit its bound).
CORE_STATUSES = (
    ("OK", "done, no switch"),
    ("SWITCHED", "done, with at least one mode switch"),
    ("TIPPED", "a normal load reached zero (or is <= 0 in the mode select would take, also at init): the planar "
               "model is invalid from here"),
    ("NO_MODE", "no contact mode is consistent at a switching point (or at init)"),
    ("BAD_INPUT", "non-finite x, u, p or h, h <= 0, a bad mode or bad options, a mode whose system is singular at "
                  "p (a structured core); the fixed-step stepper: also a state that became non-finite"),
    ("SWITCH_LIMIT", "more switches than allowed (chattering; see max_switches*)"),
    ("MAX_STEPS", "the adaptive run: more than max_steps steps, accepted and rejected"),
    ("STEP_UNDERFLOW", "the adaptive run: the error test failed at every step size down to the smallest (10 ulp "
                       "of max(|t|, |t_end|)): tolerances beyond double precision, or a discontinuity of the "
                       "right-hand side no guard reports"),
    ("NOT_FINITE", "the adaptive run: the state or its rate was non-finite at every step size down to the "
                   "smallest at t"),
    ("RECORD_FULL", "the adaptive run: the record had no room for every sample (the run went on to its end and "
                    "its summary is complete; the samples stop where the record filled)"),
)
STATUS_MASK, APPROXIMATE = 15, 16  # status & STATUS_MASK is one of CORE_STATUSES; APPROXIMATE a bit
assert len(CORE_STATUSES) <= STATUS_MASK + 1 and APPROXIMATE > STATUS_MASK

# The per-sample fields a simulation records besides the state, in this order (each mode's
# <mode>_outputs has them, of the same size in every mode); a record row is
# [u, these..., kinetic energy] in every route.
RECORD_FIELDS = ("slip_velocity", "normal_load", "traction", "contact_force", "friction", "power")


def h_index(name: str) -> int:
    return H_NAMES.index(name)


def defaults(kind: str = "adaptive") -> list[float]:
    k = 1 + KINDS.index(kind)
    return [float(t[k]) for t in THRESHOLDS]


@dataclass(frozen=True)
class Crossing:
    label: str
    role: str
    contact: str
    guard: int  # index in the mode's guard output


@dataclass(frozen=True)
class HybridMode:
    name: str
    index: int  # position in the manifest's mode list
    held: tuple[int, ...]  # wheel rows held (indices into spec rows)
    sliding: tuple[tuple[str, str, bool], ...]  # (wheel, its axle, slides laterally)
    crossings: tuple[Crossing, ...]

    @property
    def rank(self) -> int:
        return len(self.held)


@dataclass(frozen=True)
class HybridSpec:
    rows: tuple[str, ...]  # the wheel rows: lon_<w>..., lat_<a>...
    wheels: tuple[str, ...]
    contacts: tuple[str, ...]  # load-carrying contacts (the load guards' order)
    modes: tuple[HybridMode, ...]  # manifest order
    order: tuple[int, ...]  # selection order: most rows held first, manifest order among equals

    def as_dict(self) -> dict:
        return {
            "rows": list(self.rows), "wheels": list(self.wheels), "contacts": list(self.contacts),
            "roles": {r: ROLE_CODE[r] for r in ROLES},
            "thresholds": [{"name": t[0], "adaptive": t[1], "fixed_step": t[2], "unit": t[3], "meaning": t[4]}
                           for t in THRESHOLDS],
            "selection_order": [self.modes[k].name for k in self.order],
            "record_fields": list(RECORD_FIELDS),
            "statuses": [{"name": n, "code": k, "meaning": doc} for k, (n, doc) in enumerate(CORE_STATUSES)],
            "status_mask": STATUS_MASK, "approximate_bit": APPROXIMATE,
            "modes": [{"name": m.name, "held_rows": list(m.held),
                       "sliding": [{"wheel": w, "axle": a, "lateral": lat} for w, a, lat in m.sliding],
                       "crossings": [{"label": c.label, "role": c.role, "contact": c.contact, "guard": c.guard}
                                     for c in m.crossings]} for m in self.modes],
        }


def hybrid_spec(d: Derivation) -> HybridSpec:
    spec = d.spec
    axle_of = {w.name: w.axle for w in spec.wheels}
    smooth = spec.single_mode_wheels
    modes = []
    for k, m in enumerate(d.modes):
        guards = d.programs[m.name].meta["guards"]
        # exits first (margins, speeds), then the loads; report guards take no part
        cross = [Crossing(g["label"], g["role"], g["contact"], i) for i, g in enumerate(guards)
                 if g["role"] in ("stick_margin", "slip_speed")]
        cross += [Crossing(g["label"], g["role"], g["contact"], i) for i, g in enumerate(guards) if g["role"] == "load"]
        # (a wheel with the smooth or magic law is not a Coulomb sliding contact: no seed, no stick test)
        sliding = tuple((w, axle_of[w], m.slides_laterally(axle_of[w])) for w in m.sliding if w not in smooth)
        modes.append(HybridMode(m.name, k, tuple(sorted(held_rows(spec, m))), sliding, tuple(cross)))
    order = tuple(sorted(range(len(modes)), key=lambda k: -modes[k].rank))
    return HybridSpec(tuple(wheel_rows(spec)), tuple(w.name for w in spec.wheels), tuple(d.mech.loads.contacts),
                      tuple(modes), order)
