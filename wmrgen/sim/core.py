"""The compiled hybrid core of a model, called through ctypes.

generated/<model>/c/ holds the one C core (wmrgen_<model>_hybrid.c: the crossing watch,
event location, mode selection through the generated select, resets, and the
adaptive DOP853 run) and the dynamics (wmrgen_<model>.c).  They are compiled together,
once, into a shared library in a cache folder ($WMRGEN_CACHE, else
$XDG_CACHE_HOME/wmrgen, else ~/.cache/wmrgen), named by the SHA-256 of the sources and
flags; the library is written to a temporary file and renamed, so concurrent builds
never see half a library, and a lock file beside it makes concurrent first builds
compile it once.  The C must hash to what the manifest records (else a refusal, never
C of another derivation behind structs sized from this manifest); the core is loaded
once per process and each load() checks the files by their stat (wmrgen/filecache.py).
No glue code is written: the structs below mirror the generated header, sized from the
manifest.

    core = load(model)                          # builds on first use (needs gcc or cc)
    out = core.run(p, h, law, x0, t_end, opts)  # one run with its samples
    sums = core.run_batch(P, X0, laws, t_end, opts, threads=2)   # summaries only, in C
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import filecache
from ..base.cache import cache_dir_str
from ..base.errors import CBuildError, GeneratedMismatch, InputError, SimulationError
from ..cbuild import RUNTIME_SOURCES, compile_program, host_compiler, remove_stale_temporaries, temp_name
from ..model import Model
from .loop import no_mode_message
from .spec import HybridSpec, load_spec

# -O3 -fno-math-errno (sqrt and friends inline; the core checks finiteness itself): 0.81x the
# time of -O2 on an AMD EPYC (benchmarks/bench_native.py, best of 7).  No -march=native: it
# gained 4 %, inside that run's noise (0.96x of -O3 alone), and would make the library (and
# the cache key) depend on the CPU.  ISO C (-std=c99) keeps floating-point contraction off,
# so every flag set measured gives the same bits.
FLAGS = ("-O3", "-fno-math-errno")
SWITCH_LOG = 16
MAX_RECORD = 4_000_000  # samples: a run whose record fills up is run again with more room, up to this
KEEP_SAMPLES = 20_000  # a thread keeps the sample buffers of runs up to this many samples (about 3 MB) for the next run

d_p = ctypes.POINTER(ctypes.c_double)
i_p = ctypes.POINTER(ctypes.c_int)




class Structs:
    """ctypes mirrors of the generated structs for one model's sizes."""

    def __init__(self, nx: int, nu: int, np_: int, nh: int, nm: int, nw: int, maxc: int, real, state_size: int):
        """state_size: sizeof the C state (its <prefix>_state_size): the part after work_max, the
        prepared mode solve, is private to the core and only sized here."""
        D, I, L, R = ctypes.c_double, ctypes.c_int, ctypes.c_long, real

        class Config(ctypes.Structure):
            _fields_ = [("p", R * np_), ("h", R * nh), ("gamma", R), ("event_tol", R), ("max_substeps", I),
                        ("max_switches_per_step", I), ("max_switches", L)]

        class Switch(ctypes.Structure):
            _fields_ = [("t", R), ("from_", I), ("to", I), ("crossing", I)]

        public = [("t", R), ("t_lo", R), ("x", R * nx), ("mode", I), ("armed", ctypes.c_ubyte * maxc),
                  ("steps", L), ("switches", L), ("rhs_evaluations", L), ("substeps", L),
                  ("step_switches", I), ("switch_log", Switch * SWITCH_LOG), ("last_crossing", I), ("work_max", I)]

        class Public(ctypes.Structure):
            _fields_ = public
        private = state_size - ctypes.sizeof(Public)
        if private < 0:
            raise GeneratedMismatch(f"the compiled core's state ({state_size} bytes) is smaller than its public "
                                    f"part ({ctypes.sizeof(Public)}); run `wmrgen derive`")

        class State(ctypes.Structure):
            _fields_ = public + [("private", ctypes.c_ubyte * private)]

        class Law(ctypes.Structure):
            _fields_ = [("n_knots", I * nu), ("knot_t", d_p * nu), ("knot_v", d_p * nu), ("amp", D * nu),
                        ("omega", D * nu), ("phase", D * nu)]

        class RunOptions(ctypes.Structure):
            _fields_ = [("rtol", D), ("atol", D), ("dt_output", D), ("max_steps", L)]

        class Record(ctypes.Structure):
            _fields_ = [("capacity", L), ("n", L), ("t", d_p), ("x", d_p), ("work", d_p), ("mode", i_p),
                        ("sw_capacity", L), ("n_switches", L), ("sw_t", d_p), ("sw_energy", d_p),
                        ("sw_from", i_p), ("sw_to", i_p), ("sw_crossing", i_p)]

        class Summary(ctypes.Structure):
            _fields_ = [("status", I), ("mode", I), ("t_end", D), ("x", D * nx), ("time_in_mode", D * nm),
                        ("n_switches", L), ("first_slip", D), ("switch_t", D * 16), ("switch_to", I * 16),
                        ("peak_use", D * nw), ("peak_use_t", D * nw),
                        ("work_torque", D), ("work_friction", D), ("ke_start", D), ("ke_end", D), ("reset_energy", D),
                        ("pe_start", D), ("pe_end", D), ("steps", L), ("rejected", L), ("rhs_evaluations", L),
                        ("h_fail", D), ("fail_index", I)]

        self.Config, self.Switch, self.State, self.Law = Config, Switch, State, Law
        self.RunOptions, self.Record, self.Summary = RunOptions, Record, Summary


