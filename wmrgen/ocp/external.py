"""CasADi's own C code of the model's functions, compiled for ``casadi.external``.

The C in ``generated/<model>/c/`` is wmrgen's embedded C (its own calling convention,
no CasADi metadata): it is not a CasADi external library, and ``casadi.external`` on it
finds no signature (it loads as ``(i0)->(o0)`` and crashes when called).  For compiled
functions inside Opti or nlpsol, use this instead:

    lib = wmrgen.ocp.build_external("paper", functions=["noslip_rhs", "noslip_outputs"])
    f = casadi.external("noslip_rhs", str(lib))          # same signature as model.function("noslip_rhs")

Each function is emitted by ``casadi.CodeGenerator`` with its Jacobian ``jac_<name>``
(derivatives >= 1) and the Jacobian of that ``jac_jac_<name>`` (derivatives = 2), which is
where ``external`` looks for derivatives: so ``casadi.jacobian`` of an external call is
exact, and IPOPT's exact Hessian works through it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import casadi as ca

from ..base.errors import CBuildError, InputError
from ..model import Model


def default_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "wmrgen" / "external"


def build_external(model: str | Model = "paper", functions=None, out_dir: str | Path | None = None,
                   derivatives: int = 1, compiler: str | None = None, flags=("-O1",),
                   name: str | None = None) -> Path:
    """Generate C for `functions` with CasADi's CodeGenerator and compile it into a shared
    library; return its path (reused when the same code was built before).

    functions: names of generated functions (``model.manifest["functions"]``; default: all
    of them) and/or ``casadi.Function`` objects (e.g. ``export_model(...).friction_cones()``).
    derivatives: 0, 1 (add ``jac_<name>``) or 2 (also ``jac_jac_<name>``).
    compiler: a C compiler on the PATH (default gcc, else cc).  out_dir: where the .c and
    the .so go (default ~/.cache/wmrgen/external)."""
    m = model if isinstance(model, Model) else Model(model)
    if derivatives not in (0, 1, 2):
        raise InputError(f"derivatives must be 0, 1 or 2, got {derivatives!r}")
    if functions is None:
        functions = sorted(m.manifest["functions"])
    elif isinstance(functions, (str, ca.Function)):
        functions = [functions]
    funcs: list[ca.Function] = []
    for f in functions:
        if isinstance(f, str):
            funcs.append(m.function(f))
        elif isinstance(f, ca.Function):
            funcs.append(f)
        else:
            raise InputError(f"functions: each entry must be a generated function name or a casadi.Function, "
                             f"got {type(f).__name__}")
    if not funcs:
        raise InputError("functions: give at least one function")
    names = [f.name() for f in funcs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"functions: names must be unique, got {dup} twice")
    exe = compiler or shutil.which("gcc") or shutil.which("cc")
    if exe is None or shutil.which(exe) is None:
        raise CBuildError(f"no C compiler {compiler or 'gcc/cc'} on the PATH (apt-get install gcc libc6-dev)")
    out = Path(out_dir) if out_dir is not None else default_dir()
    out.mkdir(parents=True, exist_ok=True)

    stem = name or f"wmrgen_{m.name}_external"
    if not stem.isidentifier():
        raise InputError(f"name must be a C identifier, got {stem!r}")
    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True})
    for f in funcs:
        cg.add(f)
        if derivatives >= 1:
            jac = f.jacobian()
            cg.add(jac)
            if derivatives == 2:
                cg.add(jac.jacobian())
    code = cg.dump()
    digest = hashlib.sha256((code + " ".join(flags) + str(exe)).encode()).hexdigest()[:12]
    lib = out / f"{stem}_{digest}.so"
    if lib.is_file():
        return lib
    tmp = out / f".{stem}_{digest}.{os.getpid()}"
    tmp.mkdir(exist_ok=True)
    try:
        cg.generate(str(tmp) + os.sep)
        src = tmp / f"{stem}.c"
        built = tmp / lib.name
        cmd = [exe, "-fPIC", "-shared", *flags, str(src), "-o", str(built), "-lm"]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            raise CBuildError(f"{' '.join(cmd)} failed: {run.stderr.strip()[-2000:]}")
        shutil.copy2(src, out / f"{stem}_{digest}.c")
        if (tmp / f"{stem}.h").is_file():
            shutil.copy2(tmp / f"{stem}.h", out / f"{stem}_{digest}.h")
        os.replace(built, lib)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return lib
