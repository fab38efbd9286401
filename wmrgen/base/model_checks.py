"""Physical checks of a model file at its default numbers, before any derivation.

A model file that parses can still describe a robot the planar model cannot hold:
two axles at one x, coincident contact points, a kinetic friction coefficient above the
static one, a friction law's fields outside its conditions (friction/: a magic-formula tyre
without a peak or whose force reverses), a gearbox efficiency above 1, no driven wheel, normal loads that
the balance equations cannot determine, or a robot that tips over standing still
(on a slope, at some heading).  Each is refused with the file, the table and the
field.  ``static_loads`` is also the closed form the tests compare the derivation
with (a rigid body at rest: the balance of vertical force, roll and pitch moment).
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import ModelFileError
from .friction import law as friction_law

if TYPE_CHECKING:  # pragma: no cover
    from .spec import Friction, ModelSpec


def law_faults(friction: Friction, p: dict[str, float]) -> list[tuple[str, str, str]]:
    """The violated conditions of a wheel's friction law at parameters p, as (field, value, need):
    the law's own conditions on its fields (friction/: for the magic formula a peak mu N, no
    force reversal, a reference speed)."""
    out = []
    for c in friction_law(friction.law).conditions:
        value = friction.shape(c.key).value(p)
        if not c.margin(value) > 0:
            out.append((c.key, f"{c.key} = {value:g} ({c.why})", c.text))
    return out


def contacts(spec: ModelSpec, p: dict[str, float]) -> list[tuple[str, str, float, float]]:
    """The load-carrying contacts (name, 'wheel' | 'castor', x, y) at parameters p."""
    axle_x = {a.name: a.x.value(p) for a in spec.axles}
    out = [(w.name, "wheel", axle_x[w.axle], w.y.value(p)) for w in spec.wheels]
    out += [(c.name, "castor", c.x.value(p), c.y.value(p)) for c in spec.loaded_castors]
    return out


def balance_rows(spec: ModelSpec) -> tuple[str, ...]:
    """The balance equations that determine the normal loads."""
    return ("vertical", "roll") if spec.assumptions.pitch_ignored else ("vertical", "roll", "pitch")


def mass_points(spec: ModelSpec, p: dict[str, float]) -> list[tuple[float, float, float, float]]:
    """(mass, x, y, z) of every body: platform, payloads and wheels (centres at their radius);
    with lumped_height every z is that height."""
    lumped = spec.assumptions.lumped_height
    axle_x = {a.name: a.x.value(p) for a in spec.axles}
    pts = []
    for b in spec.bodies:
        z = lumped.value(p) if lumped is not None else b.com[2].value(p)  # type: ignore[union-attr]
        pts.append((b.mass.value(p), b.com[0].value(p), b.com[1].value(p), z))
    for w in spec.wheels:
        z = lumped.value(p) if lumped is not None else w.radius.value(p)
        pts.append((w.mass.value(p), axle_x[w.axle], w.y.value(p), z))
    return pts


def static_loads(spec: ModelSpec, p: dict[str, float] | None = None, phi: float = 0.0) -> dict[str, float]:
    """Normal loads at rest (held by the wheels' friction), heading phi on the model's ground.

    Moments about the ground point below C: the tangential contact forces act at ground
    level and have none; gravity acts at every body's mass centre:
        sum_j N_j = g_n M,  sum_j y_j N_j = sum_b m_b (g_n y_b + z_b g_y),
        sum_j x_j N_j = sum_b m_b (g_n x_b + z_b g_x)         (pitch, unless ignored)
    with g_n = g cos(slope) and (g_x, g_y) the in-plane part of gravity in the body frame.
    More contacts than equations: the equal-stiffness (least-squares) loads."""
    p = spec.defaults if p is None else p
    g = spec.ground.gravity.value(p)
    slope = spec.ground.slope.value(p) if spec.ground.slope is not None else 0.0
    direction = spec.ground.slope_direction.value(p) if spec.ground.slope_direction is not None else 0.0
    gn, gx, gy = g * math.cos(slope), g * math.sin(slope) * math.cos(direction - phi), \
        g * math.sin(slope) * math.sin(direction - phi)
    pts = mass_points(spec, p)
    rhs = {"vertical": sum(m * gn for m, *_ in pts),
           "roll": sum(m * (gn * y + z * gy) for m, _, y, z in pts),
           "pitch": sum(m * (gn * x + z * gx) for m, x, _, z in pts)}
    cs = contacts(spec, p)
    rows = balance_rows(spec)
    coeff = {"vertical": [1.0] * len(cs), "roll": [c[3] for c in cs], "pitch": [c[2] for c in cs]}
    A = np.array([coeff[r] for r in rows])
    b = np.array([rhs[r] for r in rows])
    N = np.linalg.lstsq(A, b, rcond=None)[0] if A.shape[1] > A.shape[0] else np.linalg.solve(A, b)
    return {c[0]: float(n) for c, n in zip(cs, N)}


def check_physics(spec: ModelSpec) -> None:
    path, p = spec.path, spec.defaults
    # ---- geometry ------------------------------------------------------------------
    xs = sorted((a.x.value(p), a.name) for a in spec.axles)
    for (x0, a0), (x1, a1) in itertools.pairwise(xs):
        if abs(x1 - x0) < 1e-9:
            raise ModelFileError(path, f"axles[{a1}].x", f"at the same x ({x1:g} m) as axle {a0!r}: put their wheels "
                                                          f"on one axle")
    cs = contacts(spec, p)
    for k, (n0, kind0, x0, y0) in enumerate(cs):
        for n1, kind1, x1, y1 in cs[k + 1:]:
            if math.hypot(x1 - x0, y1 - y0) < 1e-6:
                raise ModelFileError(path, f"{kind1}s[{n1}]", f"its contact point coincides with that of {kind0} "
                                                              f"{n0!r} (a wheel inside another)")
    for w in spec.wheels:  # Coulomb: the kinetic coefficient cannot exceed the static one
        if w.friction.mu_k is not None and w.friction.mu_k.value(p) > w.friction.mu.value(p):
            raise ModelFileError(path, f"wheels[{w.name}].friction.mu_k",
                                 f"the kinetic coefficient ({w.friction.mu_k.value(p):g}) exceeds the static one "
                                 f"mu_s ({w.friction.mu.value(p):g}): need mu_k <= mu_s")
    for w in spec.wheels:  # a friction coefficient is >= 0 (an expression can be negative at the file's numbers)
        for key, q in zip(w.friction.coefficient_keys, (w.friction.mu, w.friction.mu_k)):
            if q is not None and not q.value(p) >= 0:
                raise ModelFileError(path, f"wheels[{w.name}].friction" + (f".{key}" if key else ""),
                                     f"the friction coefficient {key or 'mu'} = {q.value(p):g} at the file's numbers: "
                                     f"need >= 0")
    for w in spec.wheels:  # the law's own conditions (friction/; the magic formula: a peak, no force reversal)
        for key, bad, need in law_faults(w.friction, p):
            raise ModelFileError(path, f"wheels[{w.name}].friction.{key}", f"{bad}: need {need}")
    for m in spec.inductive_motors:  # a current state: L di/dt = V - R i - k_e n thetadot needs L > 0
        inductance = m.inductance
        assert inductance is not None, "inductive_motors are those with an inductance"
        if not inductance.value(p) > 0:
            raise ModelFileError(path, f"motors[{m.name}].inductance",
                                 f"must be > 0 for the current to be a state, got {inductance.value(p):g} "
                                 f"(leave it out, or write 0, for the quasi-static current)")
    for m in spec.motors:  # a gearbox passes at most the motor's torque times the ratio
        if m.efficiency.value(p) > 1.0:
            raise ModelFileError(path, f"motors[{m.name}].efficiency",
                                 f"must be <= 1 (a gearbox cannot add torque), got {m.efficiency.value(p):g}")
    if not spec.driven:
        raise ModelFileError(path, "[[wheels]]", "no wheel is driven (drive = \"torque\"): nothing moves the robot")
    # ---- the load balance ----------------------------------------------------------
    rows = balance_rows(spec)
    n = len(cs)
    coeff = {"vertical": [1.0] * n, "roll": [c[3] for c in cs], "pitch": [c[2] for c in cs]}
    A = np.array([coeff[r] for r in rows])
    rank = np.linalg.matrix_rank(A, tol=1e-9)
    if rank < len(rows):
        if "pitch" in rows:
            raise ModelFileError(path, "assumptions.pitch_ignored",
                                 f"the {n} loaded contacts lie on one line, so they cannot take the pitch moment: "
                                 f"add a loaded castor off the axle (or set pitch_ignored = true)")
        raise ModelFileError(path, "[[wheels]]", "the loaded contacts cannot take the roll moment (they lie on the "
                                                 "centreline): the normal loads are undetermined")
    if n > len(rows) and not spec.assumptions.indeterminate_loads:
        raise ModelFileError(path, "assumptions.indeterminate_loads",
                             f"{n} contacts carry load but there are {len(rows)} balance equations "
                             f"({', '.join(rows)}): the loads are statically indeterminate; say how to share them "
                             f"(indeterminate_loads = \"equal_stiffness\")")
    # ---- standing still --------------------------------------------------------------
    headings = [0.0] if spec.ground.slope is None else list(np.linspace(0.0, 2 * math.pi, 73)[:-1])
    for phi in headings:
        loads = static_loads(spec, p, phi)
        name, low = min(loads.items(), key=lambda kv: kv[1])
        if low <= 0.0:
            where = "ground.slope" if spec.ground.slope is not None else "platform.com"
            at = f" facing {math.degrees(phi):.0f} deg from the slope's x axis" if spec.ground.slope is not None else ""
            raise ModelFileError(path, where, f"the robot tips over standing at rest{at}: contact {name!r} would "
                                              f"carry {low:.3g} N")