def _state_size(lib, prefix: str, suffix: str) -> int:
    """sizeof the core's state struct, as the library was compiled."""
    fn = getattr(lib, f"{prefix}_state_size{suffix}")
    fn.argtypes, fn.restype = [], ctypes.c_int
    return int(fn())


@dataclass
class Run:
    """The samples and switches of one run of the core."""

    status: int
    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray
    work: np.ndarray
    switches: list  # (t, from, to, crossing, energy_jump)
    summary: object
    state: object


def _law_struct(S: Structs, profile, keep: list):
    """The C law of a profile; the knot arrays it points to are appended to keep (they must
    live as long as the law is used)."""
    law = S.Law()
    knot_t, knot_v = law.knot_t, law.knot_v
    for i, w in enumerate(profile):
        kt = (ctypes.c_double * len(w.times))(*w.times)
        kv = (ctypes.c_double * len(w.values))(*w.values)
        keep += [kt, kv]
        knot_t[i] = ctypes.cast(kt, d_p)
        knot_v[i] = ctypes.cast(kv, d_p)
    law.n_knots[:] = [len(w.times) for w in profile]
    law.amp[:] = [w.amplitude for w in profile]
    law.omega[:] = [w.omega for w in profile]
    law.phase[:] = [w.phase for w in profile]
    return law


