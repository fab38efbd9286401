"""The SymPy and CasADi versions generated/ is pinned to (they shape its bytes)."""

from __future__ import annotations

import casadi as ca
import sympy as sp

from wmrgen.base.errors import VersionMismatch

PINNED = {"sympy": "1.14.0", "casadi": "3.8.2"}


def check_versions() -> None:
    have = {"sympy": sp.__version__, "casadi": ca.__version__}  # type: ignore[attr-defined]  # not in casadi's stubs
    bad = {k: v for k, v in have.items() if v != PINNED[k]}
    if bad:
        raise VersionMismatch(
            "generated/ is pinned to " + ", ".join(f"{k}=={v}" for k, v in PINNED.items()) + "; this environment has "
            + ", ".join(f"{k} {v}" for k, v in bad.items()) + " (install the pinned versions: pip install -e .[dev])")
