"""The baseline SlipEKF's step as one CasADi SX function, for Monte-Carlo speed.

``SlipEKF`` (``baseline.py``) stays the reference: this module restates its step
(the onset cap -- baseline's own ``friction_used`` and ``onset_bounds``, called on symbols --,
the entry map with seeds, explicit Euler prediction with every mode, the penalised Gaussian
scores, hard selection of the best, the Joseph update, the friction clip) symbolically, so
that it can be evaluated by CasADi or compiled
with the project's emitter; tests check that both give the same estimates and the
same mode decisions step by step.  Like the baseline it is written for a model with
the two wheels r and l.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from ..base.errors import InputError
from ..model import Model
from .baseline import MEASUREMENT_LABELS, friction_used, onset_bounds, two_wheels
from .gaussian import cholesky, forward_solve, np_to_tri, sym_to_tri, tri_size, tri_to_np, tri_to_sym


def _friction_names(model: Model, names) -> list[str]:
    """The estimated parameters that are friction coefficients (the manifest's roles)."""
    return [n for n in names if model.friction_kind(n) is not None]


def _clip_mu(model: Model, p, names, index, tops):
    """SlipEKF._valid_parameters: friction entries clipped to [0, their ceiling] (tops: one per
    _friction_names entry, SlipEKF.friction_top, an input of the step)."""
    out = ca.SX(p)
    frict = _friction_names(model, names)
    for k, name in zip(index, names):
        if name in frict:
            out[k] = ca.fmin(ca.fmax(p[k], 0.0), tops[frict.index(name)])
    return out


def baseline_step_function(model: Model, estimate_index, names) -> ca.Function:
    """(x, P, prev_rolling, u, y, dt, p, s) -> (x, P, mode index, scores); s = (Qc diag, R diag,
    slip_penalty, v_seed, cap_at_onset, the estimated friction coefficients' ceilings)."""
    two_wheels(model)
    nx, nu, npar = len(model.state_labels), len(model.input_labels), len(model.parameter_names)
    idx = list(estimate_index)
    nth = len(idx)
    n = nx + nth
    ny = len(MEASUREMENT_LABELS)
    xz, Pt = ca.SX.sym("x", n), ca.SX.sym("P", tri_size(n))
    prev_rolling, u, y, dt = ca.SX.sym("prev_rolling"), ca.SX.sym("u", nu), ca.SX.sym("y", ny), ca.SX.sym("dt")
    p = ca.SX.sym("p", npar)
    n_top = len(_friction_names(model, names))
    s = ca.SX.sym("s", n + ny + 3 + n_top)
    qc, r, penalty, v_seed, cap = s[:n], s[n:n + ny], s[n + ny], s[n + ny + 1], s[n + ny + 2]
    tops = s[n + ny + 3:]
    P = tri_to_sym(Pt, n)
    x, th = xz[:nx], xz[nx:]
    modes = tuple(model.manifest["modes"])

    def with_theta(theta):
        q = ca.SX(p)
        for j, k in enumerate(idx):
            q[k] = theta[j]
        return _clip_mu(model, q, names, idx, tops)

    pv = with_theta(th)
    o = model.function(f"{model.all_roll}_outputs").call({"x": x, "u": u, "p": pv})
    used = friction_used(model, o)
    use_cap = (cap > 0.5) * (prev_rolling > 0.5)
    results = []
    for mode in modes:
        theta = ca.SX(th)
        if mode != model.all_roll:
            for j, top in onset_bounds(model, mode, names, used, ca.fmax).items():
                theta[j] = ca.if_else(use_cap, ca.fmin(theta[j], top), theta[j])
        pm = with_theta(theta)
        xs, J = _entry(model, mode, x, u, pm, v_seed)
        f = model.function(f"{mode}_rhs").call({"x": xs, "u": u, "p": pm})["xdot"]
        jac = model.function(f"{mode}_jacobian").call({"x": xs, "u": u, "p": pm})
        A, Pp = jac["df_dx"], jac["df_dp"]
        F = ca.SX.eye(n)
        F[:nx, :nx] = (ca.SX.eye(nx) + dt * A) @ J
        if nth:
            F[:nx, nx:] = dt * Pp[:, idx]
        x_pred = ca.vertcat(xs + dt * f, theta)
        P_pred = F @ P @ F.T + ca.diag(qc) * dt
        p2 = with_theta(x_pred[nx:])
        xp = x_pred[:nx]
        yh, H = _predicted_sensors(model, mode, xp, u, p2, idx)
        nu_ = y - yh
        S = H @ P_pred @ H.T + ca.diag(r)
        L = cholesky(S)
        e = forward_solve(L, nu_)
        ll = -0.5 * ca.dot(e, e) - sum(ca.log(L[i, i]) for i in range(ny))
        if mode != model.all_roll:
            ll = ll - penalty
        ok = (ll == ll) * (ca.fabs(ll) < 1e300)
        ll = ca.if_else(ok, ll, -1e300)
        results.append((ll, x_pred, P_pred, H, nu_, S))
    best, (x_pred, P_pred, H, nu_, S) = _select(results)
    K = ca.solve(S, H @ P_pred).T
    x_new = x_pred + K @ nu_
    IKH = ca.SX.eye(n) - K @ H
    P_new = IKH @ P_pred @ IKH.T + K @ ca.diag(r) @ K.T
    x_new[nx:] = with_theta(x_new[nx:])[idx]
    return ca.Function("baseline_step", [xz, Pt, prev_rolling, u, y, dt, p, s],
                       [x_new, sym_to_tri(P_new, n), best, ca.vertcat(*[t[0] for t in results])],
                       ["x", "P", "prev_rolling", "u", "y", "dt", "p", "s"], ["x_new", "P_new", "mode", "scores"])


def _entry(model: Model, mode: str, x, u, pm, v_seed):
    """SlipEKF.enter on symbols: x mapped into `mode` (rolling rows projected, a sliding wheel
    below v_seed seeded along the force rolling would need) and the Jacobian of the map."""
    nx = len(model.state_labels)
    sticking = {m: tuple(model.manifest["modes"][m]["rolling"]) for m in model.manifest["modes"]}
    reset = model.function("velocity_reset")
    xs_sym = ca.SX.sym("xs", nx)
    # enter (SlipEKF.enter): the seed direction from the no-slip forces at (x, u, pm)
    need_m = model.function(f"{model.all_roll}_outputs").call({"x": x, "u": u, "p": pm})["contact_force"]
    slip = model.function("slip_velocities").call({"x": x, "p": pm})["slip_velocity"]
    select, target = [ca.SX(0.0)] * 3, [ca.SX(0.0)] * 3
    stick = sticking[mode]
    for k, w in enumerate(model.manifest["wheels"]):
        if w in stick:
            select[k] = ca.SX(1.0)
        else:
            seed = ca.fabs(slip[k]) < v_seed
            select[k] = ca.if_else(seed, 1.0, 0.0)
            target[k] = ca.if_else(seed, v_seed * ca.if_else(need_m[k] >= 0, 1.0, -1.0), 0.0)
    if stick:
        select[2] = ca.SX(1.0)
    else:
        seed = ca.fabs(slip[2]) < v_seed
        select[2] = ca.if_else(seed, 1.0, 0.0)
        target[2] = ca.if_else(seed, -v_seed * ca.if_else(need_m[2] >= 0, 1.0, -1.0), 0.0)
    sel, tgt = ca.vertcat(*select), ca.vertcat(*target)
    xr = reset.call({"x": xs_sym, "select": sel, "slip_target": tgt, "p": pm})["x_new"]
    any_sel = ca.fmax(ca.fmax(sel[0], sel[1]), sel[2]) > 0.5
    xs_e = reset.call({"x": x, "select": sel, "slip_target": tgt, "p": pm})["x_new"]
    J_e = ca.substitute(ca.jacobian(xr, xs_sym), xs_sym, x)
    xs = ca.if_else(any_sel, xs_e, x)
    J = ca.if_else(any_sel, J_e, ca.SX.eye(nx))
    return xs, J


def _predicted_sensors(model: Model, mode: str, xp, u, p2, idx):
    """The sensor values (MEASUREMENT_LABELS) predicted at xp in `mode` and their Jacobian
    with respect to (x, the estimated parameters idx)."""
    nx, nth, ny = len(model.state_labels), len(idx), len(MEASUREMENT_LABELS)
    sl = {lab: model.state_labels.index(lab) for lab in ("phi", "xdot_c", "ydot_c", *MEASUREMENT_LABELS[:3])}
    xd = model.function(f"{mode}_rhs").call({"x": xp, "u": u, "p": p2})["xdot"]
    jac2 = model.function(f"{mode}_jacobian").call({"x": xp, "u": u, "p": p2})
    A2, P2 = jac2["df_dx"], jac2["df_dp"]
    c, si = ca.cos(xp[sl["phi"]]), ca.sin(xp[sl["phi"]])
    Rt = ca.vertcat(ca.horzcat(c, si), ca.horzcat(-si, c))
    acc = ca.vertcat(xd[sl["xdot_c"]], xd[sl["ydot_c"]])
    yh = ca.vertcat(*[xp[sl[lab]] for lab in MEASUREMENT_LABELS[:3]], Rt @ acc)
    Hx = ca.SX.zeros(ny, nx)
    for k, lab in enumerate(MEASUREMENT_LABELS[:3]):
        Hx[k, sl[lab]] = 1.0
    rows = [sl["xdot_c"], sl["ydot_c"]]
    Hx[3:5, :] = Rt @ A2[rows, :]
    dR = ca.vertcat(ca.horzcat(-si, c), ca.horzcat(-c, -si))
    Hx[3:5, sl["phi"]] = Hx[3:5, sl["phi"]] + dR @ acc
    if nth:
        Hp = ca.SX.zeros(ny, nth)
        Hp[3:5, :] = Rt @ P2[rows, idx]
        H = ca.horzcat(Hx, Hp)
    else:
        H = Hx
    return yh, H


def _select(results):
    """Hard selection of the hypotheses (ll, x_pred, P_pred, H, innovation, S): the index of
    the first best score and the picked (x_pred, P_pred, H, innovation, S)."""
    # hard selection: the first best score (SlipEKF keeps the first of equal scores)
    best = ca.SX(0.0)
    top = results[0][0]
    for j in range(1, len(results)):
        better = results[j][0] > top
        best = ca.if_else(better, float(j), best)
        top = ca.if_else(better, results[j][0], top)

    def pick(getter):
        out = getter(results[0])
        for j in range(1, len(results)):
            out = ca.if_else(best == j, getter(results[j]), out)
        return out

    return best, tuple(pick(lambda t, i=i: t[i]) for i in range(1, 6))  # x_pred, P_pred, H, nu, S


_CACHE: dict = {}


def _function(model: Model, ekf):
    key = (str(model.folder.resolve()), tuple(ekf.param_index))
    if key not in _CACHE:
        _CACHE[key] = baseline_step_function(model, ekf.param_index, ekf.param_names)
    return _CACHE[key]


def settings(ekf) -> np.ndarray:
    tops = [ekf.friction_top[n] for n in _friction_names(ekf.model, ekf.param_names)]
    return np.r_[np.diag(ekf.Qc), np.diag(ekf.R), ekf.slip_penalty, ekf.v_seed, float(ekf.cap_at_onset), tops]


RUN_C = r"""
/* A record of n samples with the baseline step (u: the torques applied over each step, row k-1 for
 * the step to sample k).  Outputs per sample: the estimate x (n x {N}), its variances (n x {N}), the
 * mode index chosen (n).  Returns 0, or the first sample with a non-finite estimate. */
int {P}_baseline_run(int n, const double *u, const double *y, const double *dt, const double p[{NP}],
                     const double s[{NS}], double x[{N}], double Pt[{NT}], double *x_out, double *var_out,
                     double *mode_out)
{{
    double xn[{N}], Pn[{NT}], mode[1], scores[{M}], prev[1];
    int i, k, c, d;
    prev[0] = 1.0;
    for (k = 1; k < n; ++k) {{
        {P}_baseline_step(x, Pt, prev, u + (k - 1) * {NU}, y + k * {NY}, dt + k, p, s, xn, Pn, mode, scores);
        for (i = 0; i < {N}; ++i) {{
            if (!(xn[i] == xn[i])) return k;
            x[i] = xn[i];
        }}
        for (i = 0; i < {NT}; ++i) Pt[i] = Pn[i];
        prev[0] = (mode[0] == {ROLL}) ? 1.0 : 0.0;
        for (i = 0; i < {N}; ++i) x_out[k * {N} + i] = x[i];
        /* diagonal of the lower triangle stored column by column */
        c = 0;
        for (d = 0; d < {N}; ++d) {{
            var_out[k * {N} + d] = Pt[c];
            c += {N} - d;
        }}
        mode_out[k] = mode[0];
    }}
    return 0;
}}
"""


def _library(model: Model, ekf) -> Path:
    from ..base import c_emit as emit
    from ..cbuild import compile_program
    from .cexport import FLAGS
    f = _function(model, ekf)
    cf = emit.translate(f, "baseline_step", "the baseline SlipEKF step (wmrgen.estimation.baseline_fast)",
                        emit.DOUBLE)
    prefix = model.manifest["c_prefix"]
    nx = len(model.state_labels) + len(ekf.param_index)
    sz = dict(P=prefix, N=nx, NT=tri_size(nx), NU=len(model.input_labels), NY=len(MEASUREMENT_LABELS),
              NP=len(model.parameter_names), NS=f.nnz_in(7), M=len(model.manifest["modes"]),
              ROLL=float(tuple(model.manifest["modes"]).index(model.all_roll)))
    pre = "/* Generated by wmrgen.estimation.baseline_fast -- DO NOT MODIFY. */\n"
    header = emit.render_header(prefix, f"{prefix.upper()}_BASELINE_H", [cf], emit.DOUBLE, pre, [], [])
    source = emit.render_source(prefix, [cf], emit.DOUBLE, pre, f"{prefix}_baseline.h") + RUN_C.format(**sz)
    digest = hashlib.sha256((header + source + repr(FLAGS)).encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "wmrgen-cbuild"
    lib = folder / f"lib{prefix}_baseline-{digest}.so"
    if not lib.exists():
        src = folder / f"baseline-{digest}"
        src.mkdir(parents=True, exist_ok=True)
        (src / f"{prefix}_baseline.h").write_text(header)
        (src / f"{prefix}_baseline.c").write_text(source)
        tmp = lib.with_name(f"{lib.stem}.{os.getpid()}.tmp.so")
        compile_program([src / f"{prefix}_baseline.c"], tmp, flags=FLAGS, shared=True)
        tmp.replace(lib)
    return lib


_LIBS: dict = {}


def run_fast(model: Model, ekf, u, y, t, backend: str = "c"):
    """The baseline over a record (u[k-1] applied over the step to sample k, y[k] measured
    there), from ekf's current estimate: (slide flag (N,), friction estimates (N, n_theta),
    their standard deviations).  backend "casadi" evaluates the SX function step by step,
    "c" runs the compiled loop."""
    import ctypes
    n = len(t)
    nx = len(model.state_labels)
    nz = nx + len(ekf.param_index)
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    s = settings(ekf)
    dts = np.r_[0.0, np.diff(t)]
    roll = tuple(model.manifest["modes"]).index(model.all_roll)
    X, V, modes = np.zeros((n, nz)), np.zeros((n, nz)), np.full(n, float(roll))
    X[0], V[0] = x0, np.diag(P0)
    if backend == "casadi":
        f = _function(model, ekf)
        x, Pt, prev = x0, np_to_tri(P0), 1.0
        for k in range(1, n):
            out = f(x, Pt, prev, u[k - 1], y[k], dts[k], ekf.p, s)
            x, Pt, mode = np.array(out[0]).ravel(), np.array(out[1]).ravel(), float(out[2])
            prev = 1.0 if mode == roll else 0.0
            X[k], V[k], modes[k] = x, np.diag(tri_to_np(Pt, nz)), mode
    else:
        key = (str(model.folder.resolve()), tuple(ekf.param_index))
        if key not in _LIBS:
            _LIBS[key] = ctypes.CDLL(str(_library(model, ekf)))
        lib = _LIBS[key]
        fn = getattr(lib, f"{model.manifest['c_prefix']}_baseline_run")
        fn.restype = ctypes.c_int
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        args = [f64(u), f64(y), f64(dts), f64(ekf.p), f64(s), f64(x0), f64(np_to_tri(P0)), X, V, modes]
        status = fn(ctypes.c_int(n), *map(ptr, args))
        if status:
            raise InputError(f"the baseline produced a non-finite estimate at sample {status}")
    slide = (modes != roll).astype(float)
    return slide, X[:, nx:], np.sqrt(np.maximum(V[:, nx:], 0.0))
