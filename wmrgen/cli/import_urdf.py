"""`wmrgen import urdf ROBOT.urdf --out robot.toml`: a model file from a URDF (no SymPy needed)."""

from __future__ import annotations

import argparse

from ..urdf_import import DEFAULT_GRAVITY, DEFAULT_MU, _count


def add_parser(sub) -> None:
    p = sub.add_parser("import", help="write a model file from another format (urdf)",
                       description="Write a wmrgen model file (TOML) from a robot description in another format.")
    formats = p.add_subparsers(dest="format", required=True, metavar="FORMAT", parser_class=type(p))
    u = formats.add_parser(
        "urdf", help="a model file from a URDF",
        description="Writes a model file from a URDF: the base link's inertial as the platform, continuous or "
        "revolute joints turning a <cylinder> collision about the body y axis as wheels (axles, radii, masses, "
        "spin and yaw inertias), <sphere> collisions touching the ground as castors, other fixed links with a "
        "mass as payloads.  Every number is a parameter with its unit and a source naming the URDF element.  "
        "What cannot be mapped (a mesh-only wheel, a steered wheel, a prismatic joint, a wheel axis not across "
        "the body) is refused in one line naming the joint or link.  The file passes the model-file checks "
        "before it is written; then `wmrgen derive --model FILE --out DIR`.")
    u.add_argument("urdf", metavar="ROBOT.urdf", help="the URDF file")
    u.add_argument("--out", metavar="FILE", required=True, help="the model file to write (.toml)")
    u.add_argument("--force", action="store_true", help="replace FILE if it exists")
    u.add_argument("--name", help="the model's name (default: the URDF robot's name, as a lower-case identifier)")
    u.add_argument("--base", metavar="LINK", help="the platform link (default: the first link with a mass from "
                   "the root along fixed joints)")
    u.add_argument("--fixed", metavar="JOINT", action="append", default=[],
                   help="treat this joint as fixed (e.g. a spinning lidar head or an arm; repeatable)")
    u.add_argument("--mu", type=float, default=DEFAULT_MU,
                   help=f"the wheels' Coulomb friction coefficient, not in a URDF (default {DEFAULT_MU})")
    u.add_argument("--rolling-resistance", metavar="C", type=float, default=0.0,
                   help="the castors' rolling-resistance coefficient (default 0)")
    u.add_argument("--gravity", type=float, default=DEFAULT_GRAVITY,
                   help=f"gravitational acceleration [m/s^2] (default {DEFAULT_GRAVITY})")
    drives = u.add_mutually_exclusive_group()
    drives.add_argument("--side-drives", dest="shared", action="store_true", default=None,
                        help="one shared drive per side (default when a side has more than one wheel)")
    drives.add_argument("--wheel-drives", dest="shared", action="store_false",
                        help="every wheel its own input")
    u.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..urdf_import import import_urdf
    text = import_urdf(args.urdf, args.out, name=args.name, base=args.base, fixed=args.fixed, mu=args.mu,
                       gravity=args.gravity, rolling_resistance=args.rolling_resistance,
                       shared_side_drives=args.shared, force=args.force)
    counts = ", ".join(_count(text.count(f"\n[[{t}s]]\n"), t) for t in ("wheel", "castor", "payload"))
    print(f"wrote {args.out}: {counts}; next: wmrgen derive --model {args.out} --out DIR")
    return 0
