"""The hybrid automaton's functions, generated once and called by every route.

* ``<mode>_crossing(x, u, p, h)``: the dimensionless crossing values of the mode's exit
  and tip guards (spec.py), positive while the mode holds, and the ground force of every
  wheel (F_Lo, F_La per wheel: what select needs to seed a wheel that starts to slide);
* ``<mode>_crossing_post(x, u, p, h, normal_load, contact_force)``: the same two outputs from
  the mode's normal loads N and row forces Lambda given as inputs (any solve of the mode, e.g.
  the structured kernel's numeric one, wmrgen/structured.py): small, as it holds no solve;
* ``select(x, u, p, h, f_prev, prev_mode)``: the mode to continue in at a switching
  point and the state after the reset, by the rules below.

The selection (the paper's Sec. III made per wheel, with the conditions the paper leaves
out):
1. a candidate mode must find the rows it holds (nearly) at rest: |slip| <= hold v_seed for
   a row held in the previous mode (or at the start), |slip| <= hold v_stick for a row
   that was free -- a sliding contact rolls again only once its own slip has vanished,
   not because another contact switched while its seed slip was still small (without
   this, four wheels breaking away together chatter between front and rear);
2. a wheel that starts to slide -- it rolled in the previous mode (prev_mode; at the
   start every wheel counts as rolling) and its slip speed is below seed_below v_seed --
   gets a seed slip v_seed along the ground force that held it just before the switch
   (f_prev; at the start, the force rolling would need), so the Coulomb direction is
   defined.  A wheel that slid before is never re-seeded: if it cannot roll when its slip
   vanishes, select returns the same mode, and the slip passes through zero (the route
   continues without a switch) -- or it lingers below v_stick, its friction at the limit,
   and the routes ask select again after every step until rolling fits (the stick test
   above) or the slip grows back past v_stick;
3. the velocities are reset in the mass metric (velocity_reset: held rows projected to
   zero slip, seeded rows set; the kinetic energy never grows);
4. at the reset state every crossing value must be at least tie (friction margins: the
   stick test -- the rolling forces inside the friction limits; loads positive; the slip
   speeds of seeded wheels): a guard within tie of zero would end the mode at once, so
   two wheels reaching their limits together (a straight-line onset) both slide.  The
   slip speed of a wheel that slid before is exempt: it is passing through zero;
5. among the candidates that pass, the one holding the most rows; among equals the one
   with the largest smallest crossing value (dimensionless, so margins and speeds are
   never compared in their units), values within tie counting as equal (the earlier mode
   in the order wins: mirror-image modes of a symmetric robot, e.g. a skid-steer's front
   or rear axle sliding first, are chosen alike on every route).  None passing: mode -1
   (no consistent mode);
6. mode -1 is told apart: if a mode would pass rule 4 without its load crossings (the first
   such mode in the order: the most rows held), the robot tips there -- a normal load of
   that mode is <= 0 -- and the output ``tip`` names the mode (the routes name the load: its
   smallest load crossing); otherwise ``tip`` is -1: the state is inconsistent (no mode
   holds its rows at rest or fits its friction).
"""

from __future__ import annotations

import casadi as ca

from ..backends.casadi_program import program_function
from ..contacts.dynamics import POST_OUTPUTS
from ..derivation import Derivation
from .spec import H_NAMES, HybridMode, HybridSpec, h_index


def crossing_values(m: HybridMode, g, s, h):
    """The dimensionless crossing values of mode m from its guards g and their scales s (the
    mode program's guard and guard_scale outputs) and the thresholds h: a friction margin over
    its limit plus floor times the weight, a slip speed's excess over v_stick in units of
    v_seed, a load over the weight."""
    weight = next(s[c.guard] for c in m.crossings if c.role == "load")
    vals = []
    for c in m.crossings:
        if c.role == "stick_margin":
            vals.append(g[c.guard] / (s[c.guard] + h[h_index("floor")] * weight))
        elif c.role == "slip_speed":
            vals.append((g[c.guard] - h[h_index("v_stick")]) / h[h_index("v_seed")])
        else:
            vals.append(g[c.guard] / s[c.guard])
    return ca.vertcat(*vals)


