"""Compile the generated C and call it from Python (ctypes), for the tests."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from wmrgen.cbuild import RUNTIME_C, CLibrary

from .conftest import GENERATED

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
HOST_CC = shutil.which("gcc") or shutil.which("cc")


def manifest(model: str) -> dict:
    return json.loads((GENERATED / model / "manifest.json").read_text())


def source(model: str, precision: str) -> Path:
    suffix = "_f" if precision == "float" else ""
    return GENERATED / model / "c" / f"wmrgen_{model}{suffix}.c"


def run(cmd, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise AssertionError(f"command failed ({proc.returncode}): {' '.join(map(str, cmd))}\n"
                             f"{proc.stdout}\n{proc.stderr}")
    return proc


def shared_library(model: str, precision: str, out_dir: Path, extra_sources=(), flags=("-O2",)) -> Path:
    """The generated C of a model compiled with the strict flags into a shared library."""
    lib = out_dir / f"lib_{model}_{precision}.so"
    srcs = [str(source(model, precision)), *map(str, extra_sources)]
    run([HOST_CC, *STRICT, *flags, "-fPIC", "-shared", "-I", str(GENERATED / model / "c"), "-I", str(RUNTIME_C), *srcs,
         "-o", str(lib), "-lm"])
    return lib


class CFunctions(CLibrary):
    """wmrgen.cbuild's caller of the generated C functions (by manifest signature), on a
    library the tests compiled themselves; `meta` is the manifest's c_functions."""

    @property
    def meta(self) -> dict:
        return self.signatures


def reference(model, sig: dict, args: dict) -> dict[str, np.ndarray]:
    """The CasADi values a C function must reproduce: its manifest "reference" map
    (C output -> [CasADi function, output]), each CasADi function called once on the
    inputs it takes (by name, from args)."""
    results = {}
    out = {}
    for c_out, (file, f_out) in sig["reference"].items():
        if file not in results:
            f = model.function(file)
            results[file] = f.call({k: args[k] for k in f.name_in()})
        out[c_out] = np.array(results[file][f_out])
    return out
