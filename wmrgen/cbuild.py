"""Build the generated C of a model and call it from Python.

The C in ``generated/<model>/c/`` is plain C99 (no heap, no static state); this
module compiles it with a host compiler into a shared library and calls its
functions through ctypes by the signatures in the manifest, builds programs
(e.g. a driver of the fixed-step simulation), and cross-compiles for a
microcontroller to report code size:

    lib = load("paper")                                  # compiles once into a cache folder
    out = lib("noslip_rhs", x=x, u=u, p=p)               # {"xdot": array(13)}
    exe = compile_program([my_main_c, *sources("paper", step=True)], "run")
    sizes = cross_size(sources("paper", "float", step=True))   # Cortex-M4F, -O2, per object
    image = cross_link([firmware_c, *sources("paper", "float", step=True)], "fw.elf")

Nothing here is needed by the simulator; it needs a C compiler (gcc or cc on the
PATH, arm-none-eabi-gcc for the cross build).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .base.errors import CBuildError, InputError
from .model import Model

PRECISIONS = {"double": ("", np.float64), "float": ("_f", np.float32)}
# The runtime's C (the structured mode solve every model's hybrid core includes, with the model's
# sizes): on the include path of every build here.
RUNTIME_C = Path(__file__).resolve().parent / "csrc"
RUNTIME_SOURCES = (RUNTIME_C / "wm_structured.c", RUNTIME_C / "wm_structured.h")
STRICT = ("-std=c99", "-Wall", "-Wextra", "-pedantic")
CORTEX_M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")


def host_compiler() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise CBuildError("no host C compiler (gcc or cc) on the PATH")
    return cc


def _model(model) -> Model:
    return model if isinstance(model, Model) else Model(model)


def _suffix(precision: str) -> str:
    if precision not in PRECISIONS:
        raise InputError(f"precision must be 'double' or 'float', got {precision!r}")
    return PRECISIONS[precision][0]


def c_folder(model) -> Path:
    return _model(model).folder / "c"


def step_available(model, precision: str = "double") -> bool:
    """True if generated/<model>/c holds the hybrid core (<prefix>_hybrid.c: the adaptive
    run, the batch and the fixed-step stepper)."""
    m = _model(model)
    return (c_folder(m) / f"{m.manifest['c_prefix']}_hybrid{_suffix(precision)}.c").exists()


def sources(model, precision: str = "double", step: bool = False) -> list[Path]:
    """The generated C sources of a model: the dynamics, and with step=True also the
    hybrid core with its fixed-step stepper (an error if it has not been generated).
    Each source and its header must hash to what the manifest records (GeneratedMismatch
    naming the file)."""
    m = _model(model)
    sfx, prefix, folder = _suffix(precision), m.manifest["c_prefix"], c_folder(m)
    out = [folder / f"{prefix}{sfx}.c"]
    if step:
        if not step_available(m, precision):
            raise CBuildError(f"{folder} has no {prefix}_hybrid{sfx}.c (the hybrid core); "
                              f"regenerate with `wmrgen derive`")
        out.append(folder / f"{prefix}_hybrid{sfx}.c")
    for path in out:
        if not path.exists():
            raise CBuildError(f"{path} is missing; run `wmrgen derive`")
    for path in out:  # C of another derivation than the manifest would not fit its signatures
        m.check_file(f"c/{path.name}")
        m.check_file(f"c/{path.stem}.h")
    return out


TEMP_TAG = ".wmrgen-tmp"  # in the name of every temporary a build writes next to its output
STALE_AGE = 86400.0  # [s] a temporary this old is stale whoever wrote it (a build takes minutes)


def temp_name(stem: str) -> str:
    """The name of a build's temporary next to its output: the stem, the host and the pid
    of the build, so that a later build can tell one of a dead process
    (remove_stale_temporaries)."""
    return f".{stem}.{_host()}.{os.getpid()}.{os.urandom(4).hex()}{TEMP_TAG}"


def _host() -> str:
    return "".join(c if c.isalnum() else "_" for c in os.uname().nodename)[:40] or "host"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # someone else's live process
    return True


def remove_stale_temporaries(folder) -> list[Path]:
    """Remove the temporaries (files or folders) that builds killed mid-way left in folder:
    those named by temp_name (or, from earlier versions, tmp* folders holding only a
    libwmcore_* file) whose build process is dead -- same host, pid not running -- or that
    are older than STALE_AGE.  A live build's temporary is kept: concurrent builds never see
    half a library (each writes its own temporary and renames it into place).  The paths
    removed."""
    import time
    folder = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    host = _host()
    now = time.time()
    for e in entries:
        try:
            age = now - e.lstat().st_mtime
        except OSError:
            continue
        if e.name.endswith(TEMP_TAG) and e.name.startswith("."):
            parts = e.name[:-len(TEMP_TAG)].split(".")
            try:
                e_host, pid = parts[-3], int(parts[-2])
            except (IndexError, ValueError):
                continue
            stale = age > STALE_AGE or (e_host == host and not _pid_alive(pid))
        elif e.name.startswith("tmp") and e.is_dir() and not e.is_symlink():
            try:
                inside = list(e.iterdir())
            except OSError:
                continue
            stale = age > STALE_AGE and all(f.name.startswith("libwmcore_") for f in inside)
        else:
            continue
        if stale:
            try:
                if e.is_dir() and not e.is_symlink():
                    shutil.rmtree(e)
                else:
                    e.unlink()
                removed.append(e)
            except FileNotFoundError:
                pass  # another build removed it first
            except OSError:
                continue
    return removed


def _run(cmd, what: str, **kw) -> subprocess.CompletedProcess:
    try:
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    except OSError as e:
        raise CBuildError(f"{what}: cannot run {cmd[0]}: {e}") from None
    if proc.returncode != 0:
        raise CBuildError(f"{what} failed (exit {proc.returncode}): {' '.join(map(str, cmd))}\n"
                          f"{proc.stdout}\n{proc.stderr}".strip())
    return proc


def compile_program(srcs, output, cc: str | None = None, flags=("-O2",), include=(), libs=("-lm",),
                    shared: bool = False) -> Path:
    """Compile and link C sources into a program (or, with shared=True, a shared library).
    The folders of the sources and the runtime's (RUNTIME_C) are on the include path; warnings are
    errors."""
    srcs = [Path(s) for s in srcs]
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    inc = [*sorted({str(s.parent) for s in srcs} | {str(i) for i in include}), str(RUNTIME_C)]
    cmd = [cc or host_compiler(), *STRICT, "-Werror", *flags, *(["-fPIC", "-shared"] if shared else []),
           *[f"-I{i}" for i in inc], *srcs, "-o", output, *libs]
    _run(cmd, "compiling " + ", ".join(s.name for s in srcs))
    return output


def run_program(path, *args, timeout: float = 120.0) -> str:
    """Run a built program; its standard output (an error if it fails)."""
    return _run([path, *args], f"running {Path(path).name}", timeout=timeout).stdout


@dataclass(frozen=True)
class Size:
    """Sizes from `size` [bytes]: text (code and constants, in flash), data (initialized
    variables: flash and RAM), bss (zeroed variables, RAM); and the compiler's warnings."""

    text: int
    data: int
    bss: int
    warnings: tuple = ()

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        """Static RAM; the stack comes on top."""
        return self.data + self.bss