def crossing_functions(d: Derivation, hs: HybridSpec) -> dict[str, ca.Function]:
    """Per mode ``<mode>_crossing(x, u, p, h)``, from the mode's closed form, and
    ``<mode>_crossing_post(x, u, p, h, normal_load, contact_force)``, the same values from
    the mode's normal loads and row forces given as inputs (from the structured solve,
    wmrgen/structured.py): the same guards (contacts/dynamics.py contact_terms) and the same
    scaling (crossing_values), without the mode's solve."""
    nx, nu, npar = len(d.spec.state_labels), len(d.spec.input_labels), len(d.spec.parameters)
    nh, nw = len(H_NAMES), len(spec_wheels(d))
    out = {}
    for m in hs.modes:
        gfun = program_function(d.programs[m.name], f"{m.name}_guards", list(POST_OUTPUTS))
        x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar), ca.SX.sym("h", nh)
        g, s, traction = gfun(x, u, p)
        out[f"{m.name}_crossing"] = ca.Function(f"{m.name}_crossing", [x, u, p, h],
                                                [crossing_values(m, g, s, h), traction[:2 * nw]],
                                                ["x", "u", "p", "h"], ["crossing", "wheel_force"], {"cse": True})
        post = d.post[m.name]
        pfun = program_function(post, f"{m.name}_post", list(POST_OUTPUTS))
        N, Lam = ca.SX.sym("normal_load", len(post.inputs["normal_load"])), \
            ca.SX.sym("contact_force", len(post.inputs["contact_force"]))
        g, s, traction = pfun(x, u, p, N, Lam)
        out[f"{m.name}_crossing_post"] = ca.Function(
            f"{m.name}_crossing_post", [x, u, p, h, N, Lam], [crossing_values(m, g, s, h), traction[:2 * nw]],
            ["x", "u", "p", "h", "normal_load", "contact_force"], ["crossing", "wheel_force"], {"cse": True})
    return out


def first_crossing_function(hs: HybridSpec) -> ca.Function:
    """first_crossing(c, armed, passage, h) -> (value, index): the smallest armed crossing
    value of a mode and which one it is -- the one tie rule of every route, in either
    precision.  c is padded to the longest mode's count; passage holds, per crossing, the
    value of a slip that passed near zero inside the step (a sliding wheel's chord test,
    see the routes; 1e30 where none), which counts where it is below the crossing value.
    Among the armed values within tie of the smallest, the first in the mode's order is
    taken: two wheels reaching their limits (or their stick speeds) together, as a
    symmetric robot's do, are reported alike on every route, whatever the rounding and the
    route's own error.  index -1 (and value 1e30): none armed."""
    n = max(len(m.crossings) for m in hs.modes)
    c, armed, passage = ca.SX.sym("c", n), ca.SX.sym("armed", n), ca.SX.sym("passage", n)
    h = ca.SX.sym("h", len(H_NAMES))
    big = ca.SX(1e30)
    vals = [ca.if_else(armed[k] > 0.5, ca.fmin(c[k], passage[k]), big) for k in range(n)]
    best = vals[0]
    for v in vals[1:]:
        best = ca.fmin(best, v)
    index = ca.SX(-1)
    for k in reversed(range(n)):
        index = ca.if_else(ca.logic_and(armed[k] > 0.5, vals[k] <= best + h[h_index("tie")]), k, index)
    return ca.Function("first_crossing", [c, armed, passage, h], [best, index], ["c", "armed", "passage", "h"],
                       ["value", "index"], {"cse": True})


def spec_wheels(d: Derivation):
    return d.spec.wheels


