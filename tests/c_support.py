"""Compile the generated C and call it from Python (ctypes), for the tests."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from .conftest import GENERATED, ROOT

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
        raise AssertionError(f"command failed ({proc.returncode}): {' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}")
    return proc


def shared_library(model: str, precision: str, out_dir: Path, extra_sources=(), flags=("-O2",)) -> ctypes.CDLL:
    lib = out_dir / f"lib_{model}_{precision}.so"
    srcs = [str(source(model, precision)), *map(str, extra_sources)]
    run([HOST_CC, *STRICT, *flags, "-fPIC", "-shared", "-I", str(GENERATED / model / "c"), *srcs, "-o", str(lib),
         "-lm"])
    return ctypes.CDLL(str(lib))


class CFunctions:
    """Call generated C functions by their manifest signature.

    Inputs are taken by name from the keyword arguments (extra ones are ignored).
    The constants c of a two-stage <name>_eval are computed by calling its
    <name>_prepare on the p given, unless c itself is given."""

    def __init__(self, lib: ctypes.CDLL, model: str, precision: str):
        self.lib, self.model, self.precision = lib, model, precision
        self.meta = manifest(model)["c_functions"]
        self.dtype = np.float32 if precision == "float" else np.float64
        self.suffix = "_f" if precision == "float" else ""
        self.prefix = manifest(model)["c_prefix"]

    def __call__(self, name: str, **inputs) -> dict[str, np.ndarray]:
        sig = self.meta[name]
        if "prepare" in sig and "c" not in inputs:
            inputs = {**inputs, "c": self.raw(sig["prepare"], **inputs)["c"]}
        return {n: (o.reshape(rows, cols) if cols > 1 else o).astype(float)
                for n, (o, rows, cols) in self._call(name, inputs).items()}

    def raw(self, name: str, **inputs) -> dict[str, np.ndarray]:
        """Outputs in the C precision, flat (to pass the constants c on unrounded)."""
        return {n: o for n, (o, _, _) in self._call(name, inputs).items()}

    def _call(self, name, inputs):
        sig = self.meta[name]
        fn = getattr(self.lib, f"{self.prefix}_{name}{self.suffix}")
        args, outs = [], {}
        keep = []
        for n, size in sig["inputs"]:
            a = np.ascontiguousarray(np.asarray(inputs[n], dtype=self.dtype).ravel())
            assert a.size == size, (name, n, a.size, size)
            keep.append(a)
            args.append(a.ctypes.data_as(ctypes.c_void_p))
        for n, rows, cols in sig["outputs"]:
            o = np.full(rows * cols, np.nan, dtype=self.dtype)
            outs[n] = (o, rows, cols)
            args.append(o.ctypes.data_as(ctypes.c_void_p))
        fn.restype = ctypes.c_int
        status = fn(*args)
        assert status == 0
        return outs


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
