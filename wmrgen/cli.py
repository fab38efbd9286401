"""Command line: `wmrgen derive`, `wmrgen simulate`, `wmrgen info`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .errors import WmrgenError
from .locate import repo_root
from .simulate_cli import add_commands


def _cmd_derive(args) -> int:
    try:
        from derive.model_file import ModelFileError
        from derive.pipeline import VersionMismatch, check_versions, default_models, diff_tree, render_all, \
            write_tree
    except ImportError as exc:  # SymPy is only needed here
        print(f"wmrgen derive needs the derivation dependencies ({exc.name} is missing): "
              f"pip install -e '.[derive]'", file=sys.stderr)
        return 2
    root = repo_root()
    out = Path(args.out) if args.out else root / "generated"
    models = [Path(m) for m in args.model] if args.model else default_models(root)
    if not models:
        print(f"no model files given and none found in {root / 'models'}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        check_versions()
        files, info = render_all(models, jobs=args.jobs)
    except ModelFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except VersionMismatch as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - t0
    if args.check:
        problems = diff_tree(files, out)
        if problems:
            print(f"{out} is out of date ({len(problems)} files); run `wmrgen derive` to update:", file=sys.stderr)
            for p in problems:
                print(p, file=sys.stderr)
            return 1
        print(f"{out} is up to date ({len(files)} files, regenerated in {elapsed:.1f} s)")
        return 0
    changed = write_tree(files, out)
    print(f"wrote {out}: {len(files)} files, {changed} changed, {len(models)} models, {elapsed:.1f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wmrgen", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("derive", help="regenerate generated/ from the model files (needs SymPy)")
    d.add_argument("--check", action="store_true",
                   help="do not write; exit 1 with a diff when generated/ is out of date")
    d.add_argument("--model", action="append", metavar="FILE",
                   help="model file (repeatable; default: every models/*.toml)")
    d.add_argument("--out", metavar="DIR", help="output folder (default: generated/ of the repository)")
    d.add_argument("--jobs", type=int, default=2, help="models derived in parallel (default 2)")
    d.set_defaults(func=_cmd_derive)
    add_commands(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except WmrgenError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
