"""Reproduction report of the paper's three cases: what the paper says beside what
the model gives, with figures and the nearest variants that do switch."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .base.errors import InputError
from .cases import CASES, run_case
from .hybrid import Simulator
from .results import Results, first_at_peak
from .torques import Sinusoid, Step

SPIN_X0 = {"thetadot_r": 15.0, "thetadot_l": 15.0}  # wheels spinning, body at rest


def state(**values) -> np.ndarray:
    """A state vector from named entries (the rest zero), e.g. state(thetadot_r=15)."""
    from .model import Model
    labels = Model("paper").state_labels
    x = np.zeros(len(labels))
    for k, v in values.items():
        if k not in labels:
            raise InputError(f"state(): unknown state entry {k!r}; entries: {', '.join(labels)}")
        x[labels.index(k)] = v
    return x


def friction_threshold(res: Results) -> float:
    """The friction coefficient below which a no-slip run would have slipped.

    The no-slip motion and its forces (F_Lo_i, F_La, N_i) do not depend on mu; the
    per-wheel test passes iff |F_Lo_i| <= mu N_i for both wheels and the lateral force
    fits in what is left, |F_La| <= sum_i sqrt((mu N_i)^2 - F_Lo_i^2).  Both sides are
    monotone in mu: bisect for the smallest mu that passes at every sample."""
    cf, N = res.data["contact_force"], res.data["normal_load"]
    sel = res.mode == res.all_roll
    if not sel.all():
        where = ("its model has no all-rolling mode" if res.all_roll is None
                 else f"the run left the all-rolling mode {res.all_roll!r}")
        raise InputError(f"friction_threshold needs a run in which every wheel rolled: {where}")
    Flo, Fla = np.abs(cf[:, :2]), np.abs(cf[:, 2])

    def passes(mu):
        lim = mu * N
        if np.any(Flo > lim):
            return False
        cap = np.sqrt(np.maximum(lim ** 2 - Flo ** 2, 0.0)).sum(axis=1)
        return bool(np.all(Fla <= cap))

    lo, hi = 0.0, 1.0
    while not passes(hi):
        hi *= 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if passes(mid) else (mid, hi)
    return hi


def peak_ratio(res: Results) -> tuple[float, float]:
    dem, lim = res.friction_demand[:, :-1], res.friction_limit[:, :-1]  # per wheel (the last: the vehicle)
    r = np.max(dem / lim, axis=1)
    return float(r.max()), float(res.t[first_at_peak(r)])


def vehicle_ratio(res: Results) -> float:
    """Peak of the paper's whole-vehicle friction test |sum of ground forces| / (sum of mu N)."""
    f = res.data["friction"]
    return float(np.max(f[:, -2] / f[:, -1]))


def straight_line_closed_form(t, p: dict, amplitude=4.0):
    """Case I from rest in no-slip: (m r^2 + 2 I_w) theta'' = 2 T, T = A sin t, so
    theta = A/J (t - sin t), J = I_w + m r^2 / 2, and x_c = r theta."""
    m = p["m_p"] + 2 * p["m_w"]
    J = p["I_w"] + m * p["r"] ** 2 / 2
    theta = amplitude / J * (t - np.sin(t))
    return p["r"] * theta, theta


def _describe(res: Results) -> list[str]:
    ratio, t_at = peak_ratio(res)
    out = [f"- status: {res.status}; time in mode: "
           + ", ".join(f"{m} {v:.3f} s" for m, v in res.time_in_mode().items()),
           f"- peak per-wheel friction demand / limit: {ratio:.3f} at t = {t_at:.2f} s "
           f"(the paper's whole-vehicle test: {vehicle_ratio(res):.3f})",
           f"- peak |slip velocity|: {np.abs(res.slip_velocities).max():.3g} m/s"]
    if res.switches:
        out.append(f"- switches ({len(res.switches)}): "
                   + "; ".join(f"{s.time:.6f} s {s.from_mode}→{s.to_mode} ({s.reason})" for s in res.switches[:8])
                   + (" ..." if len(res.switches) > 8 else ""))
    else:
        out.append("- no switches")
    return out


REPORT_RECORD = "reproduction.json"


