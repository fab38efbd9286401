"""`wmrgen simulate` and `wmrgen reproduce`."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from .errors import InputError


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


def _parse_x0(text: str, labels) -> np.ndarray:
    """--x0 'thetadot_r=15,thetadot_l=15' or 13 comma-separated numbers."""
    x = np.zeros(len(labels))
    parts = [s for s in text.replace(" ", "").split(",") if s]
    if parts and all("=" in s for s in parts):
        for s in parts:
            k, v = s.split("=", 1)
            if k not in labels:
                raise InputError(f"--x0: unknown state entry {k!r}; entries: {', '.join(labels)}")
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


def _cmd_simulate(args) -> int:
    from .cases import run_case
    from .hybrid import Options, Simulator
    from .torques import parse_torque

    if args.t_end is not None and args.t_end <= 0:
        raise InputError(f"--t-end must be > 0 s, got {args.t_end:g}")
    if args.mu is not None and args.mu < 0:
        raise InputError(f"--mu must be >= 0, got {args.mu:g}")
    options = Options(integrator=args.integrator, progress=not args.quiet and sys.stderr.isatty() or args.progress)
    sim = Simulator(args.model, options)
    x0 = _parse_x0(args.x0, sim.model.state_labels) if args.x0 else None
    torques = parse_torque(args.torques) if args.torques else None
    overrides = {}
    for item in args.param or []:
        if "=" not in item:
            raise InputError(f"--param {item!r}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        try:
            overrides[k] = float(v)
        except ValueError:
            raise InputError(f"--param {k}: {v!r} is not a number") from None
    res = run_case(args.case, simulator=sim, t_end=args.t_end, mu=args.mu, torques=torques, x0=x0, **overrides)
    print(res.summary())
    if args.csv:
        print(f"wrote {res.to_csv(args.csv)}")
    if args.plot:
        from .plotting import plot_results
        plot_results(res, args.plot)
        print(f"wrote {args.plot}")
    return 0 if res.status == "completed" else 3


def _cmd_reproduce(args) -> int:
    from .reproduce import write_report
    path = write_report(args.out, figures=not args.no_figures, progress=lambda s: print(f"  {s}", flush=True))
    print(f"wrote {path}")
    return 0


def add_commands(sub) -> None:
    s = sub.add_parser("simulate", help="simulate one of the paper's cases (hybrid slip / no-slip)")
    s.add_argument("--case", required=True, type=lambda v: v.strip().upper(), choices=["I", "II", "III"],
                   help="the paper's case: I (mu 0.7, 4 sin t), II (mu 0.3, 4 sin t), III (mu 0.7, T_R 3, T_L 5)")
    s.add_argument("--t-end", type=_finite("--t-end"), metavar="SECONDS", help="simulated time (default 10 s)")
    s.add_argument("--csv", metavar="FILE", help="write the samples as CSV")
    s.add_argument("--plot", metavar="FILE.png", help="write the figure (needs matplotlib)")
    s.add_argument("--mu", type=_finite("--mu"), help="override the friction coefficient")
    s.add_argument("--torques", metavar="LAW", help="override the torques: 'T_r,T_l' (N m) or 'A*sin(w*t)'")
    s.add_argument("--x0", metavar="STATE", help="initial state: 'thetadot_r=15,thetadot_l=15' or 13 numbers "
                   "(default: at rest)")
    s.add_argument("--param", action="append", metavar="NAME=VALUE", help="override a model parameter")
    s.add_argument("--model", default="paper", help="generated model (default paper)")
    s.add_argument("--integrator", default="cvodes", choices=["cvodes", "scipy"])
    s.add_argument("--progress", action="store_true", help="show progress even when not on a terminal")
    s.add_argument("--quiet", action="store_true", help="no progress indicator")
    s.set_defaults(func=_cmd_simulate)
    r = sub.add_parser("reproduce", help="simulate the paper's cases and write docs/reproduction.md with figures")
    r.add_argument("--out", default="docs", help="output folder (default docs)")
    r.add_argument("--no-figures", action="store_true", help="skip the figures (no matplotlib needed)")
    r.set_defaults(func=_cmd_reproduce)
