"""Regularized Coulomb friction F = -mu N w / sqrt(|w|^2 + eps^2), eps a parameter.

Smooth everywhere and without a stick phase (a single-mode model: every wheel always slides):
a separate, named law, never a silent epsilon.  The castors' rolling resistance and the
optimal-control export's smooth traction use the same force with their own eps.
"""

from __future__ import annotations

from ..fields import FieldSpec
from . import Contact, FrictionLaw, LawOps, Sliding


def smooth_force(ops: LawOps, c: Contact) -> Sliding:
    sq = c.w_lon ** 2 + (c.w_lat ** 2 if c.w_lat is not None else 0)
    norm = ops.let(f"s_{c.tag}", ops.sqrt(sq + c.shape["eps"] ** 2))
    k = ops.let(f"k_{c.tag}", c.mu / norm)
    dir_lon = ops.let(f"mu_dir_lon_{c.tag}", k * c.w_lon)
    dir_lat = ops.let(f"mu_dir_lat_{c.tag}", k * c.w_lat) if c.w_lat is not None else ops.zero()
    return Sliding(ops.sqrt(sq), dir_lon, dir_lat)


LAW = FrictionLaw("smooth", "regularized Coulomb friction F = -mu N w / sqrt(|w|^2 + eps^2), eps > 0 a speed "
                            "[m/s]: no stick phase, a single-mode model (for optimal control)",
                  smooth_force, fields=(FieldSpec("eps", "quantity", "m/s", "positive",
                                                  meaning="regularization speed of the smooth friction law"),),
                  single_mode=True, mode_doc="every wheel slides with the regularized Coulomb law -mu N w / "
                                             "sqrt(|w|^2 + eps^2) (a single-mode model)")
