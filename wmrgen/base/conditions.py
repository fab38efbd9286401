"""The conditions a model's numbers must meet: the magic formula's shape bounds, and the
parameter conditions and diagnostics a model generates (derive/contacts/conditions.py) and the
runtime checks (Model.check_parameters, Model.diagnostics).  One table each, read by the
model-file reader's checks (model_checks.py), the derivation and the runtime."""

from __future__ import annotations

# The magic formula's conditions, each strict: (label, field, lower bound, upper bound, why).
# |F| = mu N sin(C atan(phi(lam))), phi = lam - E (lam - atan lam): for E < 1 phi rises from 0
# to infinity, so C atan(phi) runs over [0, C pi/2); it reaches pi/2 (the peak mu N) only if
# C > 1 and stays below pi (no reversal of the force: F . w <= 0) only if C < 2.  (E = 1 caps
# phi at pi/2 and the peak is missed unless C >= 1.565; E > 1 turns phi back.)
MAGIC_CONDITIONS = (
    ("C_above_1", "C", 1.0, None, "no peak"),
    ("C_below_2", "C", None, 2.0, "the force reverses at large slip"),
    ("E_below_1", "E", None, 1.0, "the force misses its peak or reverses at large slip"),
    ("B_positive", "B", 0.0, None, "no slip stiffness"),
    ("B_lat_positive", "B_lat", 0.0, None, "no lateral slip stiffness"),
    ("v_low_positive", "v_low", 0.0, None, "the reference speed can vanish at rest"),
)


# The parameter conditions a model can generate (derive/contacts/conditions.py, the functions of
# the same names) and the runtime checks (Model.check_parameters): name -> (strict, what fails).
# A strict condition holds where its value is > 0, the others where it is >= 0.  Each is a
# refusal: parameters failing it cannot be simulated.
PARAMETER_CONDITIONS = {
    "friction_order": (False, "the kinetic friction coefficient exceeds the static one (need mu_k <= mu_s)"),
    "magic_shape": (True, "the magic-formula tyre law needs " + ", ".join(
        f"{k} > {lo:g}" if lo is not None else f"{k} < {hi:g}" for _, k, lo, hi, _ in MAGIC_CONDITIONS)),
    "winding_inductance": (True, "a motor whose current is a state needs an inductance L > 0"),
}

# Diagnostics a model generates with its conditions (output of `parameter_check`; derive/contacts/
# conditions.py), reported (Model.diagnostics, `wmrgen info`), never refused: name -> (strict,
# what it means when it fails).  The load-transfer bound (eq. 26) is only sufficient: past it the
# loads of some sliding mode may be non-unique, but a run whose loads stay positive is valid,
# and one whose load reaches zero ends as tipped (the load crossings watch every mode).
PARAMETER_DIAGNOSTICS = {
    "margin": (True, "past the load-transfer bound (eq. 26, a sufficient condition): the normal loads of some "
                     "sliding mode may be non-unique; a run ends as tipped where a load reaches zero"),
}


def condition_margin(value: float, lower: float | None, upper: float | None) -> float:
    """A strict condition's margin, > 0 when it holds (value - lower, or upper - value)."""
    if lower is not None:
        return value - lower
    assert upper is not None, "a condition has a lower or an upper bound"
    return upper - value


def condition_text(field: str, lower: float | None, upper: float | None) -> str:
    return f"{field} > {lower:g}" if lower is not None else f"{field} < {upper:g}"
