"""`wmrgen simulate`: one hybrid simulation (a paper case, or torques of your own)."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from ..base.errors import InputError
from ..torques import TORQUE_SYNTAX, describe

INTEGRATORS = ("auto", "c", "cvodes", "scipy")


def _finite(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return parse


def parse_x0(text: str, labels) -> np.ndarray:
    """--x0 'thetadot_r=15,thetadot_l=15' or as many comma-separated numbers as states."""
    x = np.zeros(len(labels))
    parts = [s for s in text.replace(" ", "").split(",") if s]
    if parts and all("=" in s for s in parts):
        seen: set[str] = set()
        for s in parts:
            k, v = s.split("=", 1)
            if k not in labels:
                raise InputError(f"--x0: unknown state entry {k!r}; entries: {', '.join(labels)}")
            if k in seen:
                raise InputError(f"--x0: {k} is given twice")
            seen.add(k)
            try:
                x[labels.index(k)] = float(v)
            except ValueError:
                raise InputError(f"--x0: {k}={v!r} is not a number") from None
    else:
        try:
            vals = [float(s) for s in parts]
        except ValueError:
            raise InputError(f"--x0 {text!r}: give 'name=value,...' or {len(labels)} numbers") from None
        if len(vals) != len(labels):
            raise InputError(f"--x0 has {len(vals)} numbers; the state has {len(labels)}: {', '.join(labels)}")
        x[:] = vals
    if not np.all(np.isfinite(x)):
        raise InputError("--x0 entries must be finite")
    return x


def parse_params(items) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"--param {item!r}: expected NAME=VALUE")
        k, v = (s.strip() for s in item.split("=", 1))
        try:
            val = float(v)
        except ValueError:
            raise InputError(f"--param {k}: {v!r} is not a number") from None
        if not math.isfinite(val):
            raise InputError(f"--param {k}: {v!r} is not finite")
        if k in out:
            raise InputError(f"--param {k} is given twice")
        out[k] = val
    return out


def add_parser(sub) -> None:
    from ..sim.options import Options
    s = sub.add_parser("simulate", help="simulate a paper case or your own torques (hybrid slip / no-slip)",
                       description="Simulate one run of the hybrid slip / no-slip model and print a summary "
                       "(final pose, time in each contact mode, friction use, switches).  Output files are "
                       "checked before the run starts.  Exit status 3 if the run stopped early.",
                       epilog=f"Torque laws (--torques for both wheels, --torque-r/--torque-l for one): "
                       f"{TORQUE_SYNTAX}.")
    s.add_argument("--case", type=lambda v: v.strip().upper(), choices=["I", "II", "III"],
                   help="the paper's case: I (mu 0.7, 4 sin t), II (mu 0.3, 4 sin t), III (mu 0.7, T_R 3, T_L 5); "
                   "without it, give --torques (or --torque-r and --torque-l)")
    s.add_argument("--model", default="paper", metavar="NAME|DIR",
                   help="a shipped model or a folder written by `wmrgen derive --out` (default paper)")
    s.add_argument("--t-end", type=_finite("--t-end"), metavar="SECONDS", help="simulated time (default 10 s)")
    s.add_argument("--dt-output", type=_finite("--dt-output"), default=0.01, metavar="SECONDS",
                   help=f"output grid (default 0.01 s); a run keeps at most {Options().max_samples:,} samples "
                   f"(t_end / dt_output + 1)")
    s.add_argument("--mu", type=_finite("--mu"), help="friction coefficient of every wheel")
    s.add_argument("--param", action="append", metavar="NAME=VALUE", help="override a model parameter "
                   "(repeatable; `wmrgen info --model M` lists them)")
    s.add_argument("--torques", metavar="LAW", help="torque law of both wheels, or 'T_r,T_l'")
    s.add_argument("--torque-r", metavar="LAW", help="torque law of the right wheel")
    s.add_argument("--torque-l", metavar="LAW", help="torque law of the left wheel")
    s.add_argument("--x0", action="append", metavar="STATE", help="initial state: 'thetadot_r=15,thetadot_l=15' "
                   "or every entry (default: at rest)")
    s.add_argument("--integrator", default="auto", choices=INTEGRATORS,
                   help="auto (default: the compiled core where a C compiler exists, else cvodes), c (compiled "
                   "core, DOP853; needs a C compiler), cvodes (no compiler needed), scipy (cross-check)")
    s.add_argument("--max-switches", type=int, default=200, metavar="N",
                   help="stop the run after N contact-mode switches (default 200)")
    s.add_argument("--csv", metavar="FILE", help="write the samples as CSV")
    s.add_argument("--plot", metavar="FILE.png", help="write the figure (needs matplotlib)")
    s.add_argument("--progress", action="store_true", help="show progress on stderr even when not on a terminal")
    s.add_argument("--quiet", action="store_true", help="no progress indicator")
    s.set_defaults(func=run)


def torque_law(args, case):
    from ..torques import PerWheel, parse_torque
    base = parse_torque(args.torques, "--torques") if args.torques else (case.torques if case else None)
    if args.torque_r or args.torque_l:
        if base is None and not (args.torque_r and args.torque_l):
            raise InputError("give both --torque-r and --torque-l (or --torques for the other wheel, or --case)")
        right = parse_torque(args.torque_r, "--torque-r") if args.torque_r else base
        left = parse_torque(args.torque_l, "--torque-l") if args.torque_l else base
        return PerWheel(right, left)
    if base is None:
        raise InputError("give --case I|II|III, or the torques (--torques LAW, or --torque-r and --torque-l)")
    return base


def run(args: argparse.Namespace) -> int:
    from ..cases import get_case, scenario_parameters
    from ..hybrid import Options, Simulator
    from ..plotting import check_figure_path, check_output_path

    if args.t_end is not None and args.t_end <= 0:
        raise InputError(f"--t-end must be > 0 s, got {args.t_end:g}")
    if not args.dt_output > 0:
        raise InputError(f"--dt-output must be > 0 s, got {args.dt_output:g}")
    if args.mu is not None and args.mu < 0:
        raise InputError(f"--mu must be >= 0, got {args.mu:g}")
    if args.x0 and len(args.x0) > 1:
        raise InputError("--x0 is given twice: give every entry in one --x0 'name=value,...'")
    # every output is checked before the run
    if args.csv:
        check_output_path(args.csv, "--csv")
    if args.plot:
        check_figure_path(args.plot)
    case = get_case(args.case) if args.case else None
    law = torque_law(args, case)
    progress = (not args.quiet) and (args.progress or sys.stderr.isatty())
    if args.max_switches < 0:
        raise InputError(f"--max-switches must be >= 0, got {args.max_switches}")
    sim = Simulator(args.model, Options(integrator=args.integrator, progress=progress, max_switches=args.max_switches,
                                         dt_output=args.dt_output))
    x0 = parse_x0(args.x0[0], list(sim.model.state_labels)) if args.x0 else None
    params, words = scenario_parameters(sim.model, case, args.mu, parse_params(args.param))
    p = sim.model.parameters(**params)  # refuses bad values before the run
    t_end = args.t_end if args.t_end is not None else (case.t_end if case else 10.0)
    what = f"Case {case.name} ({case.title})" if case else "run"
    inputs = describe(law, sim.model.input_labels, sim.model.input_units)
    desc = (f"{what} on model {sim.model.name}: " + ", ".join(words) + f"; {inputs}; "
            + ("given initial state" if x0 is not None else "from rest") + f"; {t_end:g} s")
    res = sim.run(x0=x0, torques=law, t_end=t_end, description=desc, p=p)
    print(res.summary())
    if args.csv:
        print(f"wrote {res.to_csv(args.csv)}")
    if args.plot:
        from ..plotting import plot_results
        plot_results(res, args.plot)
        print(f"wrote {args.plot}")
    return 0 if res.status == "completed" else 3
