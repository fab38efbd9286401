"""`wmrgen derive`: regenerate model folders from model files (needs SymPy)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ..base.errors import InputError
from ..locate import repo_root


def add_parser(sub) -> None:
    d = sub.add_parser("derive", help="derive model files into generated model folders (needs SymPy)",
                       description="Derive the slip dynamics of model files and write, per model, a folder "
                       "<out>/<model>/ with the CasADi functions, the C code, the equations and a manifest. "
                       "Only files the pipeline wrote before (listed in a manifest) are replaced; nothing "
                       "else is touched.")
    d.add_argument("--model", action="append", metavar="FILE",
                   help="model file (repeatable; default in a source checkout: every models/*.toml)")
    d.add_argument("--out", metavar="DIR", help="output folder, one subfolder per model (default when run inside "
                   "a source checkout: its generated/; elsewhere required)")
    d.add_argument("--check", action="store_true",
                   help="do not write; exit 1 with a diff when the output folder is out of date")
    d.add_argument("--force", action="store_true",
                   help="also replace generated files that were edited by hand (never files wmrgen did not write)")
    d.add_argument("--jobs", type=int, default=2, help="models derived in parallel (default 2)")
    d.add_argument("--full", action="store_true",
                   help="derive every model again, even one whose folder holds a verified render of the same "
                        "model file, pipeline source and library versions (derive/render_cache.py)")
    d.add_argument("--progress", action="store_true",
                   help="report each model's phases on stderr even when it is not a terminal")
    d.add_argument("--quiet", action="store_true", help="no progress report (default on a terminal: one line "
                   "per model and phase on stderr)")
    d.set_defaults(func=run)


def _working_in(root: Path) -> bool:
    """Whether the user works inside the checkout (the current folder is in it), or named it
    with $WMRGEN_ROOT: only then is its generated/ the default output.  An editable install
    run from elsewhere has a checkout too, but writing into it would change the installed
    package behind the user's back."""
    if os.environ.get("WMRGEN_ROOT"):
        return True
    try:
        here, top = Path.cwd().resolve(), root.resolve()
    except OSError:
        return False
    return here == top or top in here.parents


def run(args: argparse.Namespace) -> int:
    try:
        from derive.pipeline import REFERENCE, check_versions, index_readme, reference_file, render_all
        from derive.tree import diff_tree, write_tree
    except ImportError as exc:  # SymPy is needed here only
        raise InputError(f"wmrgen derive needs the derivation dependencies ({exc.name} is missing): "
                         f"pip install 'wmrgen[derive]'") from None
    if args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    root = repo_root()
    if args.out:
        out = Path(args.out)
    elif root is not None and (args.check or _working_in(root)):
        out = root / "generated"
    elif root is not None:
        raise InputError(f"give --out DIR: the current folder is not inside the source checkout {root}, and "
                         f"wmrgen derive does not write into an installed package's source tree")
    else:
        raise InputError("give --out DIR: there is no source checkout here whose generated/ to write into")
    if args.model:
        models = [Path(m) for m in args.model]
    elif root is not None:
        models = sorted((root / "models").glob("*.toml"))
    else:
        raise InputError("give --model FILE: there is no source checkout here whose models/ to derive")
    if not models:
        raise InputError(f"no model files given and none found in {root / 'models' if root else '.'}")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    if not args.check:  # refuse an output folder that cannot be written before the derivation runs
        from ..base.owned import check_writable
        check_writable(out, "--out" if args.out else "output folder")
    t0 = time.perf_counter()
    check_versions()
    progress = not args.quiet and (args.progress or sys.stderr.isatty())
    files, info = render_all(models, jobs=args.jobs, out_root=out, reuse=not args.full, progress=progress)
    elapsed = time.perf_counter() - t0
    reused = sum(1 for i in info.values() if i.get("reused"))
    how = (f"{reused} of {len(models)} models matched a verified render of the same sources, "
           f"{len(models) - reused} derived; --full derives all" if reused else "derived")
    if args.check:
        problems = diff_tree(files, out, {"README.md": index_readme, REFERENCE: reference_file})
        if problems:
            print(f"{out} is out of date ({len(problems)} files); run `wmrgen derive` to update:", file=sys.stderr)
            for p in problems:
                print(p, file=sys.stderr)
            return 1
        print(f"{out} is up to date ({len(files)} files, {how}, {elapsed:.1f} s)")
        return 0
    if progress:
        print(f"writing {out}", file=sys.stderr, flush=True)
    plan = write_tree(files, out, {"README.md": index_readme, REFERENCE: reference_file}, force=args.force,
                      waiting=lambda: print(f"waiting for another process writing {out} to finish", file=sys.stderr,
                                            flush=True))
    for note in plan.notes:
        print(f"note: {note}", file=sys.stderr)
    changed = len(plan.write) + len(plan.delete)
    print(f"wrote {out}: {len(models)} model{'s' if len(models) != 1 else ''}, {len(files)} files, "
          f"{changed} changed ({len(plan.delete)} removed), {how}, {elapsed:.1f} s")
    return 0
