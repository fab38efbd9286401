#!/usr/bin/env python3
"""Wall time of the minimum-time OCP of issue 13: wmrgen.ocp.solve_min_time vs the naive formulation.

A benchmark script, not a test: it prints numbers and never fails on them.

The problem: 60 intervals, |T| <= 5 N m, mu = 0.15, minimum time from rest at the origin
to rest at (2 m, 1 m, heading 0), no-slip dynamics with per-wheel friction cones.

  baseline  what a user writes following notebook 3: CasADi Opti, 13 states, RK4 (one step
            per interval) of export_model(...).f_expl(), the squared cones with an Opti
            variable for the lateral split (the notebook's workaround), unscaled, T_f
            initialised at 2 s and everything else at 0, IPOPT defaults, expand=True.
            Capped by IPOPT's max_cpu_time (--cap, default 60 s).  A second baseline row
            uses the generated margins (margin_lon_r, margin_lon_l, margin_lateral >= 0)
            as the constraints, as a new user tries first.
  ours      wmrgen.ocp.solve_min_time(...) cold (a new NLP and solver every round, no
            warm start), --rounds times; build and solve reported separately; the
            ratio is baseline solve time / our median solve time (a lower bound when the
            baseline hit its cap or failed).
  ablation  ours without one ingredient at a time (rest guess, no scaling, limited-memory
            Hessian, the C^2 margin cone with delta 0.01 N and 1 N).
  replay    the optimal torques in wmrgen.Simulator (PiecewiseConstant, exact Coulomb,
            mu = 0.15) up to T_f: pose error at T_f, slipped?, time slipping; also for a
            plan with a 10 % friction reserve.

  mpc       (unless --no-mpc) notebook 6's closed loop (do-mpc, horizon 20, 50 ms): IPOPT time per
            MPC step of ours (shifted warm start, adaptive barrier, tol 1e-5) against the same
            controllers with IPOPT's defaults and do-mpc's unshifted warm start (baseline),
            and the patch sweep (mu on the patch 0.05, 0.06, 0.08): tracking error and time
            slipping, slip-aware vs slip-unaware.

Usage:
    python3 benchmarks/bench_ocp.py               # about 3 minutes (the baseline's cap dominates)
    python3 benchmarks/bench_ocp.py --cap 20 --rounds 3 --no-mpc
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine_info

import wmrgen
from wmrgen.ocp import export_model, solve_min_time

MU, T_MAX, N, TARGET = 0.15, 5.0, 60, (2.0, 1.0, 0.0)


def naive(cap: float, constraints: str = "split"):
    """The formulation of the issue (see the module docstring)."""
    started = time.perf_counter()
    model = wmrgen.Model("paper")
    om = export_model(model, mode="noslip")
    p = model.parameters(mu=MU)
    f, out = om.f_expl(), om.outputs()
    nx, nu = len(om.x_labels), len(om.u_labels)
    guard_labels = model.labels("noslip_outputs", "guard")

    def rk4(x, u, h):
        k1 = f(x, u, p)
        k2 = f(x + h / 2 * k1, u, p)
        k3 = f(x + h / 2 * k2, u, p)
        k4 = f(x + h * k3, u, p)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    opti = ca.Opti()
    X, U, Tf = opti.variable(nx, N + 1), opti.variable(nu, N), opti.variable()
    opti.subject_to(X[:, 0] == 0)
    s = opti.variable(N) if constraints == "split" else None
    for k in range(N):
        opti.subject_to(X[:, k + 1] == rk4(X[:, k], U[:, k], Tf / N))
        o = out(x=X[:, k], u=U[:, k], p=p)
        if constraints == "split":
            F, Nl = o["contact_force"], o["normal_load"]
            opti.subject_to(F[0] ** 2 + s[k] ** 2 <= (MU * Nl[0]) ** 2)
            opti.subject_to(F[1] ** 2 + (F[2] - s[k]) ** 2 <= (MU * Nl[1]) ** 2)
        else:
            g = o["guard"]
            for lab in ("margin_lon_r", "margin_lon_l", "margin_lateral"):
                opti.subject_to(g[guard_labels.index(lab)] >= 0)
    opti.subject_to(X[[om.x_labels.index("thetadot_r"), om.x_labels.index("thetadot_l")], N] == 0)
    opti.subject_to(opti.bounded(-T_MAX, ca.vec(U), T_MAX))
    opti.subject_to(X[:3, N] == ca.DM(TARGET))
    opti.subject_to(opti.bounded(0.2, Tf, 20.0))
    opti.minimize(Tf)
    opti.set_initial(Tf, 2.0)
    opti.solver("ipopt", {"expand": True, "print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": 3000, "max_cpu_time": cap})
    built = time.perf_counter()
    try:
        sol = opti.solve()
        stats, T, Uv = sol.stats(), float(sol.value(Tf)), np.array(sol.value(U)).reshape(nu, N).T
    except RuntimeError:
        stats, T, Uv = opti.stats(), float(opti.debug.value(Tf)), np.array(opti.debug.value(U)).reshape(nu, N).T
    solved = time.perf_counter()
    return dict(status=stats["return_status"], success=bool(stats["success"]), iterations=stats["iter_count"],
                solve=solved - built, build=built - started, T=T, U=Uv)


def row(name, status, it, solve, build, T, extra=""):
    print(f"| {name} | {status} | {it} | {solve:.3f} | {build:.3f} | {T:.5f} | {extra} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cap", type=float, default=60.0, help="IPOPT max_cpu_time of the baselines [s]")
    ap.add_argument("--rounds", type=int, default=5, help="cold solves of ours (median reported)")
    ap.add_argument("--no-mpc", action="store_true", help="skip the MPC part")
    a = ap.parse_args()
    info = machine_info()
    print("# bench_ocp: minimum-time OCP of issue 13")
    for k, v in info.items():
        print(f"- {k}: {v}")
    print(f"- casadi {ca.__version__}, numpy {np.__version__}, python {sys.version.split()[0]}")
    print(f"- problem: N = {N}, |T| <= {T_MAX} N m, mu = {MU}, rest at 0 -> rest at {TARGET}\n")

    print("| formulation | IPOPT status | iterations | solve [s] | build [s] | T_f [s] | note |")
    print("|---|---|---|---|---|---|---|")
    base = naive(a.cap, "split")
    row("baseline: Opti, 13 states, unscaled squared cones + split", base["status"], base["iterations"],
        base["solve"], base["build"], base["T"], f"cap {a.cap:g} s")
    gen = naive(a.cap, "generated")
    row("baseline: Opti, generated margins as constraints", gen["status"], gen["iterations"], gen["solve"],
        gen["build"], gen["T"], f"cap {a.cap:g} s")

    plans = []
    for _ in range(a.rounds):
        plans.append(solve_min_time("paper", TARGET, n=N, torque_max=T_MAX, mu=MU))
    ours = plans[-1]
    med = statistics.median(pl.solve_seconds for pl in plans)
    med_total = statistics.median(pl.solve_seconds + pl.build_seconds for pl in plans)
    row(f"ours: solve_min_time, cold (median of {a.rounds})", ours.status, ours.iterations, med,
        statistics.median(pl.build_seconds for pl in plans), ours.T,
        f"min solve {min(pl.solve_seconds for pl in plans):.3f} s, build + solve {med_total:.3f} s")
    ablations = [("ablation: rest guess", dict(guess="rest")),
                 ("ablation: no scaling (SI units)", dict(scaling=False)),
                 ("ablation: no scaling, rest guess", dict(scaling=False, guess="rest")),
                 ("ablation: limited-memory Hessian", dict(hessian="limited-memory")),
                 ("ablation: C^2 margin cone, delta 0.01 N", dict(cone="margin", cone_delta=0.01)),
                 ("ablation: C^2 margin cone, delta 1 N", dict(cone="margin", cone_delta=1.0))]
    for name, kw in ablations:
        pl = solve_min_time("paper", TARGET, n=N, torque_max=T_MAX, mu=MU, **kw)
        row(name, pl.status, pl.iterations, pl.solve_seconds, pl.build_seconds, pl.T)
    bound = "" if base["success"] else " (a lower bound: the baseline did not converge)"
    print(f"\nratio baseline / ours (solve, median): {base['solve'] / med:.0f}x{bound}")
    print(f"ratio baseline / ours (build + solve): {(base['solve'] + base['build']) / med_total:.0f}x{bound}")
    print(f"ours: reduced states {[ours.om.x_labels[k] for k in ours.reduced]}, reduction error "
          f"{ours.reduction_error:.1e}, smallest scaled cone value {ours.cone_values().min():.1e}")

    print("\n| replay (wmrgen.Simulator, mu = 0.15, until T_f) | T_f [s] | position error [mm] | heading error [deg] "
          "| speed at T_f [m/s] | slipped | time slipping [s] | switches |")
    print("|---|---|---|---|---|---|---|---|")
    reserve = solve_min_time("paper", TARGET, n=N, torque_max=T_MAX, mu=MU, reserve=0.1)
    for name, pl in (("ours, no reserve", ours), ("ours, 10 % friction reserve", reserve)):
        try:
            r = pl.replay(mu=MU)
        except wmrgen.SimulationError as e:  # the simulator gave up (printed, not hidden)
            print(f"| {name} | {pl.T:.4f} | replay failed: {e} | | | | | |")
            continue
        print(f"| {name} | {pl.T:.4f} | {1e3 * r.position_error:.3f} | {np.degrees(r.heading_error):.4f} | "
              f"{r.speed_at_end:.2e} | {'yes' if r.slipped else 'no'} | {r.time_slipping:.3f} | {r.switches} |")


    if not a.no_mpc:
        mpc_part()


IPOPT_DEFAULTS = {"tol": 1e-8, "mu_strategy": "monotone", "mu_init": 0.1, "warm_start_init_point": "no",
                  "acceptable_tol": 1e-6, "acceptable_iter": 15, "max_iter": 3000,
                  "warm_start_bound_push": 1e-3, "warm_start_mult_bound_push": 1e-3}


def mpc_part():
    import warnings
    warnings.filterwarnings("ignore", category=FutureWarning)
    from wmrgen.ocp.mpc import Floor, FrictionEstimator, Patch, Reference, make_controller, run_closed_loop
    model = wmrgen.Model("paper")
    ref = Reference(straight1=1.0, radius=0.8, angle=np.pi / 2, straight2=1.2, speed=0.6, accel=0.5)
    t_end = ref.duration + 1.0

    def loop(aware, mu_patch, **kw):
        floor = Floor(0.3, (Patch(0.9, 2.0, -0.5, 1.0, mu=mu_patch),))
        c = make_controller(model, aware=aware, reference=ref, mu_hat=0.5, **kw)
        est = FrictionEstimator(model, prior=0.5) if aware else None
        return run_closed_loop(c, floor, t_end, est).summary()

    print("\n## MPC (do-mpc, horizon 20 x 50 ms, notebook 6's scenario, patch mu = 0.06)\n")
    print(f"- {machine_info()['load']}")
    print("| controller | IPOPT settings | median solve [ms] | max solve [ms] | median make_step [ms] | "
          "median iterations | not converged |")
    print("|---|---|---|---|---|---|---|")
    res = {}
    for aware in (False, True):
        for label, kw in (("IPOPT defaults, unshifted warm start (baseline)", dict(ipopt=IPOPT_DEFAULTS, shift=False)),
                          ("ours", {})):
            r = res[(aware, label)] = loop(aware, 0.06, **kw)
            print(f"| {'slip-aware' if aware else 'slip-unaware'} | {label} | {r['median_solve_ms']:.1f} | "
                  f"{r['max_solve_ms']:.1f} | {r['median_step_ms']:.1f} | {r['median_iterations']:.0f} | "
                  f"{r['not_converged']} |")
    for aware in (False, True):
        b, o = res[(aware, "IPOPT defaults, unshifted warm start (baseline)")], res[(aware, "ours")]
        print(f"ratio baseline / ours, median solve, {'slip-aware' if aware else 'slip-unaware'}: "
              f"{b['median_solve_ms'] / o['median_solve_ms']:.1f}x")
    print("\n| patch mu | controller | RMS error [m] | max error [m] | time slipping [s] | median solve [ms] |")
    print("|---|---|---|---|---|---|")
    for mu_patch in (0.05, 0.06, 0.08):
        for aware in (False, True):
            r = res[(aware, "ours")] if mu_patch == 0.06 else loop(aware, mu_patch)
            print(f"| {mu_patch} | {'slip-aware' if aware else 'slip-unaware'} | {r['rms_error_m']:.4f} | "
                  f"{r['max_error_m']:.4f} | {r['time_slipping_s']:.3f} | {r['median_solve_ms']:.1f} |")


if __name__ == "__main__":
    main()