class Core:
    """The compiled core of one model."""

    def __init__(self, path: Path, model: Model):
        self.path, self.model = Path(path), model
        self.spec: HybridSpec = load_spec(model.manifest, str(model.folder / "manifest.json"))
        man = model.manifest
        self.prefix = man["c_prefix"]
        self.nx, self.nu, self.np = len(man["state"]), len(man["input"]), len(model.parameter_names)
        self.nm, self.nw = len(self.spec.modes), len(self.spec.wheels)
        self.nh = len(self.spec.threshold_names)
        self.maxc = max(len(m.crossings) for m in self.spec.modes)
        lib = self.lib = ctypes.CDLL(str(self.path))
        self.S = Structs(self.nx, self.nu, self.np, self.nh, self.nm, self.nw, self.maxc, ctypes.c_double,
                         _state_size(lib, man["c_prefix"], ""))
        S, P = self.S, self.prefix
        self._init = getattr(lib, f"{P}_init")
        self._init.argtypes = [ctypes.POINTER(S.Config), ctypes.POINTER(S.State), d_p, d_p]
        self._run = getattr(lib, f"{P}_run")
        self._run.argtypes = [ctypes.POINTER(S.Config), ctypes.POINTER(S.State), ctypes.POINTER(S.Law),
                              ctypes.c_double, ctypes.POINTER(S.RunOptions), ctypes.POINTER(S.Record),
                              ctypes.POINTER(S.Summary)]
        self._batch = getattr(lib, f"{P}_run_batch")
        self._batch.argtypes = [ctypes.c_int, ctypes.POINTER(S.Config), d_p, ctypes.POINTER(S.Law), ctypes.c_double,
                                ctypes.POINTER(S.RunOptions), ctypes.POINTER(S.Summary)]
        self._fields = getattr(lib, f"{P}_record_fields")
        self._fields.argtypes = [ctypes.c_long, i_p, d_p, d_p, d_p, d_p]
        self._default = getattr(lib, f"{P}_config_default")
        self._default.argtypes = [ctypes.POINTER(S.Config)]
        for f in (self._init, self._run, self._batch):
            f.restype = ctypes.c_int
        self._fields.restype = None
        self._default.restype = None
        self.nf = int(sum(n for n in self._record_sizes()))
        self._buffers = threading.local()  # each thread's sample buffers (_record)

    def _record_sizes(self):
        sig = self.model.manifest["c_functions"][f"{self.spec.modes[0].name}_outputs"]["outputs"]
        sizes = {n: r * c for n, r, c in sig}
        return [sizes[f] for f in self.spec.record_fields]

    def config(self, p, h, gamma: float, event_tol: float, max_switches: int):
        cfg = self.S.Config()
        self._default(ctypes.byref(cfg))
        cfg.p[:] = [float(v) for v in p]
        cfg.h[:] = [float(v) for v in h]
        cfg.gamma, cfg.event_tol, cfg.max_switches = float(gamma), float(event_tol), int(max_switches)
        return cfg

    def run(self, p, h, profile, x0, t_end: float, rtol: float, atol: float, dt_output: float, event_tol: float,
            gamma: float, max_switches: int, max_steps: int, forced=None, hybrid=None, capacity=None) -> Run:
        """One run.  forced: (mode index, state) to start from instead of the core's own
        selection (hybrid: the CasADi crossing functions, to arm that mode's crossings);
        capacity: the record's first size in samples (default: the grid and two per switch;
        a run that fills it is run again with four times the room)."""
        S = self.S
        cfg = self.config(p, h, gamma, event_tol, max_switches)
        st = S.State()
        keep: list = []
        law = _law_struct(S, profile, keep)
        x0 = np.ascontiguousarray(x0, dtype=float)
        u0 = np.array([w(0.0) for w in profile], dtype=float)
        rc = self._init(ctypes.byref(cfg), ctypes.byref(st), x0.ctypes.data_as(d_p), u0.ctypes.data_as(d_p))
        if forced is not None:
            m, xf = forced
            st.mode = int(m)
            st.x[:] = [float(v) for v in xf]
            c, _ = hybrid.crossings(self.spec.modes[m].name, np.asarray(xf, float), u0, p, h)
            for k in range(self.maxc):
                st.armed[k] = 1 if k < len(c) and c[k] > 0 else 0
            rc = 0
        if rc == self.spec.status("TIPPED"):  # it tips at the start (init's select): the initial sample
            return Run(rc, np.zeros(1), np.array([list(st.x)]), np.array([st.mode], dtype=np.intc), np.zeros((1, 2)),
                       [], None, st)
        if rc == self.spec.status("NO_MODE"):
            raise SimulationError(no_mode_message(0.0, None))
        if rc != self.spec.status("OK"):
            raise InputError("the initial state, torques or parameters are not finite")
        n_grid = int(np.ceil(t_end / dt_output - 1e-9)) + 1
        cap = n_grid + 2 * (max_switches if max_switches > 0 else 1000) + 8 if capacity is None else int(capacity)
        swcap = max_switches if max_switches > 0 else 1000
        opts = S.RunOptions(float(rtol), float(atol), float(dt_output), int(max_steps))
        start = S.State()
        ctypes.pointer(start)[0] = st  # (a copy: a run with too small a record starts again from it)
        while True:
            t, x, work, mode, sw_t, sw_e, sw_f, sw_to, sw_c, rec = self._record(cap, swcap)
            summ = S.Summary()
            rc = self._run(ctypes.byref(cfg), ctypes.byref(st), ctypes.byref(law), float(t_end), ctypes.byref(opts),
                           ctypes.byref(rec), ctypes.byref(summ))
            if rec.n < rec.capacity or cap >= MAX_RECORD:
                break
            # the record filled up (whatever the run's status, e.g. a tip after it filled):
            # events that keep the mode (a crossing select answers with the same mode) record a
            # sample each and are not bounded by max_switches; the same run with more room
            cap = min(4 * max(cap, rec.capacity), MAX_RECORD)
            ctypes.pointer(st)[0] = start
        n, ns = rec.n, rec.n_switches
        switches = [(float(sw_t[k]), int(sw_f[k]), int(sw_to[k]), int(sw_c[k]), float(sw_e[k])) for k in range(ns)]
        return Run(rc, t[:n].copy(), x[:n].copy(), mode[:n].copy(), work[:n].copy(), switches, summ, st)

    def _record(self, cap: int, swcap: int):
        """The sample and switch buffers of a run and the Record pointing to them, with room
        for cap samples and swcap switches: kept per thread and reused while big enough (the
        run copies out what it recorded)."""
        local = self._buffers
        buf = getattr(local, "buf", None)
        if buf is None or len(buf[0]) < cap or len(buf[4]) < swcap:
            keep = cap <= KEEP_SAMPLES and swcap <= KEEP_SAMPLES  # (a long run's buffers are not kept)
            cap_a = max(cap, len(buf[0]) if buf is not None and keep else 0)
            sw_a = max(swcap, len(buf[4]) if buf is not None and keep else 0)
            t, x, work = np.empty(cap_a), np.empty((cap_a, self.nx)), np.empty((cap_a, 2))
            mode = np.empty(cap_a, dtype=np.intc)
            sw_t, sw_e = np.empty(sw_a), np.empty(sw_a)
            sw_f, sw_to, sw_c = (np.empty(sw_a, dtype=np.intc) for _ in range(3))
            rec = self.S.Record(cap_a, 0, t.ctypes.data_as(d_p), x.ctypes.data_as(d_p), work.ctypes.data_as(d_p),
                                mode.ctypes.data_as(i_p), sw_a, 0, sw_t.ctypes.data_as(d_p), sw_e.ctypes.data_as(d_p),
                                sw_f.ctypes.data_as(i_p), sw_to.ctypes.data_as(i_p), sw_c.ctypes.data_as(i_p))
            buf = (t, x, work, mode, sw_t, sw_e, sw_f, sw_to, sw_c, rec)
            if keep:
                local.buf = buf
        rec = buf[-1]
        rec.capacity, rec.sw_capacity, rec.n, rec.n_switches = cap, swcap, 0, 0
        return buf

    def fields(self, modes: np.ndarray, x: np.ndarray, u: np.ndarray, p) -> np.ndarray:
        """The recorded fields of samples: rows [u, slip_velocity, normal_load, traction,
        contact_force, friction, power, kinetic energy]."""
        n = len(modes)
        modes = np.ascontiguousarray(modes, dtype=np.intc)
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        rows = np.empty((n, self.nu + self.nf + 1))
        self._fields(n, modes.ctypes.data_as(i_p), x.ctypes.data_as(d_p), u.ctypes.data_as(d_p),
                     p.ctypes.data_as(d_p), rows.ctypes.data_as(d_p))
        return rows

    def run_batch(self, P: np.ndarray, X0: np.ndarray, profiles: list, t_end: float, h, rtol: float, atol: float,
                  dt_output: float, event_tol: float, gamma: float, max_switches: int, max_steps: int,
                  threads: int = 1):
        """Summaries of len(P) runs, computed in C; threads split the runs (ctypes releases
        the GIL during the call, so the threads run in parallel)."""
        S = self.S
        n = len(P)
        if len(X0) != n or len(profiles) != n:
            raise InputError(f"batch: {n} parameter rows but {len(X0)} initial states and {len(profiles)} laws")
        cfgs = (S.Config * n)()
        for k in range(n):
            cfgs[k] = self.config(P[k], h, gamma, event_tol, max_switches)
        keep: list = []
        laws = (S.Law * n)()
        for k in range(n):
            laws[k] = _law_struct(S, profiles[k], keep)
        X0 = np.ascontiguousarray(X0, dtype=float)
        sums = (S.Summary * n)()
        opts = S.RunOptions(float(rtol), float(atol), float(dt_output), int(max_steps))
        threads = max(1, min(int(threads), n))
        bounds = np.linspace(0, n, threads + 1).astype(int)
        size_c, size_l, size_s = ctypes.sizeof(S.Config), ctypes.sizeof(S.Law), ctypes.sizeof(S.Summary)

        def work(a: int, b: int) -> None:
            if b <= a:
                return
            self._batch(b - a, ctypes.cast(ctypes.addressof(cfgs) + a * size_c, ctypes.POINTER(S.Config)),
                        ctypes.cast(X0.ctypes.data + a * self.nx * 8, d_p),
                        ctypes.cast(ctypes.addressof(laws) + a * size_l, ctypes.POINTER(S.Law)), float(t_end),
                        ctypes.byref(opts), ctypes.cast(ctypes.addressof(sums) + a * size_s,
                                                        ctypes.POINTER(S.Summary)))
        if threads == 1:
            work(0, n)
        else:
            ts = [threading.Thread(target=work, args=(int(bounds[k]), int(bounds[k + 1]))) for k in range(threads)]
            for th in ts:
                th.start()
            for th in ts:
                th.join()
        return sums


