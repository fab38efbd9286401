"""`wmrgen build`: compile the C cores of the generated models into the cache, so that the
first simulation does not wait for the compiler (scripts/setup.sh runs it at install)."""

from __future__ import annotations

import argparse
import time


def add_parser(sub) -> None:
    p = sub.add_parser("build", help="compile the models' C simulation cores into the cache (once per machine)",
                       description="Compiles generated/<model>/c into a shared library in the cache "
                       "($WMRGEN_CACHE, else ~/.cache/wmrgen) for the compiled simulation route.  Without a C "
                       "compiler it says so and exits 0: simulations then run on CVODES.")
    p.add_argument("--model", metavar="NAME|DIR", action="append",
                   help="a shipped model name or a generated model folder (repeatable; default: every shipped model)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..model import Model, available_models
    from ..sim import core

    if not core.available():
        print("no C compiler found (gcc or cc; set CC): simulations will run on the CVODES route")
        return 0
    from ..base.cache import cache_dir
    from ..cbuild import remove_stale_temporaries
    for path in remove_stale_temporaries(cache_dir()):
        print(f"removed {path} (left by a build that was killed)")
    for name in args.model or available_models():
        m = Model(name)
        started = time.perf_counter()
        path = core.build(m)
        print(f"{m.name}: {path} ({time.perf_counter() - started:.1f} s)")
    return 0