def write_report(out_dir: str | Path, figures: bool = True, progress=print, force: bool = False) -> Path:
    """Simulate the paper's cases and write <out_dir>/reproduction.md with figures in
    <out_dir>/figures/.  Owns only the files it recorded in <out_dir>/reproduction.json
    (wmrgen.base.owned): anything else in the folder is left alone."""
    out_dir = Path(out_dir)
    files: dict[str, bytes] = {}
    sim = Simulator("paper")
    p = sim.model.parameter_dict()
    lines = ["# Reproducing the paper's simulation cases",
             "",
             "Written by `wmrgen reproduce` (do not edit by hand).  Model `paper` with its default parameters "
             "(I_p and h are not in the paper, see `models/paper.toml`); every run starts at rest at the origin "
             "unless said otherwise (the paper gives only \"suitable initial conditions\"), runs 10 s (the paper "
             "gives no time span), and switches per wheel as described in `wmrgen/hybrid.py`.",
             ""]

    def show(res, name, title):
        if figures:
            import io

            import matplotlib.pyplot as plt

            from .plotting import plot_results
            fig = plot_results(res, None, title)
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
            plt.close(fig)
            files[f"figures/{name}.png"] = buf.getvalue()
            lines.append(f"![{title}](figures/{name}.png)")
            lines.append("")

    # ---- Case I ----------------------------------------------------------------
    progress("case I")
    c = CASES["I"]
    r1 = run_case("I", simulator=sim)
    x_cf, _ = straight_line_closed_form(r1.t, p)
    err = float(np.max(np.abs(r1.x[:, 0] - x_cf)))
    mu1 = friction_threshold(r1)
    lines += [f"## Case I: {c.title} (mu = {c.mu}, {c.torques.description})", "",
              f"**Paper:** {c.paper_claim}.", "", "**Model:**", *_describe(r1),
              f"- straight line: max |y_c| = {np.abs(r1.x[:, 1]).max():.2e} m, max |phi| = "
              f"{np.abs(r1.x[:, 2]).max():.2e} rad; x_c matches the closed form r A/J (t - sin t) to "
              f"{err:.2e} m",
              f"- it would slip only for mu < {mu1:.4f}", "",
              "**Verdict:** reproduced.", ""]
    show(r1, "case_I", "Case I: mu = 0.7, T = 4 sin t")

    # ---- Case II ---------------------------------------------------------------
    progress("case II")
    c = CASES["II"]
    r2 = run_case("II", simulator=sim)
    mu2 = friction_threshold(r2)
    ratio2, _ = peak_ratio(r2)
    # In straight no-slip motion the friction force is linear in the torque and N does not
    # depend on it, so the slip threshold of the amplitude is 4 / ratio.
    amp2 = 4.0 / ratio2
    r2a = run_case("II", simulator=sim, torques=Sinusoid(amp2 * 1.02))
    r2b = run_case("II", simulator=sim, mu=0.1)
    lines += [f"## Case II: {c.title} (mu = {c.mu}, {c.torques.description})", "",
              f"**Paper:** {c.paper_claim}.", "", "**Model:**", *_describe(r2),
              f"- the no-slip motion needs at most {ratio2:.1%} of the available friction: with these data the "
              f"robot does not slip at mu = 0.3; it would slip for mu < {mu2:.4f}", "",
              "**Verdict: not reproduced.** The paper's Fig. 5 caption itself reads \"x-y position with "
              "no-slip\".  The nearest variants that do slip (stated parameters unchanged otherwise):", "",
              f"*Variant II-a: torque amplitude 2% above the threshold, A = {amp2 * 1.02:.3f} N m (mu = 0.3):*", "",
              *_describe(r2a), "",
              "*Variant II-b: mu = 0.1 (same torques):*", "", *_describe(r2b), ""]
    show(r2, "case_II", "Case II: mu = 0.3, T = 4 sin t (model: no slip)")
    show(r2b, "case_II_mu0.1", "Case II variant: mu = 0.1, T = 4 sin t")

    # ---- Case III --------------------------------------------------------------
    progress("case III")
    c = CASES["III"]
    r3 = run_case("III", simulator=sim)
    mu3 = friction_threshold(r3)
    r3a = run_case("III", simulator=sim, x0=state(**SPIN_X0))
    r3b = run_case("III", simulator=sim, mu=0.9 * mu3)
    lines += [f"## Case III: {c.title} (mu = {c.mu}, {c.torques.description})", "",
              f"**Paper:** {c.paper_claim}.", "", "**Model:**", *_describe(r3),
              f"- it turns right (phi decreasing to {r3.x[-1, 2]:.3f} rad at 10 s) without slipping; the yaw "
              f"rate decays as the speed grows, and the friction demand settles; it would slip for mu < {mu3:.4f}",
              "- the paper's torques are constant, so \"reduction of wheel torques\" cannot happen in this case", "",
              "**Verdict: not reproduced** from rest.  Nearest variants that do switch:", "",
              "*Variant III-a: initial slip (wheels spinning at 15 rad/s, body at rest; same mu and torques) — "
              "slip, then the switch to no-slip the paper describes:*", "", *_describe(r3a), "",
              f"*Variant III-b: mu = {0.9 * mu3:.4f} (90% of the threshold):*", "", *_describe(r3b), ""]
    show(r3, "case_III", "Case III: mu = 0.7, T_R = 3, T_L = 5 N m (model: no slip)")
    show(r3a, "case_III_initial_spin", "Case III variant: wheels spinning at 15 rad/s initially")
    show(r3b, "case_III_low_mu", f"Case III variant: mu = {0.9 * mu3:.4f}")
    # ---- beyond the paper: a four-wheel skid-steer robot (models/skid_steer.toml) -----
    progress("skid-steer")
    skid = Simulator("skid_steer")
    lines += ["## Beyond the paper: a four-wheel skid-steer turn", "",
              "Model `skid_steer` (`models/skid_steer.toml`): two axles, two wheels each, one shared torque per "
              "side (split equally between its two wheels), normal loads shared by equal suspension stiffness. "
              "With both axles' lateral slip held the platform cannot yaw, so unequal side torques drive it "
              "straight until the friction demand reaches mu N; every turn is a skid.  Both runs: 1 s straight at "
              "T = 8 N m per side, then a turning step.", ""]
    for name, after, what in (("skid_steer_turn", (20.0, -16.0), "a gentle turn: the front axle skids "
                               "sideways, the rear axle rolls and holds"),
                              ("skid_steer_spin", (19.5, -17.5), "above the steady-spin torque: all four "
                               "wheels skid and the robot spins up")):
        res = skid.run(torques=Step(1.0, (8.0, 8.0), after), t_end=6.0)
        lines += [f"*T_right = {after[0]:g}, T_left = {after[1]:g} N m from 1 s: {what}.*", "", *_describe(res), ""]
        show(res, name, f"skid_steer: 8 N m per side, then T_right = {after[0]:g}, T_left = {after[1]:g} N m")
    files["reproduction.md"] = ("\n".join(lines) + "\n").encode()
    from .base.owned import write_owned
    write_owned(out_dir, files, REPORT_RECORD, "wmrgen reproduce", force=force)
    return out_dir / "reproduction.md"