class Stepper:
    """The fixed-step stepper of the core (the embedded API: _init, then _step with the
    torques held over each step), in double or float, called through ctypes."""

    def __init__(self, path: Path, model: Model, precision: str = "double"):
        self.model, self.precision = model, precision
        self.spec: HybridSpec = load_spec(model.manifest, str(model.folder / "manifest.json"))
        man = model.manifest
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.dtype = np.float32 if precision == "float" else np.float64
        self.nx, self.nu, self.np = len(man["state"]), len(man["input"]), len(model.parameter_names)
        maxc = max(len(m.crossings) for m in self.spec.modes)
        lib = self.lib = ctypes.CDLL(str(path))
        sfx = "_f" if precision == "float" else ""
        self.S = Structs(self.nx, self.nu, self.np, len(self.spec.threshold_names), len(self.spec.modes),
                         len(self.spec.wheels), maxc, self.real, _state_size(lib, man["c_prefix"], sfx))
        P, S, r_p = man["c_prefix"], self.S, ctypes.POINTER(self.real)
        self._default = getattr(lib, f"{P}_config_default{sfx}")
        self._default.argtypes, self._default.restype = [ctypes.POINTER(S.Config)], None
        self._init = getattr(lib, f"{P}_init{sfx}")
        self._init.argtypes, self._init.restype = [ctypes.POINTER(S.Config), ctypes.POINTER(S.State), r_p, r_p], \
            ctypes.c_int
        self._step = getattr(lib, f"{P}_step{sfx}")
        self._step.argtypes, self._step.restype = [ctypes.POINTER(S.Config), ctypes.POINTER(S.State), r_p,
                                                   self.real], ctypes.c_int
        self._r_p = r_p

    def config(self, p, h=None, **fields):
        cfg = self.S.Config()
        self._default(ctypes.byref(cfg))
        cfg.p[:] = [float(v) for v in p]
        if h is not None:
            cfg.h[:] = [float(v) for v in h]
        for k, v in fields.items():
            setattr(cfg, k, v)
        return cfg

    def init(self, cfg, x0, u0):
        st = self.S.State()
        x0 = np.ascontiguousarray(x0, dtype=self.dtype)
        u0 = np.ascontiguousarray(u0, dtype=self.dtype)
        rc = self._init(ctypes.byref(cfg), ctypes.byref(st), x0.ctypes.data_as(self._r_p), u0.ctypes.data_as(self._r_p))
        return rc, st

    def step(self, cfg, st, u, h: float) -> int:
        u = np.ascontiguousarray(u, dtype=self.dtype)
        return int(self._step(ctypes.byref(cfg), ctypes.byref(st), u.ctypes.data_as(self._r_p), float(h)))


