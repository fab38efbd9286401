"""Coulomb friction (the paper's eq. 25, with the sign that opposes the slip).

A sliding wheel feels F = -mu N w/|w| with w its contact-point velocity (body frame): in two
dimensions (the axle's lateral slip is free) or, when another wheel on its axle rolls and
holds the lateral slip at zero, along its longitudinal direction only, F_Lo = -mu N sign(w_lon).
At zero slip the direction is 0/0: the law is not valid there (the hybrid simulation switches
to a rolling mode first); the zero-safe norm and sign(0) = 0 only make sure no NaN is ever
produced.  A rolling wheel is held against mu_s N, a sliding one feels mu_k N (mu_s = mu_k = mu
with one coefficient, as in the paper).
"""

from __future__ import annotations

from . import Contact, FrictionLaw, LawOps, Sliding


def coulomb_force(ops: LawOps, c: Contact) -> Sliding:
    sq = c.w_lon ** 2 + (c.w_lat ** 2 if c.w_lat is not None else 0)
    speed = ops.let(f"s_{c.tag}", ops.safe_sqrt(sq))
    if c.w_lat is None:
        # 1-D: mu sign(w_lon), whose derivative is exactly zero away from 0 (w/|w| would
        # differentiate to 1/|w| - w^2/|w|^3, zero only up to rounding)
        return Sliding(speed, ops.let(f"mu_dir_lon_{c.tag}", c.mu * ops.sign(c.w_lon)), ops.zero())
    k = ops.let(f"k_{c.tag}", c.mu / speed)
    return Sliding(speed, ops.let(f"mu_dir_lon_{c.tag}", k * c.w_lon), ops.let(f"mu_dir_lat_{c.tag}", k * c.w_lat))


LAW = FrictionLaw("coulomb", "Coulomb friction F = -mu N w/|w| (the paper's eq. 25), with a stick phase: with one "
                             "coefficient mu static = kinetic; with a static mu_s and a kinetic mu_k <= mu_s "
                             "(default mu_s), a rolling contact starts to slide when its friction demand exceeds "
                             "mu_s N, a sliding one feels mu_k N and sticks again only if rolling needs at most "
                             "mu_s N",
                  coulomb_force, static_kinetic=True)
