"""`wmrgen reproduce`: the paper's cases against the model, as a report with figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..base.errors import InputError
from ..locate import repo_root


def add_parser(sub) -> None:
    r = sub.add_parser("reproduce", help="simulate the paper's cases and write reproduction.md with figures",
                       description="Simulate the paper's three cases and the nearest variants that switch, and "
                       "write <out>/reproduction.md with figures in <out>/figures/.  Only files this command "
                       "wrote before (listed in <out>/reproduction.json) are replaced.")
    r.add_argument("--out", metavar="DIR", help="output folder (default in a source checkout: its docs/; elsewhere "
                   "required)")
    r.add_argument("--no-figures", action="store_true", help="skip the figures (no matplotlib needed)")
    r.add_argument("--force", action="store_true", help="replace report files edited by hand")
    r.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reproduce import write_report
    root = repo_root()
    if args.out:
        out = Path(args.out)
    elif root is not None:
        out = root / "docs"
    else:
        raise InputError("give --out DIR: there is no source checkout here whose docs/ to write into")
    if not args.no_figures:
        from ..plotting import _pyplot
        _pyplot()
    progress = (lambda s: print(f"  {s}", file=sys.stderr, flush=True)) if sys.stderr.isatty() else (lambda s: None)
    path = write_report(out, figures=not args.no_figures, progress=progress, force=args.force)
    print(f"wrote {path}")
    return 0
