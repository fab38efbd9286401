"""The IMM filter's CasADi SX functions (the step and the position fix) for a model: the
module doc of wmrgen.estimation.imm says what one step does."""

from __future__ import annotations

import casadi as ca

from ..base.errors import InputError
from ..model import Model
from .gaussian import (
    LOG_2PI,
    cholesky,
    forward_solve,
    inverse,
    log_phi,
    mills_pos,
    std_interval,
    sym_to_tri,
    tri_size,
    tri_to_sym,
    truncate,
)
from .layout import Layout, make_layout
from .sensors import state_index, wheel_state
from .spec import HybridSpec

P_FLOOR = 1e-9  # smallest mode probability kept (so a mode can always come back)




class IMMFunctions:
    """Builds the SX functions of one IMM filter for a model (see the module doc).

    step(Z, P, prob, u0, u1, y, dt, p, s) -> (Z, P, prob, z, Pz, loglik, nis, p_slide, mu_lower)
      Z: the modes' means (n x M, column per mode, flattened column-major), P: their
      covariances (lower triangles, one column per mode), prob: mode probabilities,
      p: the full parameter vector (estimated entries are ignored: they come from z),
      s: the settings vector (``settings``).
      Outputs: the new Z, P, prob; the combined mean z and covariance Pz (lower
      triangle); per mode the log-likelihood and NIS of its innovation; per wheel the
      probability that it slides; per friction parameter mu_lower (see the module doc).
    fix(Z, P, prob, fix, r_fix) -> (Z, P, prob, loglik): the update with a position fix."""

    def __init__(self, model: Model, spec: HybridSpec, layout: Layout):
        self.model, self.spec, self.layout = model, spec, layout
        self.nx = len(model.state_labels)
        self.nu = len(model.input_labels)
        self.np = len(model.parameter_names)
        self.M = len(spec.modes)
        n = layout.n
        self.settings_labels = ([f"q_{lab}" for lab in layout.labels] + [f"r_{lab}" for lab in layout.measurements]
                                + ["rate_on", "rate_off", "v_seed"] + [f"max_{f}" for f in layout.friction]
                                + [f"prior_{f}" for f in layout.friction] + [f"prior_std_{f}" for f in layout.friction]
                                + ["rate_jump", "friction_length", "accel_model_error"])
        self._i = {name: state_index(model, name) for name in ("phi", "phidot", "xdot_c", "ydot_c")}
        self._theta = [wheel_state(model, "theta", w) for w in spec.wheels]
        # velocity rows (integrated implicitly): the states named ..dot..; the others are kinematic
        self._vel = {k for k, lab in enumerate(model.state_labels) if "dot" in lab}
        self.n = n

    # --- small maps ------------------------------------------------------------------
    def full_x(self, z):
        x = ca.SX.zeros(self.nx, 1)
        for j, k in enumerate(self.layout.state_index):
            x[k] = z[j]
        return x

    def full_p(self, z, p):
        out = ca.SX(p)
        for j, k in enumerate(self.layout.param_index):
            out[k] = z[self.layout.param_slice.start + j]
        return out

    def z_from_x(self, x, z):
        """z with its model-state entries replaced by those of x."""
        parts = [x[k] for k in self.layout.state_index] + [z[i] for i in range(self.layout.n_x, self.n)]
        return ca.vertcat(*parts)

    def u_eff(self, z, u):
        """The torques acting: the commanded ones plus the estimated disturbance."""
        ds = self.layout.dist_slice
        return u + z[ds.start:ds.stop] if self.layout.n_dist else u

    def measure(self, mode: str, z, u, p):
        x, pf = self.full_x(z), self.full_p(z, p)
        xd = self.model.function(f"{mode}_rhs").call({"x": x, "u": self.u_eff(z, u), "p": pf})["xdot"]
        phi = x[self._i["phi"]]
        c, s = ca.cos(phi), ca.sin(phi)
        ax, ay = xd[self._i["xdot_c"]], xd[self._i["ydot_c"]]
        b = self.layout.bias_slice.start
        y = [x[k] for k in self._theta]
        y += [x[self._i["phidot"]] + z[b], c * ax + s * ay + z[b + 1], -s * ax + c * ay + z[b + 2]]
        return ca.vertcat(*y)

    # --- one mode-matched filter ----------------------------------------------------------
    def mode_function(self, mode, debug: bool = False) -> ca.Function:
        """The filter of one mode (see the module doc):
        (z0, P0, u0, u1, y, dt, p, q, r, v_seed, need, onset, mu_max, mu0, sd0, h, fade, carried)
        -> (z1, P1 (lower triangle), loglik, nis, lo, p_jump, mu_rep, var_rep).

        z0, P0: the mixed estimate; need: the all-rolling constraint forces (seed directions);
        onset: per wheel the friction it uses rolling, |F|/N (the onset bound); mu0, sd0: the
        friction prior (jump branch and fading); h: jump probability of the step; fade: the
        fading factor exp(-|v| dt / L) of the friction over the step; carried: the proven
        lower bound carried from earlier steps (faded).  lo: what this mode's rolling wheels
        prove now; mu_rep, var_rep: the friction estimate conditioned on the proven interval."""
        spec, lay, n = self.spec, self.layout, self.n
        name = mode.name
        rows = len(spec.rows)
        ny, nf = len(lay.measurements), len(lay.friction)
        z0, P0t = ca.SX.sym("z0", n), ca.SX.sym("P0", tri_size(n))
        u0, u1 = ca.SX.sym("u0", self.nu), ca.SX.sym("u1", self.nu)
        y, dt, p = ca.SX.sym("y", ny), ca.SX.sym("dt"), ca.SX.sym("p", self.np)
        q, r, v_seed = ca.SX.sym("q", n), ca.SX.sym("r", ny), ca.SX.sym("v_seed")
        need, mu_max = ca.SX.sym("need", rows), ca.SX.sym("mu_max", nf)
        mu0, sd0, h = ca.SX.sym("mu0", nf), ca.SX.sym("sd0", nf), ca.SX.sym("h")
        onset = ca.SX.sym("onset", len(spec.wheels))
        fade, carried = ca.SX.sym("fade"), ca.SX.sym("carried", nf)
        kappa = ca.SX.sym("kappa")
        P0 = tri_to_sym(P0t, n)
        kf = [lay.param_slice.start + lay.param_names.index(fn) for fn in lay.friction]

        def clipped(z):
            """z with the friction inside [0, mu_max]: what the dynamics are evaluated with."""
            zc = ca.SX(z)
            for jf, k in enumerate(kf):
                zc[k] = ca.fmin(ca.fmax(z[k], 0.0), mu_max[jf])
            return zc

        # 2. enter the mode (a function of z, evaluated after the onset condition below)
        zs = ca.SX.sym("zs", n)
        xs, ps = self.full_x(zs), self.full_p(zs, p)
        held = set(mode.held_rows)
        sliding = set(spec.sliding_rows(mode))
        select: list[float | ca.SX] = [0.0] * rows
        target: list[float | ca.SX] = [0.0] * rows
        for k in held:
            select[k] = 1.0
        seeded = {}
        if sliding:
            # per sliding wheel: seeded along the force that would hold it if (nearly) at rest
            slip = self.model.function("slip_velocities").call({"x": xs, "p": ps})["slip_velocity"]
            for w in mode.sliding:
                mine = [k for k in spec.wheel_rows(w) if k in sliding]
                if not mine:
                    continue
                speed = ca.sqrt(sum(slip[k] ** 2 for k in mine))
                force = [spec.row_sign[k] * (need[k] + 1e-9) for k in mine]
                norm = ca.sqrt(sum(fk ** 2 for fk in force))
                seed = speed < v_seed
                seeded[w] = seed
                for k, fk in zip(mine, force):
                    select[k] = ca.if_else(seed, 1.0, select[k])
                    target[k] = ca.if_else(seed, v_seed * fk / norm, target[k])
        reset = self.model.function("velocity_reset")
        if held or sliding:
            xe = reset.call({"x": xs, "select": ca.vertcat(*select), "slip_target": ca.vertcat(*target),
                             "p": ps})["x_new"]
        else:
            xe = xs
        ze = self.z_from_x(xe, zs)
        # the projection onto the held rows alone: process noise acts within the mode's constraints
        if held:
            xh = reset.call({"x": xs, "select": ca.DM([1.0 if k in held else 0.0 for k in range(rows)]),
                             "slip_target": ca.DM.zeros(rows), "p": ps})["x_new"]
            Jh = ca.jacobian(self.z_from_x(xh, zs), zs)
        else:
            Jh = ca.SX.eye(n)
        seed_flags = ca.vertcat(*[ca.if_else(seeded[w], 1.0, 0.0) if w in seeded else ca.SX(0.0)
                                  for w in spec.wheels])
        enter = ca.Function("enter", [zs, p, v_seed, need], [ze, ca.jacobian(ze, zs), Jh, seed_flags])
        # A wheel that starts to slide here needs more friction than it has: mu_w <= |F_w| / N_w of
        # the all-rolling forces ("onset").  The prior of the hypothesis is conditioned on it, and
        # its probability enters the hypothesis' likelihood.
        _, _, _, flags = enter(z0, p, v_seed, need)
        his = []
        for jf, fname in enumerate(lay.friction):
            hi = mu_max[jf]
            for w in spec.friction[fname]:
                if w in seeded:
                    iw = spec.wheels.index(w)
                    hi = ca.if_else(flags[iw] > 0.5, ca.fmin(hi, onset[iw]), hi)
            his.append(hi)
        onset_rows = [jf for jf, fname in enumerate(lay.friction) if any(w in seeded for w in spec.friction[fname])]

        def onset_bounds(zt, Pt):
            lq_total = 0
            for jf in onset_rows:
                zt, Pt, lq = truncate(zt, Pt, kf[jf], 0.0, his[jf])
                lq_total = lq_total + lq
            return zt, Pt, lq_total

        zt, P0, lq_onset = onset_bounds(ca.SX(z0), ca.SX(P0))
        ze, J, Jh, _ = enter(clipped(zt), p, v_seed, need)
        for k in kf:
            ze[k] = zt[k]  # the entered state keeps its own friction (the clip is for the dynamics)
        zec = clipped(ze)
        xe, p0 = self.full_x(zec), self.full_p(zec, p)
        # 3. predict: velocities by linearly implicit Euler (stable where Coulomb friction near zero slip
        # is stiff), positions by the trapezoid rule on the velocities; torques at mid-step; the friction
        # fades towards its prior with the distance travelled
        um = self.u_eff(ze, 0.5 * (u0 + u1))
        jac = self.model.function(f"{name}_jacobian").call({"x": xe, "u": um, "p": p0})
        f = self.model.function(f"{name}_rhs").call({"x": xe, "u": um, "p": p0})["xdot"]
        A, B, Pp = jac["df_dx"], jac["df_du"], jac["df_dp"]
        K = list(lay.state_index)
        V = [k for k in K if k in self._vel]
        Q_ = [k for k in K if k not in self._vel]
        blocks = [A[:, K]] + ([B] if lay.n_dist else []) + ([Pp[:, list(lay.param_index)]] if lay.param_index else [])
        Ax = ca.horzcat(*blocks)  # columns: x_K, the disturbances, the estimated parameters
        W = inverse(ca.SX.eye(len(V)) - dt * A[V, V])
        D = W @ (dt * Ax[V, :])                       # d(v+ - v)/d(x_K, theta)
        dv = W @ (dt * f[V])
        xn = ca.SX(xe)
        for i, k in enumerate(V):
            xn[k] = xe[k] + dv[i]
        Aqv = A[Q_, V]
        dq = dt * f[Q_] + 0.5 * dt * (Aqv @ dv)
        for i, k in enumerate(Q_):
            xn[k] = xe[k] + dq[i]
        zn = self.z_from_x(xn, ze)
        for jf, k in enumerate(kf):
            zn[k] = mu0[jf] + fade * (ze[k] - mu0[jf])
        G = ca.SX.zeros(n, n)
        pos = {k: j for j, k in enumerate(K)}
        rows_q = [pos[k] for k in Q_]
        rows_v = [pos[k] for k in V]
        ncol = Ax.size2()
        G[rows_v, :ncol] = D
        G[rows_q, :ncol] = dt * Ax[Q_, :] + 0.5 * dt * (Aqv @ D)
        cols = list(range(lay.n_x)) + list(range(lay.dist_slice.start, n))  # z has the biases in between
        Gz = ca.SX.zeros(n, n)
        Gz[:, cols] = G[:, :ncol]
        G = Gz
        Phi = ca.SX.eye(n) + G
        for k in kf:
            Phi[k, k] = fade
        F = Phi @ J
        Fq = Phi @ Jh
        Pn = F @ P0 @ F.T + Fq @ (ca.diag(q) * dt) @ Fq.T
        for jf, k in enumerate(kf):
            Pn[k, k] = Pn[k, k] + (1 - fade * fade) * sd0[jf] ** 2
        # 4. update (the measurement Jacobian at the predicted state, by AD), in two branches:
        # the friction as predicted ("kept"), and freshly drawn from its prior ("jumped": the
        # robot met other ground, with probability h per step)
        zm = ca.SX.sym("zm", n)
        ym = self.measure(name, zm, u1, p)
        meas = ca.Function("meas", [zm, u1, p], [ym, ca.jacobian(ym, zm)])

        nw = len(spec.wheels)
        bs = lay.bias_slice.start

        def update(zp, Pp, yh, H):
            # the accelerations the model predicts carry a relative model error kappa (the parameters'
            # mismatch): the accelerometer's variance grows with them
            acc = [yh[nw + 1] - zp[bs + 1], yh[nw + 2] - zp[bs + 2]]
            rr = ca.vertcat(*[r[i] for i in range(nw + 1)], r[nw + 1] + (kappa * acc[0]) ** 2,
                            r[nw + 2] + (kappa * acc[1]) ** 2, *[r[i] for i in range(nw + 3, ny)])
            S = H @ Pp @ H.T + ca.diag(rr)
            L = cholesky(S)
            e = forward_solve(L, y - yh)
            U = forward_solve(L, H @ Pp)
            nis = ca.dot(e, e)
            ll = -0.5 * nis - sum(ca.log(L[i, i]) for i in range(L.size1())) - 0.5 * L.size1() * LOG_2PI
            return zp + U.T @ e, Pp - U.T @ U, ll, nis

        znc = clipped(zn)
        yh, H = meas(znc, u1, p)
        yh = yh + H[:, kf] @ (zn[kf] - znc[kf])
        zk, Pk, llk, nis = update(zn, Pn, yh, H)
        zj, Pj = ca.SX(zn), ca.SX(Pn)
        for jf, k in enumerate(kf):
            zj[k] = mu0[jf]
            Pj[k, :] = 0
            Pj[:, k] = 0
            Pj[k, k] = sd0[jf] ** 2
        zj, Pj, lq_onset_j = onset_bounds(zj, Pj)
        yj = yh + H[:, kf] @ (zj[kf] - zn[kf])  # the jumped branch's measurement, linear in the friction
        zj, Pj, llj, nis_j = update(zj, Pj, yj, H)
        # 5. what this mode's rolling wheels prove now (at the kept branch's posterior), and with
        # what is carried from earlier (only while every wheel of that friction rolls here)
        zkc = clipped(zk)
        x1, p1 = self.full_x(zkc), self.full_p(zkc, p)
        out = self.model.function(f"{name}_outputs").call({"x": x1, "u": u1, "p": p1})
        dem = dict(zip(self.model.labels(f"{name}_outputs", "friction"), ca.vertsplit(out["friction"])))
        load = dict(zip(self.model.labels(f"{name}_outputs", "normal_load"), ca.vertsplit(out["normal_load"])))
        lows, proven = [], []
        for jf, fname in enumerate(lay.friction):
            lo = ca.SX(0.0)
            for w in spec.friction[fname]:
                if w in mode.rolling:
                    lo = ca.fmax(lo, dem[f"demand_{w}"] / ca.fmax(load[f"N_{w}"], 1e-9))
            lo = ca.fmin(lo, mu_max[jf])
            lows.append(lo)
            rolls = all(w in mode.rolling for w in spec.friction[fname])
            proven.append(ca.fmin(ca.fmax(lo, carried[jf]), mu_max[jf]) if rolls else lo)

        def log_mass(z1, P1):
            """log P(every friction inside its proven interval) under N(z1, P1)."""
            total = 0
            for jf, k in enumerate(kf):
                s = ca.sqrt(P1[k, k] + 1e-30)
                a_ = ca.fmin(ca.fmax((proven[jf] - z1[k]) / s, -30.0), 30.0)
                b_ = ca.fmin(ca.fmax((mu_max[jf] - z1[k]) / s, a_), 30.0)
                total = total + std_interval(a_, b_)[2]
            return total

        # the mode's likelihood: the measurement's, over both branches (the onset condition enters the
        # transition probabilities instead: see step); the branches' evidence adds the bounds
        a_k = ca.log(1 - h) + llk
        a_j = ca.log(h) + llj
        top = ca.fmax(a_k, a_j)
        ll = top + ca.log(ca.exp(a_k - top) + ca.exp(a_j - top))
        b_k = a_k + lq_onset + log_mass(zk, Pk)
        b_j = a_j + lq_onset_j + log_mass(zj, Pj)
        top2 = ca.fmax(b_k, b_j)
        ek, ej = ca.exp(b_k - top2), ca.exp(b_j - top2)
        wk, wj = ek / (ek + ej), ej / (ek + ej)
        z1 = wk * zk + wj * zj
        dk, dj = zk - z1, zj - z1
        P1 = wk * (Pk + dk @ dk.T) + wj * (Pj + dj @ dj.T)
        # the friction reported: conditioned on the proven interval
        reps, vars_ = [], []
        for jf, k in enumerate(kf):
            s = ca.sqrt(P1[k, k] + 1e-30)
            a_ = ca.fmin(ca.fmax((proven[jf] - z1[k]) / s, -30.0), 30.0)
            b_ = ca.fmin(ca.fmax((mu_max[jf] - z1[k]) / s, a_), 30.0)
            mm, vv, _ = std_interval(a_, b_)
            reps.append(ca.fmin(ca.fmax(z1[k] + s * mm, proven[jf]), mu_max[jf]))
            vars_.append(ca.fmin(ca.fmax(vv, 1e-8), 1.0) * s * s)
        nis = ca.if_else(wj > 0.5, nis_j, nis)  # the NIS of the branch that carries the estimate
        ins = [z0, P0t, u0, u1, y, dt, p, q, r, v_seed, need, onset, mu_max, mu0, sd0, h, fade, carried, kappa]
        if debug:
            return ca.Function("debug", ins, [zt, ze, zn, zk, zj, llk, llj, lq_onset, lq_onset_j, yh,
                                              sym_to_tri(Pn, n)])
        return ca.Function(f"mode_{name}", ins,
                           [z1, sym_to_tri(P1, n), ll, nis, ca.vertcat(*lows), wj, ca.vertcat(*reps),
                            ca.vertcat(*vars_)])

    def _settings(self, s):
        n, ny, nf = self.n, len(self.layout.measurements), len(self.layout.friction)
        q, r = s[:n], s[n:n + ny]
        k = n + ny
        return (q, r, s[k], s[k + 1], s[k + 2], s[k + 3:k + 3 + nf], s[k + 3 + nf:k + 3 + 2 * nf],
                s[k + 3 + 2 * nf:k + 3 + 3 * nf], s[k + 3 + 3 * nf], s[k + 4 + 3 * nf], s[k + 5 + 3 * nf])

    def _combine(self, Zs, Ps, prob):
        zc = sum((prob[j] * Zs[j] for j in range(self.M)), ca.SX.zeros(self.n, 1))
        Pc = ca.SX.zeros(self.n, self.n)
        for j in range(self.M):
            d = Zs[j] - zc
            Pc = Pc + prob[j] * (Ps[j] + d @ d.T)
        return zc, Pc

    def step(self) -> ca.Function:
        n, M, lay, spec = self.n, self.M, self.layout, self.spec
        ny, nt, nf = len(lay.measurements), tri_size(self.n), len(lay.friction)
        Zv, Pv = ca.SX.sym("Z", n * M), ca.SX.sym("P", nt * M)
        prob, bound = ca.SX.sym("prob", M), ca.SX.sym("bound", nf)
        u0, u1 = ca.SX.sym("u0", self.nu), ca.SX.sym("u1", self.nu)
        y, dt = ca.SX.sym("y", ny), ca.SX.sym("dt")
        p = ca.SX.sym("p", self.np)
        s = ca.SX.sym("s", len(self.settings_labels))
        q, r, rate_on, rate_off, v_seed, mu_max, mu0, sd0, rate_jump, length, kappa = self._settings(s)
        h = 1 - ca.exp(-rate_jump * dt)
        Z = [Zv[j * n:(j + 1) * n] for j in range(M)]
        Ps = [tri_to_sym(Pv[j * nt:(j + 1) * nt], n) for j in range(M)]
        # seed directions and onset bounds: the all-rolling mode's forces at the combined estimate
        zc_prev, _ = self._combine(Z, [ca.SX.zeros(n, n)] * M, prob)
        xc, pc = self.full_x(zc_prev), self.full_p(zc_prev, p)
        for k in lay.friction:  # (rolling forces do not depend on friction; keep p valid)
            idx = self.model.parameter_names.index(k)
            pc[idx] = ca.fmin(ca.fmax(pc[idx], 0.0), mu_max[lay.friction.index(k)])
        held_all = self.model.function("velocity_reset").call(
            {"x": xc, "select": ca.DM.ones(len(spec.rows)), "slip_target": ca.DM.zeros(len(spec.rows)),
             "p": pc})["x_new"]
        rolled = self.model.function(f"{spec.all_rolling}_outputs").call({"x": held_all, "u": u0, "p": pc})
        cf = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "constraint_force"),
                      ca.vertsplit(rolled["constraint_force"])))
        need = ca.vertcat(*[cf[row] for row in spec.rows])
        fr = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "friction"), ca.vertsplit(rolled["friction"])))
        ld = dict(zip(self.model.labels(f"{spec.all_rolling}_outputs", "normal_load"),
                      ca.vertsplit(rolled["normal_load"])))
        onset = ca.vertcat(*[fr[f"demand_{w}"] / ca.fmax(ld[f"N_{w}"], 1e-9) for w in spec.wheels])
        # friction fades with the distance travelled (correlation length of the ground)
        speed = ca.sqrt(xc[self._i["xdot_c"]] ** 2 + xc[self._i["ydot_c"]] ** 2)
        fade = ca.exp(-speed * dt / length)
        # the carried bound holds while the wheels it was proven on keep rolling
        rolling_prob = []
        for fname in lay.friction:
            rolling_prob.append(sum((prob[j] for j, m in enumerate(spec.modes)
                                     if all(w in m.rolling for w in spec.friction[fname])), ca.SX(0)))
        carried = ca.vertcat(*[fade * bound[jf] for jf in range(nf)])
        # 1. mixing.  A rolling wheel starts to slide when it needs more friction than it has: having
        # rolled with the proven bound l, it slides within the step if mu lies between l and what it
        # needs now, d: from mode i the hazard P_i(l < mu <= d) / P_i(mu > l), at least the prior
        # rate's (slides the model does not explain).  A sliding wheel sticks at the prior rate.
        kf_all = {fname: lay.param_slice.start + lay.param_names.index(fname) for fname in lay.friction}
        wheel_f = {w: next(f for f, ws in spec.friction.items() if w in ws) for w in spec.wheels}
        p_floor = 1 - ca.exp(-rate_on * dt)

        def log_q(x):  # log(1 - Phi(x))
            xa = ca.fabs(x)
            lq = log_phi(xa) - ca.log(mills_pos(xa))
            return ca.if_else(x >= 0, lq, ca.log(ca.fmax(1 - ca.exp(lq), 1e-30)))

        onset_p = []
        for i in range(M):
            row = []
            for iw, w in enumerate(spec.wheels):
                jf = lay.friction.index(wheel_f[w])
                k = kf_all[wheel_f[w]]
                sd = ca.sqrt(Ps[i][k, k] + 1e-30)
                b_d = ca.fmin(ca.fmax((onset[iw] - Z[i][k]) / sd, -30.0), 30.0)
                b_l = ca.fmin(ca.fmax((carried[jf] - Z[i][k]) / sd, -30.0), 30.0)
                hazard = ca.if_else(b_d > b_l, 1 - ca.exp(log_q(b_d) - log_q(b_l)), 0.0)
                row.append(ca.fmin(ca.fmax(hazard, p_floor), 1.0))
            onset_p.append(row)
        Pi = spec._transition(dt, rate_on, rate_off, ca.exp, ca.SX, onset_p)
        c = [sum((Pi[i][j] * prob[i] for i in range(M)), ca.SX(0)) for j in range(M)]
        outs = []
        for j, mode in enumerate(spec.modes):
            weight = [Pi[i][j] * prob[i] / c[j] for i in range(M)]
            z0 = sum((weight[i] * Z[i] for i in range(M)), ca.SX.zeros(n, 1))
            P0 = ca.SX.zeros(n, n)
            for i in range(M):
                d = Z[i] - z0
                P0 = P0 + weight[i] * (Ps[i] + d @ d.T)
            outs.append(self.mode_function(mode).call([z0, sym_to_tri(P0, n), u0, u1, y, dt, p, q, r, v_seed,
                                                       need, onset, mu_max, mu0, sd0, h, fade, carried,
                                                       kappa]))
        ll = ca.vertcat(*[o[2] for o in outs])
        nis = ca.vertcat(*[o[3] for o in outs])
        logw = [ca.log(c[j]) + ll[j] for j in range(M)]
        top = logw[0]
        for v in logw[1:]:
            top = ca.fmax(top, v)
        e = [ca.exp(v - top) for v in logw]
        tot = sum(e[1:], e[0])
        floored = [ca.fmax(v / tot, P_FLOOR) for v in e]
        tot2 = sum(floored[1:], floored[0])
        pr = ca.vertcat(*[v / tot2 for v in floored])
        Zs = [o[0] for o in outs]
        Pn = [tri_to_sym(o[1], n) for o in outs]
        # the combination reported: each mode's friction conditioned on its proven interval
        kf = [lay.param_slice.start + lay.param_names.index(fn) for fn in lay.friction]
        Zr, Pr = [], []
        for j, o in enumerate(outs):
            zr, Pj = ca.SX(Zs[j]), ca.SX(Pn[j])
            for jf, k in enumerate(kf):
                zr[k] = o[6][jf]
                scale = ca.sqrt(o[7][jf] / (Pj[k, k] + 1e-30))
                Pj[k, :] = Pj[k, :] * scale
                Pj[:, k] = Pj[:, k] * scale
            Zr.append(zr)
            Pr.append(Pj)
        zc, Pc = self._combine(Zr, Pr, pr)
        p_slide = ca.vertcat(*[sum((pr[j] for j, m in enumerate(spec.modes) if m.slides(w)), ca.SX(0))
                               for w in spec.wheels])
        bounds = []
        for jf, fname in enumerate(lay.friction):
            now = sum((pr[j] * outs[j][4][jf] for j in range(M)), ca.SX(0))
            keep = sum((pr[j] for j, m in enumerate(spec.modes)
                        if all(w in m.rolling for w in spec.friction[fname])), ca.SX(0))
            bounds.append(ca.fmax(now, carried[jf] * keep))
        new_bound = ca.vertcat(*bounds)
        p_jump = sum((pr[j] * outs[j][5] for j in range(M)), ca.SX(0))
        return ca.Function(
            "imm_step", [Zv, Pv, prob, bound, u0, u1, y, dt, p, s],
            [ca.vertcat(*Zs), ca.vertcat(*[sym_to_tri(P, n) for P in Pn]), pr, new_bound, zc, sym_to_tri(Pc, n),
             ll, nis, p_slide, p_jump],
            ["Z", "P", "prob", "bound", "u0", "u1", "y", "dt", "p", "s"],
            ["Z_new", "P_new", "prob_new", "bound_new", "z", "Pz", "loglik", "nis", "p_slide", "p_jump"])

    def fix(self) -> ca.Function:
        n, M, lay = self.n, self.M, self.layout
        if not lay.fixes:
            raise InputError("this filter has no position states (build it with position fixes)")
        nt = tri_size(n)
        Zv, Pv = ca.SX.sym("Z", n * M), ca.SX.sym("P", nt * M)
        prob, yf, rf = ca.SX.sym("prob", M), ca.SX.sym("fix", 2), ca.SX.sym("r_fix")
        H = ca.SX.zeros(2, n)
        H[0, lay.z_index("x_c")] = 1.0
        H[1, lay.z_index("y_c")] = 1.0
        Zs, Ps, ll = [], [], []
        for j in range(M):
            z, P = Zv[j * n:(j + 1) * n], tri_to_sym(Pv[j * nt:(j + 1) * nt], n)
            S = H @ P @ H.T + rf * ca.SX.eye(2)
            L = cholesky(S)
            e = forward_solve(L, yf - H @ z)
            U = forward_solve(L, H @ P)
            Zs.append(z + U.T @ e)
            Ps.append(sym_to_tri(P - U.T @ U, n))
            ll.append(-0.5 * ca.dot(e, e) - ca.log(L[0, 0]) - ca.log(L[1, 1]) - LOG_2PI)
        top = ll[0]
        for v in ll[1:]:
            top = ca.fmax(top, v)
        e = [prob[j] * ca.exp(ll[j] - top) for j in range(M)]
        tot = sum(e[1:], e[0])
        pr = ca.vertcat(*[ca.fmax(v / tot, P_FLOOR) for v in e])
        pr = pr / ca.sum1(pr)
        return ca.Function("imm_fix", [Zv, Pv, prob, yf, rf], [ca.vertcat(*Zs), ca.vertcat(*Ps), pr, ca.vertcat(*ll)],
                           ["Z", "P", "prob", "fix", "r_fix"], ["Z_new", "P_new", "prob_new", "loglik"])


_FUNCTION_CACHE: dict = {}


def filter_functions(model: Model, modes=None, estimate=None, fixes: bool = False):
    """The (cached) IMMFunctions and their CasADi step (and fix) functions of a model."""
    key = (str(model.folder.resolve()), model.manifest["model"].get("structure_hash"),
           tuple(modes) if modes else None, tuple(estimate or ()), bool(fixes))
    hit = _FUNCTION_CACHE.get(key)
    if hit is None:
        spec = HybridSpec.from_model(model, modes)
        layout = make_layout(model, spec, estimate, fixes)
        fns = IMMFunctions(model, spec, layout)
        hit = (fns, fns.step(), fns.fix() if fixes else None)
        _FUNCTION_CACHE[key] = hit
    return hit