def select_function(d: Derivation, hs: HybridSpec, fns: dict[str, ca.Function]) -> ca.Function:
    """The mode selection as an MX function over the generated functions (see the module doc)."""
    spec = d.spec
    nx, nu, npar = len(spec.state_labels), len(spec.input_labels), len(spec.parameters)
    nh, nw, nr = len(H_NAMES), len(hs.wheels), len(hs.rows)
    x, u = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    p, h = ca.MX.sym("p", npar), ca.MX.sym("h", nh)
    f_prev, prev = ca.MX.sym("f_prev", 2 * nw), ca.MX.sym("prev_mode", 1)
    v_seed, hold, seed_below, tie = (h[h_index(n)] for n in ("v_seed", "hold", "seed_below", "tie"))
    s = fns["slip_velocities"](x, p)
    reset = fns["velocity_reset"]
    # The forces the wheels had before the switch; at the start, those rolling would need.
    x_all = reset(x, ca.DM.ones(nr), ca.DM.zeros(nr), p)[0]
    # (a model without a rolling mode -- the smooth or magic law -- seeds nothing: no forces needed)
    start_forces = fns["noslip_crossing"](x_all, u, p, h)[1] if "noslip_crossing" in fns else ca.MX(2 * nw, 1)
    smooth = spec.single_mode_wheels
    started = prev >= 0
    F = ca.if_else(started, f_prev, start_forces)
    # whether each wheel rolled in the previous mode (at the start: all count as rolling)
    rolled = {}
    for w in hs.wheels:
        flag = ca.logic_not(started)
        for j, pm in enumerate(hs.modes):
            if w not in [sw for sw, _, _ in pm.sliding]:
                flag = ca.logic_or(flag, prev == j)
        rolled[w] = flag
    row = {name: k for k, name in enumerate(hs.rows)}
    wheel_index = {w: k for k, w in enumerate(hs.wheels)}
    axle_wheels: dict[str, list[str]] = {}
    for wheel in spec.wheels:
        axle_wheels.setdefault(wheel.axle, []).append(wheel.name)

    # whether each row was held in the previous mode (at the start: all count as held)
    held_before = []
    for k in range(nr):
        flag = ca.logic_not(started)
        for j, pm in enumerate(hs.modes):
            if k in pm.held:
                flag = ca.logic_or(flag, prev == j)
        held_before.append(flag)
    v_stick = h[h_index("v_stick")]

    candidates = []
    for m in hs.modes:
        ok = ca.MX(1)
        for k in m.held:  # 1: the held rows at rest
            bound = ca.if_else(held_before[k], hold * v_seed, hold * v_stick)
            ok = ca.logic_and(ok, ca.fabs(s[k]) <= bound)
        sel = [ca.MX(1.0) if k in m.held else ca.MX(0.0) for k in range(nr)]
        tgt = [ca.MX(0.0) for _ in range(nr)]
        for w, a, lateral in m.sliding:  # 2: the seeds
            if w in smooth:  # a regularized (or magic-formula) contact needs no direction at zero slip
                continue
            kl, ka, kw = row[f"lon_{w}"], row[f"lat_{a}"], wheel_index[w]
            F_lo = F[2 * kw]
            if lateral:
                new = ca.logic_and(rolled[w], ca.sqrt(s[kl] ** 2 + s[ka] ** 2) < seed_below * v_seed)
                F_lat = sum(F[2 * wheel_index[o] + 1] for o in axle_wheels[a])
                F_lon_axle = sum(F[2 * wheel_index[o]] for o in axle_wheels[a])
                n = ca.sqrt(F_lo ** 2 + F_lat ** 2)
                n_axle = ca.sqrt(F_lon_axle ** 2 + F_lat ** 2)
                # slip (delta_dot, zeta_dot) along (F_Lo, -F_La): F_Lo = +mu N delta_dot/|w|, F_La = -mu N zeta_dot/|w|
                tgt[kl] = ca.if_else(new, v_seed * F_lo / ca.if_else(n > 0, n, 1.0), tgt[kl])
                sel[kl] = ca.if_else(new, 1.0, sel[kl])
                tgt[ka] = ca.if_else(new, -v_seed * F_lat / ca.if_else(n_axle > 0, n_axle, 1.0), tgt[ka])
                sel[ka] = ca.if_else(new, 1.0, sel[ka])
            else:
                new = ca.logic_and(rolled[w], ca.fabs(s[kl]) < seed_below * v_seed)
                tgt[kl] = ca.if_else(new, ca.if_else(F_lo >= 0, v_seed, -v_seed), tgt[kl])
                sel[kl] = ca.if_else(new, 1.0, sel[kl])
        sel_v, tgt_v = ca.vertcat(*sel), ca.vertcat(*tgt)
        c = fns[f"{m.name}_crossing"](reset(x, sel_v, tgt_v, p)[0], u, p, h)[0]  # 3: the reset state
        score = ca.MX(1e30)
        loaded = ca.MX(1)  # the load crossings clear of zero (apart: a tip is told from an inconsistency)
        for k, cr in enumerate(m.crossings):  # 4: every crossing value clear of zero
            if cr.role == "slip_speed":
                # a wheel that slid before keeps sliding through zero slip (not re-seeded):
                # its slip-speed crossing is below zero here and re-arms once it is > 0
                clear = ca.logic_or(c[k] >= tie, ca.logic_not(rolled[cr.contact]))
                ok = ca.logic_and(ok, clear)
                score = ca.fmin(score, ca.if_else(rolled[cr.contact], c[k], 1e30))
            elif cr.role == "load":
                loaded = ca.logic_and(loaded, c[k] >= tie)
            else:
                ok = ca.logic_and(ok, c[k] >= tie)
                score = ca.fmin(score, c[k])
        candidates.append((m, sel_v, tgt_v, ca.logic_and(ok, loaded), score, ok))

    # 5: the most rows held, then the largest score (the order is by rows held)
    found, best_rank, best_score = ca.MX(0), ca.MX(-1), ca.MX(-1e30)
    mode, sel_best, tgt_best = ca.MX(-1), ca.MX(ca.DM.zeros(nr)), ca.MX(ca.DM.zeros(nr))
    for k in hs.order:
        m, sel_v, tgt_v, ok, score, _ = candidates[k]
        # (a score within tie of the best is a tie, kept by the earlier mode: a symmetric
        # robot's mirror-image modes are then chosen alike on every route and in either precision)
        take = ca.logic_and(ok, ca.logic_or(ca.logic_not(found),
                                            ca.logic_and(best_rank == m.rank, score > best_score + tie)))
        mode = ca.if_else(take, float(m.index), mode)
        sel_best = ca.if_else(take, sel_v, sel_best)
        tgt_best = ca.if_else(take, tgt_v, tgt_best)
        best_score = ca.if_else(take, score, best_score)
        best_rank = ca.if_else(take, float(m.rank), best_rank)
        found = ca.logic_or(found, take)
    x_new = reset(x, sel_best, tgt_best, p)[0]
    # 6: no mode passes, but one would if its loads were clear of zero: the robot tips here (a
    # load <= 0 in it).  tip = the first such mode in the order (the most rows held); -1
    # otherwise -- also when no mode passes even without the loads (an inconsistent state).
    # Which load vanishes the routes read from that mode's crossing values (its smallest load
    # crossing).  (Kept small: the embedded stepper carries select.)
    tip = ca.MX(-1)
    for k in reversed(hs.order):
        m, _, _, _, _, ok_but_loads = candidates[k]
        tip = ca.if_else(ok_but_loads, float(m.index), tip)
    tip = ca.if_else(found, -1.0, tip)
    return ca.Function("select", [x, u, p, h, f_prev, prev], [mode, x_new, best_score, tip],
                       ["x", "u", "p", "h", "f_prev", "prev_mode"], ["mode", "x_new", "score", "tip"])