def _cross_tools(cc, size_tool):
    for tool in (cc, size_tool):
        if shutil.which(tool) is None:
            raise CBuildError(f"{tool} is not on the PATH (install gcc-arm-none-eabi)")


def _measure(size_tool, path, proc) -> Size:
    lines = _run([size_tool, path], f"measuring {Path(path).name}").stdout.strip().splitlines()
    text, data, bss = (int(v) for v in lines[-1].split()[:3])
    return Size(text, data, bss, tuple(l for l in proc.stderr.splitlines() if "warning:" in l))


def cross_size(srcs, cc: str = "arm-none-eabi-gcc", size_tool: str = "arm-none-eabi-size",
               flags=(*CORTEX_M4F, "-O2"), out_dir=None) -> dict[str, Size]:
    """Cross-compile each source to an object file (in out_dir, default a temporary
    folder) and measure it with `size`: {source name: Size}.  Warnings do not stop the
    build (unlike the host builds); they are in Size.warnings."""
    _cross_tools(cc, size_tool)
    srcs = [Path(s) for s in srcs]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(out_dir) if out_dir is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        result = {}
        inc = [*sorted({str(s.parent) for s in srcs}), str(RUNTIME_C)]
        for s in srcs:
            obj = folder / (s.stem + ".o")
            proc = _run([cc, *STRICT, *flags, *[f"-I{i}" for i in inc], "-c", s, "-o", obj],
                        f"cross-compiling {s.name}")
            result[s.name] = _measure(size_tool, obj, proc)
    return result


