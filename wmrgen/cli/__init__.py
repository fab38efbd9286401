"""The command line: `wmrgen derive | simulate | reproduce | sweep | build | export | info | import`.

Every command is a module of this package with ``add_parser(sub)``; ``main`` turns
every error into one line on stderr and an exit status (no traceback reaches a
user; set WMRGEN_DEBUG=1 to see one):

    0  success            1  `derive --check` found generated files out of date
    2  bad input or usage  3  a simulation stopped early (tipped, switch cap)
    4  a compiler or the environment failed     70  an internal error (a bug: please report it)
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence

from ..base.errors import CBuildError, VersionMismatch, WmrgenError, WmrgenWarning
from . import build, derive, export, import_urdf, info, reproduce, simulate, sweep

COMMANDS = (derive, simulate, reproduce, sweep, build, export, info, import_urdf)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="wmrgen", description="Slip dynamics of wheeled mobile robots: derive the model "
                     "(SymPy), simulate and linearize it (CasADi, C).")
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"wmrgen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
    print(f"warning: {text}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = bool(os.environ.get("WMRGEN_DEBUG"))
    with warnings.catch_warnings():
        if not debug:
            warnings.showwarning = _show_warning
            warnings.simplefilter("default", WmrgenWarning)
        try:
            return int(args.func(args))
        except (CBuildError, VersionMismatch) as exc:
            _fail(exc, debug)
            return 4
        except WmrgenError as exc:
            _fail(exc, debug)
            return 2
        except BrokenPipeError:  # e.g. `wmrgen info | head`: the reader left; say nothing
            try:
                sys.stdout = open(os.devnull, "w")
            except OSError:
                pass
            return 141
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        except OSError as exc:
            _fail(exc, debug, f"{exc.filename or ''}{': ' if exc.filename else ''}{exc.strerror or exc}")
            return 2
        except Exception as exc:  # a bug: still one line, unless debugging
            if debug:
                raise
            print(f"internal error: {type(exc).__name__}: {_first_line(exc)} (a bug in wmrgen: please report it; "
                  f"WMRGEN_DEBUG=1 shows the traceback)", file=sys.stderr)
            return 70


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _fail(exc: BaseException, debug: bool, text: str | None = None) -> None:
    if debug:
        raise exc
    print(f"error: {text or _first_line(exc)}", file=sys.stderr)
