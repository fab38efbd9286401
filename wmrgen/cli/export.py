"""`wmrgen export fmu`: an FMI 3.0 Co-Simulation FMU of a generated model (wmrgen.fmu)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="export a generated model for other tools (fmu: an FMI 3.0 FMU)",
                       description="Export a generated model for other tools.")
    what = p.add_subparsers(dest="format", required=True, metavar="FORMAT", parser_class=type(p))
    f = what.add_parser("fmu", help="an FMI 3.0 Co-Simulation FMU built from the model's generated C",
                        description="Builds an FMI 3.0 Co-Simulation FMU from generated/<model>/c with the host C "
                        "compiler: inputs the wheel torques (or voltages), outputs the state, the contact mode and "
                        "the friction use per wheel, the model's parameters tunable.  The binary is for this "
                        "platform; the FMU carries its C sources for others (see the FMU guide).  Needs the FMI "
                        "headers of FMPy (pip install 'wmrgen[fmu]').")
    f.add_argument("--model", metavar="NAME|DIR", required=True,
                   help="a shipped model name or a generated model folder")
    f.add_argument("--out", metavar="FILE.fmu", required=True, help="the FMU to write")
    f.add_argument("--force", action="store_true", help="replace an existing file")
    f.add_argument("--cc", metavar="COMPILER", help="the C compiler (default: gcc or cc on the PATH)")
    f.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fmu import build_fmu, platform_tuple
    from ..model import Model
    m = Model(args.model)
    path = build_fmu(m, args.out, force=args.force, cc=args.cc)
    print(f"{path}: FMI 3.0 Co-Simulation FMU of model {m.name} (binary for {platform_tuple()})")
    return 0