def cross_link(srcs, output, cc: str = "arm-none-eabi-gcc", size_tool: str = "arm-none-eabi-size",
               flags=(*CORTEX_M4F, "-O2"),
               ldflags=("-ffunction-sections", "-fdata-sections", "-Wl,--gc-sections", "--specs=nano.specs",
                        "--specs=nosys.specs")) -> Size:
    """Cross-compile and link a complete program (one source must define main) into an ELF
    image and measure it; unused functions are dropped (--gc-sections), newlib-nano with
    stub system calls."""
    _cross_tools(cc, size_tool)
    srcs = [Path(s) for s in srcs]
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    inc = [*sorted({str(s.parent) for s in srcs}), str(RUNTIME_C)]
    proc = _run([cc, *STRICT, *flags, *ldflags, *[f"-I{i}" for i in inc], *srcs, "-o", output, "-lm"],
                "cross-linking " + ", ".join(s.name for s in srcs))
    return _measure(size_tool, output, proc)


class CLibrary:
    """The generated C functions of a model in a shared library, called by name with
    numpy arrays: ``lib("slip_rhs", x=x, u=u, p=p) -> {"xdot": array}``.

    Inputs are taken by name (extra keywords are ignored); a two-stage ``<name>_eval``
    gets its constants c from ``<name>_prepare`` on the p given unless c is given.
    Outputs are float64 arrays (matrices reshaped, row-major as the C stores them).

    path: the shared library; model: the Model (or its name) whose manifest lists the
    functions and their signatures; precision: "double" or "float" (the ``_f`` functions)."""

    def __init__(self, path, model, precision: str = "double"):
        self.model = _model(model)
        self.precision = precision
        self.suffix = _suffix(precision)
        self.dtype = PRECISIONS[precision][1]
        self.path = Path(path)
        self.lib = ctypes.CDLL(str(self.path))
        self.signatures = self.model.manifest["c_functions"]
        self.prefix = self.model.manifest["c_prefix"]

    def c_name(self, name: str) -> str:
        """The C symbol of the generated function name at this library's precision."""
        return f"{self.prefix}_{name}{self.suffix}"

    def __call__(self, name: str, **inputs) -> dict[str, np.ndarray]:
        sig = self._signature(name)
        if "prepare" in sig and "c" not in inputs:
            inputs = {**inputs, "c": self._call(sig["prepare"], inputs, raw=True)["c"]}
        return self._call(name, inputs)

    def _signature(self, name):
        if name not in self.signatures:
            raise InputError(f"model {self.model.name!r} has no C function {name!r}; "
                             f"available: {', '.join(sorted(self.signatures))}")
        return self.signatures[name]

    def _call(self, name, inputs, raw=False):
        sig = self._signature(name)
        fn = getattr(self.lib, self.c_name(name))
        fn.restype = ctypes.c_int
        args, keep, outs = [], [], {}
        for arg, size in sig["inputs"]:
            if arg not in inputs:
                raise InputError(f"C function {name} needs input {arg!r}")
            a = np.ascontiguousarray(np.asarray(inputs[arg], dtype=self.dtype).ravel())
            if a.size != size:
                raise InputError(f"C function {name}: input {arg} has {a.size} entries, needs {size}")
            keep.append(a)
            args.append(a.ctypes.data_as(ctypes.c_void_p))
        for arg, rows, cols in sig["outputs"]:
            o = np.full(rows * cols, np.nan, dtype=self.dtype)
            outs[arg] = (o, rows, cols)
            args.append(o.ctypes.data_as(ctypes.c_void_p))
        status = fn(*args)
        if status != 0:
            raise CBuildError(f"{self.c_name(name)} returned {status}")
        if raw:
            return {k: o for k, (o, _, _) in outs.items()}
        return {k: (o.reshape(r, c) if c > 1 else o).astype(np.float64) for k, (o, r, c) in outs.items()}


def load(model="paper", precision: str = "double", build_dir=None, flags=("-O2",)) -> CLibrary:
    """Compile the dynamics of a model into a shared library (once: the library is kept
    in build_dir, default a wmrgen folder in the system's temporary directory, under a
    name that hashes the sources and flags) and load it."""
    m = _model(model)
    srcs = sources(m, precision)
    digest = hashlib.sha256(b"".join(s.read_bytes() for s in srcs) + repr(tuple(flags)).encode()).hexdigest()[:16]
    folder = Path(build_dir) if build_dir is not None else Path(tempfile.gettempdir()) / "wmrgen-cbuild"
    lib = folder / f"lib{m.manifest['c_prefix']}{_suffix(precision)}-{digest}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(folder)
        tmp = folder / temp_name(lib.name)
        try:
            compile_program(srcs, tmp, flags=flags, shared=True)
            tmp.replace(lib)  # atomic: concurrent builds do not see half-written libraries
        finally:
            tmp.unlink(missing_ok=True)
    return CLibrary(lib, m, precision)
