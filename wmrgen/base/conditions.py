"""The conditions a model's numbers must meet: the parameter conditions and diagnostics a model
generates (derive/contacts/conditions.py) and the runtime checks (Model.check_parameters,
Model.diagnostics).  One table each, read by the derivation and the runtime; the friction laws'
own conditions are the laws' (friction/)."""

from __future__ import annotations

from .friction import laws


def parameter_conditions() -> dict[str, tuple[bool, str]]:
    """The parameter conditions a model can generate (derive/contacts/conditions.py, the functions
    of the same names) and the runtime checks (Model.check_parameters): name -> (strict, what
    fails).  A strict condition holds where its value is > 0, the others where it is >= 0; each
    is a refusal: parameters failing it cannot be simulated.  Each friction law with conditions
    on its fields generates <law>_shape (a law registered later counts too)."""
    shapes = {law.condition_output: (True, f"the {law.name} friction law needs "
                                         + ", ".join(c.text for c in law.conditions))
            for law in laws().values() if law.conditions}
    return {"friction_order": (False, "the kinetic friction coefficient exceeds the static one (need mu_k <= "
                                      "mu_s)"),
            **shapes,
            "winding_inductance": (True, "a motor whose current is a state needs an inductance L > 0")}


# Diagnostics a model generates with its conditions (output of `parameter_check`; derive/contacts/
# conditions.py), reported (Model.diagnostics, `wmrgen info`), never refused: name -> (strict,
# what it means when it fails).  The load-transfer bound (eq. 26) is only sufficient: past it the
# loads of some sliding mode may be non-unique, but a run whose loads stay positive is valid,
# and one whose load reaches zero ends as tipped (the load crossings watch every mode).
PARAMETER_DIAGNOSTICS = {
    "margin": (True, "past the load-transfer bound (eq. 26, a sufficient condition): the normal loads of some "
                     "sliding mode may be non-unique; a run ends as tipped where a load reaches zero"),
}
