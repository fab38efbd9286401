"""Where things are in the IMM filter's state z and measurement y: the kept model states
(found structurally from the generated functions), the biases, the estimated parameters."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..base.errors import InputError
from ..model import Model
from .sensors import measurement_labels, state_index, wheel_state
from .spec import HybridSpec

BIAS_LABELS = ("b_gyro", "b_acc_lon", "b_acc_lat")


@dataclass(frozen=True)
class Layout:
    """Where things are in z and y."""

    state_index: tuple[int, ...]      # model states in z (indices into x)
    param_names: tuple[str, ...]      # estimated parameters
    param_index: tuple[int, ...]      # their indices in p
    friction: tuple[str, ...]         # the estimated friction parameters (a subset of param_names)
    labels: tuple[str, ...]           # z
    measurements: tuple[str, ...]     # y
    fixes: bool
    n_dist: int = 0                   # torque disturbance states (one per input)

    @property
    def n(self) -> int:
        return len(self.labels)

    @property
    def n_x(self) -> int:
        return len(self.state_index)

    @property
    def bias_slice(self) -> slice:
        return slice(self.n_x, self.n_x + 3)

    @property
    def dist_slice(self) -> slice:
        return slice(self.n_x + 3, self.n_x + 3 + self.n_dist)

    @property
    def param_slice(self) -> slice:
        return slice(self.n_x + 3 + self.n_dist, self.n)

    def z_index(self, label: str) -> int:
        return self.labels.index(label)


def _depends(expr: ca.SX, x: ca.SX) -> set[int]:
    """Entries of x that expr depends on (structurally)."""
    if expr.numel() == 0:
        return set()
    return set(ca.jacobian(ca.vec(expr), x).sparsity().get_col())


def _kept_states(model: Model, spec: HybridSpec, fixes: bool) -> tuple[int, ...]:
    """The model states the filter must carry: the measured ones and, closing over the
    generated functions the filter evaluates, every state they depend on."""
    nx, nu, npar = len(model.state_labels), len(model.input_labels), len(model.parameter_names)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar)
    sel, tgt = ca.SX.sym("s", len(spec.rows)), ca.SX.sym("t", len(spec.rows))
    keep = {wheel_state(model, "theta", w) for w in spec.wheels}
    keep |= {state_index(model, n) for n in ("phi", "phidot", "xdot_c", "ydot_c")}
    if fixes:
        keep |= {state_index(model, "x_c"), state_index(model, "y_c")}
    # always needed, whatever rows are kept: slip velocities (seeding), loads and demands (bounds)
    always = set(_depends(model.function("slip_velocities").call([x, p])[0], x))
    for m in spec.modes:
        o = model.function(f"{m.name}_outputs").call({"x": x, "u": u, "p": p})
        always |= _depends(ca.vertcat(o["friction"], o["normal_load"]), x)
    keep |= always
    reset = model.function("velocity_reset").call({"x": x, "select": sel, "slip_target": tgt, "p": p})["x_new"]
    rhs = {m.name: model.function(f"{m.name}_rhs").call({"x": x, "u": u, "p": p})["xdot"] for m in spec.modes}
    while True:
        rows = sorted(keep)
        new = set(keep)
        new |= _depends(reset[rows], x)
        for f in rhs.values():
            new |= _depends(f[rows], x)
        if new == keep:
            break
        keep = new
    return tuple(sorted(keep))


def make_layout(model: Model, spec: HybridSpec, estimate=None, fixes: bool = False) -> Layout:
    friction = tuple(spec.friction)
    extra = []
    for e in (estimate or ()):
        hits = [n for n in model.parameter_names if n == e or (n.rsplit("_", 1)[0] == e and e not in
                                                               model.parameter_names)]
        if not hits:
            raise InputError(f"estimate: cannot estimate {e!r}; parameters are {', '.join(model.parameter_names)}")
        extra += [h for h in hits if h not in friction and h not in extra]
    names = (*friction, *extra)
    kept = _kept_states(model, spec, fixes)
    dist = ()  # (torque disturbance states dist_<input> were tried: they let the rolling hypothesis explain slides)
    labels = (*(model.state_labels[k] for k in kept), *BIAS_LABELS, *dist, *names)
    meas = measurement_labels(model) + (("fix_x", "fix_y") if fixes else ())
    return Layout(kept, names, tuple(model.parameter_names.index(n) for n in names), friction, labels,
                  meas[:len(meas) - (2 if fixes else 0)], fixes, len(dist))