def sources(model: Model, precision: str = "double") -> list[Path]:
    return [model.folder / rel for rel in _source_names(model, precision)]


def _source_names(model: Model, precision: str) -> list[str]:
    """The core's C sources inside the model's folder, as the manifest lists them."""
    prefix = model.manifest["c_prefix"]
    sfx = "_f" if precision == "float" else ""
    return [f"c/{prefix}_hybrid{sfx}.c", f"c/{prefix}{sfx}.c"]


def build(model: Model, flags=None, precision: str = "double", progress: bool | None = None) -> Path:
    """Compile the model's core and dynamics into the cache (once); its path.

    The C sources and headers must hash to what the model's manifest records (else
    GeneratedMismatch naming the file: C from another derivation than the manifest that
    sizes the structs would crash the process), and the bytes compiled are the bytes
    checked.  Concurrent first builds of the same library, in threads or processes,
    compile it once: a lock file beside the library in the cache folder, then a look
    whether the library appeared meanwhile.  A compile says so on stderr (a line before,
    one after; a wait for another process's compile too) when progress is true, or
    (progress None) when stderr is a terminal."""
    if flags is None:
        _compiler()  # a clear CBuildError without a compiler
        flags = FLAGS
    lib_path, names, digests = _library(model, tuple(flags), precision)
    lib = Path(lib_path)
    if lib.exists():
        return lib
    _compiler()  # a clear CBuildError without a compiler
    folder = lib.parent
    folder.mkdir(parents=True, exist_ok=True)
    show = progress if progress is not None else _stderr_is_tty()
    with _build_lock(lib, model.name, show):
        if lib.exists():  # another process built it while this one waited
            return lib
        remove_stale_temporaries(folder)  # what builds killed mid-way left behind
        started = time.perf_counter()
        if show:
            print(f"wmrgen: compiling the C core of model {model.name} (once per machine, kept in {folder}) ...",
                  file=sys.stderr, flush=True)
        # the build writes into a folder of its own (named with this host and pid, so that a later
        # build removes it if this one is killed): the checked bytes of the sources, then the
        # library, which is renamed into place (concurrent readers never see half a library)
        tmp = folder / temp_name(lib.name)
        files = [model.folder / n for n in names]
        srcs = files[:2]
        try:
            tmp.mkdir()
            for s, data in zip(files, _verified_bytes(model, files, digests)):
                (tmp / s.name).write_bytes(data)
            # the runtime's bytes hashed into the library's name, beside the model's (found first)
            for s, data in zip(RUNTIME_SOURCES, _runtime_bytes(_LIB_RUNTIME[lib_path])):
                (tmp / s.name).write_bytes(data)
            out = tmp / lib.name
            compile_program([tmp / s.name for s in srcs], out, flags=flags, shared=True)
            os.replace(out, lib)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if show:
            print(f"wmrgen: compiled the C core of model {model.name} in {time.perf_counter() - started:.1f} s",
                  file=sys.stderr, flush=True)
    return lib


