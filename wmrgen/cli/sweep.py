"""`wmrgen sweep`: a parameter study from a TOML file, locally or on a Dask cluster."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import time
from pathlib import Path

from ..base.errors import InputError

EXAMPLE = '''\
# wmrgen sweep: where does Case II slip?  (wmrgen sweep this.toml --out DIR --slip-map map.png)
model = "paper"          # a shipped model, or a folder written by `wmrgen derive --out` (relative to this file)
t_end = 10.0             # simulated time of every run [s]
seed = 1                 # seeds the random axes (run k draws the same values on any engine)
samples = 20             # random draws per grid point
trajectories = 3         # also keep the samples of 3 runs spread over the sweep (or [0, 17], or "all")
# chunk_size = 200       # runs per chunk (default: about 1 s of work per chunk)

[torque]                 # the law and its fixed values: constant (T_r, T_l), sinusoid (amplitude, omega,
law = "sinusoid"         # phase, offset), step (time, before, after), ramp (t_start, t_end, start, end);
amplitude = 4.0          # a value for both wheels, or amplitude_r / amplitude_l for one
omega = 1.0

[parameters]             # fixed parameter values (`wmrgen info --model paper` lists them)
h = 0.2

[x0]                     # fixed initial state entries (default: at rest); speed = v starts rolling straight
# thetadot_r = 0.0

[options]                # keyword arguments of wmrgen.Options (the compiled C route is the default)
max_switches = 200

[grid]                   # crossed axes: a list, {start, stop, num} (scale = "log"), or {start, stop, step}
torque.amplitude = {start = 1.0, stop = 8.0, num = 8}

[random]                 # drawn per run: uniform, loguniform, normal = [mean, sd], choice = [...]
mu = {uniform = [0.05, 0.3]}
'''


def _positive_int(name):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if v < 0:
            raise argparse.ArgumentTypeError(f"{name} is a negative count ({v})")
        if v == 0:
            raise argparse.ArgumentTypeError(f"{name} must be at least 1")
        return v
    return parse


def _seconds(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--dask-timeout must be a number of seconds, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"--dask-timeout must be > 0 s, got {text!r}")
    return v


@contextlib.contextmanager
def _one_interrupt():
    """Ctrl-C stops the sweep once: the first SIGINT raises KeyboardInterrupt (the runner stops
    the workers, the finished chunks stay); a further one while that clean stop runs is
    ignored, so that it cannot cut the stop short or end the process by a traceback.  Only
    where Python's own Ctrl-C handler is in place: a SIGINT the parent process set to be
    ignored (a background job of a non-interactive shell) stays ignored, as POSIX asks."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    stopping = []

    def handler(signum, frame):
        if not stopping:
            stopping.append(signum)
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def add_parser(sub) -> None:
    s = sub.add_parser("sweep", help="a parameter study: many runs over a grid or random design, to Parquet",
                       description="Run the sweep a TOML file declares (see --example) into a folder: "
                       "DIR/summary.parquet (one row per run: inputs, status, time in each mode, switches, slip "
                       "onset, peak friction use, critical mu, final pose, energy and work) and, if asked, "
                       "DIR/trajectories.parquet.  The same command again resumes an interrupted sweep without "
                       "redoing its finished chunks; a folder holding another sweep is refused.  Local worker "
                       "processes by default, or a Dask cluster (--dask).",
                       epilog="Resume or plot a stored sweep without its TOML: wmrgen sweep --out DIR [--slip-map "
                       "map.png].")
    s.add_argument("spec", nargs="?", metavar="SWEEP.toml", help="the sweep (omit it to resume or plot --out DIR)")
    s.add_argument("--out", metavar="DIR", help="output folder (new, empty, or holding this sweep)")
    s.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler (tcp://HOST:PORT), or 'local' for a "
                   "LocalCluster of this machine's cores")
    s.add_argument("--dask-timeout", type=_seconds, default=10.0, metavar="SECONDS",
                   help="how long to try to reach the scheduler (default 10 s)")
    s.add_argument("--workers", type=_positive_int("--workers"), metavar="N",
                   help="local worker processes (default: every core)")
    s.add_argument("--chunk-size", type=_positive_int("--chunk-size"), metavar="N",
                   help="runs per chunk (default: from the TOML, else about 1 s of work)")
    s.add_argument("--slip-map", metavar="FILE.png", help="draw the slip map (needs matplotlib)")
    s.add_argument("--x", metavar="AXIS", help="slip map x axis (default mu, if swept)")
    s.add_argument("--y", metavar="AXIS", help="slip map y axis (default: the first other axis)")
    s.add_argument("--example", action="store_true", help="print an example sweep file and exit")
    s.add_argument("--progress", action="store_true", help="show progress on stderr even when not on a terminal")
    s.add_argument("--quiet", action="store_true", help="no progress indicator")
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.example:
        sys.stdout.write(EXAMPLE)
        return 0
    from ..sweep.chunk import column_name
    from ..sweep.design import Sweep
    from ..sweep.store import read_identity
    if not args.out:
        raise InputError("give --out DIR (the folder the sweep writes to, or holds)")
    if args.dask and args.workers:
        raise InputError("--workers sets the local processes; a Dask cluster has its own workers")
    out = Path(args.out)
    if args.spec:
        sweep = Sweep.from_toml(args.spec)
    else:
        ident = read_identity(out) if out.is_dir() else None
        if ident is None:
            raise InputError(f"give the sweep file: --out {out} holds no sweep to resume")
        sweep = Sweep.from_dict(ident["spec"], source=str(out / "sweep.json"))
    if args.slip_map:
        from ..sweep.slipmap import check_figure
        check_figure(args.slip_map)
        axes = [column_name(a) for a in sweep.axes]
        for flag, name in (("--x", args.x), ("--y", args.y)):
            if name and column_name(name) not in axes:
                raise InputError(f"{flag} {name}: not an axis of the sweep; axes: {', '.join(sweep.axes)}")
        if len(axes) < 2 and not (args.x and args.y):
            raise InputError(f"--slip-map needs two swept axes; the sweep has {', '.join(sweep.axes)}")
    elif args.x or args.y:
        raise InputError("--x and --y choose the axes of --slip-map: give --slip-map FILE.png too")
    progress = (not args.quiet) and (args.progress or sys.stderr.isatty())

    from ..sweep.runner import run as run_sweep
    from ..sweep.store import SweepResult
    started = time.perf_counter()
    with _one_interrupt():
        try:
            res = run_sweep(sweep, out, dask=args.dask, workers=args.workers, chunk_size=args.chunk_size,
                            progress=progress, dask_timeout=args.dask_timeout)
        except KeyboardInterrupt:
            saved = len(list((out / "parts").glob("summary-*.parquet"))) if (out / "parts").is_dir() else 0
            print(f"\ninterrupted: {saved} finished chunk{'s' if saved != 1 else ''} kept in {out}; run the "
                  f"same command again to resume", file=sys.stderr)
            return 130
    counts = res.counts()
    slipped = counts.pop("slipped")
    words = ", ".join(f"{v} {k}" for k, v in counts.items())
    rate = f", {res.ran / res.elapsed:.0f} runs/s" if res.ran and res.elapsed else ""
    note = f"{res.ran} run{'s' if res.ran != 1 else ''} now{rate}" if res.ran else "already complete"
    print(f"{res.summary_path}: {res.n_runs} runs ({words}); {slipped} slipped; {note} "
          f"({time.perf_counter() - started:.1f} s)")
    if res.trajectories_path.exists():
        print(f"{res.trajectories_path}: trajectories of {len(sweep.trajectory_runs)} runs")
    bad = counts.get("failed", 0) + counts.get("crashed", 0)
    if bad:
        print(f"warning: {bad} runs failed or crashed (status and message are in the summary)", file=sys.stderr)
    if args.slip_map:
        from ..sweep.slipmap import slip_map
        slip_map(SweepResult(out), x=args.x, y=args.y, path=args.slip_map)
        print(f"wrote {args.slip_map}")
    return 0