def _library(model: Model, flags: tuple, precision: str) -> tuple[str, list[str], tuple]:
    """The cache path of the model's core library for these flags (it may not exist yet),
    its sources and headers (inside the model's folder) and their checked SHA-256s."""
    names = _source_names(model, precision)
    names += [n[:-2] + ".h" for n in names]
    if precision == "float":  # the float build's dynamics (_f.c) include the one source for both precisions
        prefix = model.manifest["c_prefix"]
        names += [f"c/{prefix}.c", f"c/{prefix}.h"]
    digests = tuple(model.check_file(n, missing=CBuildError) for n in names)  # by their stat while unchanged
    runtime = _runtime_stat()
    key = (digests, runtime, flags)
    name_hash = _LIB_HASHES.get(key)
    if name_hash is None:  # the library's name hashes the sources' bytes (the runtime's too) and the flags
        h = hashlib.sha256()
        for data in _verified_bytes(model, [model.folder / n for n in names], digests):
            h.update(data)
        for data in _runtime_bytes(runtime):
            h.update(data)
        h.update(repr(flags).encode())
        name_hash = _LIB_HASHES[key] = h.hexdigest()[:20]
    sfx = "_f" if precision == "float" else ""
    path = os.path.join(cache_dir_str(), f"libwmcore_{model.manifest['c_prefix']}{sfx}-{name_hash}.so")
    _LIB_RUNTIME[path] = runtime
    return path, names, digests


_LIB_HASHES: dict = {}  # (sources' sha256s, the runtime's stat, flags) -> the hash in the library's name
_RUNTIME_BYTES: dict = {}  # the runtime's stat -> its files' bytes (what is hashed is what is compiled)
_LIB_RUNTIME: dict = {}  # a library's path -> the runtime's stat its name was hashed under


def _runtime_stat() -> tuple:
    return tuple((s.stat().st_mtime_ns, s.stat().st_size) for s in RUNTIME_SOURCES)


def _runtime_bytes(stat: tuple) -> list[bytes]:
    """The bytes of the runtime's C (wmrgen/csrc) as read under its stat, read once."""
    if stat not in _RUNTIME_BYTES:
        _RUNTIME_BYTES[stat] = [s.read_bytes() for s in RUNTIME_SOURCES]
    return _RUNTIME_BYTES[stat]
_COMPILERS: dict = {}  # $PATH -> a host compiler was found


def _compiler() -> None:
    """host_compiler()'s check (a CBuildError without a compiler), once per $PATH."""
    key = os.environ.get("PATH", "")
    if key not in _COMPILERS:
        host_compiler()
        _COMPILERS[key] = True


def _verified_bytes(model: Model, files: list[Path], digests: tuple) -> list[bytes]:
    """The bytes of files, read now, each hashing to its checked digest."""
    out = []
    for s, want in zip(files, digests):
        try:
            got, data = filecache.read(s)
        except OSError:
            raise CBuildError(f"{s} is missing; run `wmrgen derive`") from None
        if got != want:
            raise GeneratedMismatch(f"{s} changed while the core of model {model.name} was built (sha256 "
                                    f"{got[:12]} != {want[:12]}); is `wmrgen derive` writing it? Run again")
        out.append(data)
    return out


@contextlib.contextmanager
def _build_lock(lib: Path, model_name: str, show: bool):
    """An exclusive lock for building lib: the lock file <lib>.lock beside it (so processes
    with different temporary folders, or on other hosts sharing the cache, exclude each
    other).  Without fcntl (not POSIX) there is no lock: builds then may compile twice, never
    half (each renames its own library into place)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = lib.with_name(lib.name + ".lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if show:
                print(f"wmrgen: waiting for another process compiling the C core of model {model_name} "
                      f"(lock {path}) ...", file=sys.stderr, flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _stderr_is_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


_LOADED: dict = {}  # (library, manifest sha256[, precision]) -> Core or Stepper
_LOCK = threading.Lock()


def load(model: Model, progress: bool | None = None) -> Core:
    """The compiled core of a model (built on first use, loaded once per process).  Each call
    checks the model's C against its manifest, by the files' stat while they are unchanged:
    a changed file is hashed again (and refused, or built anew)."""
    with _LOCK:
        lib, _, _ = _library(model, FLAGS, "double")  # checks the C against the manifest
        key = (lib, model.manifest_sha256)
        if key not in _LOADED:  # (a library loaded once stays loaded: no need to look for its file again)
            path = build(model, progress=progress)
            _LOADED[key] = Core(path, model)
        return _LOADED[key]


def load_stepper(model: Model, precision: str = "double") -> Stepper:
    """The fixed-step stepper of a model in double or float (built on first use, loaded once
    per process; checked as load's core)."""
    with _LOCK:
        lib, _, _ = _library(model, FLAGS, precision)  # checks the C against the manifest
        key = (lib, model.manifest_sha256, precision)
        if key not in _LOADED:
            path = build(model, precision=precision)
            _LOADED[key] = Stepper(path, model, precision)
        return _LOADED[key]


_AVAILABLE: dict = {}


def available() -> bool:
    """Whether a host C compiler exists (the compiled route's one requirement); looked up
    once per process and value of $CC."""
    key = os.environ.get("CC", "")
    if key not in _AVAILABLE:
        try:
            host_compiler()
            _AVAILABLE[key] = True
        except CBuildError:
            _AVAILABLE[key] = False
    return _AVAILABLE[key]
