"""The runtime's C mode solve (wmrgen/csrc/wm_structured.c, compiled once for every model)
over a model's generated C kernel equals the closed forms in every mode, in double and in
float (one source, -DWM_REAL_FLOAT), built with the strict flags."""

from __future__ import annotations

import ctypes
import itertools
from pathlib import Path

import numpy as np
import pytest

from derive.contacts.kernels import C_CONSTANT_FIELDS, C_KERNEL_FIELDS
from wmrgen.cbuild import RUNTIME_C, CLibrary
from wmrgen.model import Model
from wmrgen.sim.spec import load_spec
from wmrgen.structured import kernel_sizes, mode_table, structured_table

from .c_support import STRICT, shared_library
from .conftest import C_HEAVY_MODELS, GENERATED

pytestmark = pytest.mark.compiler

CSRC = RUNTIME_C
# wm_kernel_out (the per-state kernel's outputs) and wm_kernel_constants (kernel_constants'),
# b_free and a_free in whichever of the two the model's derivation put them
KERNEL_FIELDS, CONSTANT_FIELDS = C_KERNEL_FIELDS, C_CONSTANT_FIELDS


class Sizes(ctypes.Structure):
    _fields_ = [(k, ctypes.c_int) for k in ("n_eq", "n_rows", "n_contacts", "nx", "n_force")] + \
        [("force_states", ctypes.POINTER(ctypes.c_int))]


class ModeRows(ctypes.Structure):
    _fields_ = [("n_held", ctypes.c_int), ("held", ctypes.POINTER(ctypes.c_int)),
                ("n_sliding", ctypes.c_int), ("sliding", ctypes.POINTER(ctypes.c_int)),
                ("n_castors", ctypes.c_int), ("castors", ctypes.POINTER(ctypes.c_int))]


def _kernel_struct(real, fields=KERNEL_FIELDS):
    class KernelOut(ctypes.Structure):
        _fields_ = [(k, ctypes.POINTER(real)) for k in fields]
    return KernelOut


class StructuredC:
    """The generated kernel and wm_mode_solve of one library, called from numpy."""

    def __init__(self, lib: Path, model: Model, precision: str):
        self.c = CLibrary(lib, model, precision)
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.dtype = np.float32 if precision == "float" else np.float64
        self.sizes = kernel_sizes(model)
        self.force_states = np.array(structured_table(model).force_states, np.intc)
        self.sz = Sizes(**self.sizes, force_states=self.force_states.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        self.fn = self.c.lib.wm_mode_solve
        self.fn.restype = ctypes.c_int
        self.work = np.zeros(self.c.lib.wm_solve_work_size(ctypes.byref(self.sz)), self.dtype)
        self.iwork = np.zeros(self.c.lib.wm_solve_iwork_size(ctypes.byref(self.sz)), np.intc)
        # one prepared mode (wm_mode_prepare's data, reused by wm_mode_eval at many states)
        self.data = np.zeros(self.c.lib.wm_mode_data_size(ctypes.byref(self.sz)), self.dtype)
        self.idata = np.zeros(self.c.lib.wm_mode_idata_size(ctypes.byref(self.sz)), np.intc)
        self.modes = []
        for held, sliding, castors in mode_table(model):
            arrays = [np.array(a if a else [0], np.intc) for a in (held, sliding, castors)]
            ip = ctypes.POINTER(ctypes.c_int)
            rows = ModeRows(len(held), arrays[0].ctypes.data_as(ip), len(sliding) // 4, arrays[1].ctypes.data_as(ip),
                            len(castors) // 4, arrays[2].ctypes.data_as(ip))
            self.modes.append((rows, arrays, len(held)))
        self.KernelOut = _kernel_struct(self.real)
        self.KernelConstants = _kernel_struct(self.real, CONSTANT_FIELDS)

    def _kernel(self, x, u, p):
        k = self.c._call("kernel", {"x": x, "u": u, "p": p}, raw=True)
        rp = ctypes.POINTER(self.real)
        return k, self.KernelOut(**{f: (k[f].ctypes.data_as(rp) if f in k else None) for f in KERNEL_FIELDS})

    def _constants(self, p):
        kc = self.c._call("kernel_constants", {"p": p}, raw=True)
        rp = ctypes.POINTER(self.real)
        return kc, self.KernelConstants(**{f: (kc[f].ctypes.data_as(rp) if f in kc else None)
                                           for f in CONSTANT_FIELDS})

    def prepare(self, mode: int, p) -> None:
        """wm_mode_prepare for the parameters p (the kernel's parameter-only outputs)."""
        karrays, kc = self._constants(p)  # (the arrays kept alive through the call)
        rp, ip = ctypes.POINTER(self.real), ctypes.POINTER(ctypes.c_int)
        status = self.c.lib.wm_mode_prepare(ctypes.byref(self.sz), ctypes.byref(kc), ctypes.byref(self.modes[mode][0]),
                                            self.data.ctypes.data_as(rp), self.idata.ctypes.data_as(ip),
                                            self.work.ctypes.data_as(rp), self.iwork.ctypes.data_as(ip))
        assert status == 0

    def __call__(self, mode: int, x, u, p, prepared: bool = False, xdot_only: bool = False) -> dict:
        """wm_mode_solve (prepare and eval in one call), or with prepared=True wm_mode_eval
        on the data of the last prepare; xdot_only: the other outputs NULL and xdot the kernel's
        own xdot_free, completed in place (as a core asks)."""
        k, ko = self._kernel(x, u, p)
        karrays, kc = self._constants(p)  # (the arrays kept alive through the call)
        rp, ip = ctypes.POINTER(self.real), ctypes.POINTER(ctypes.c_int)
        rows, _, nh = self.modes[mode]
        s = self.sizes
        out = {"xdot": np.zeros(s["nx"], self.dtype), "normal_load": np.zeros(s["n_contacts"], self.dtype),
               "contact_force": np.zeros(s["n_rows"], self.dtype), "constraint_force": np.zeros(max(nh, 1), self.dtype)}
        if xdot_only:
            out["xdot"] = k["xdot_free"]
        outs = [out[key].ctypes.data_as(rp) if key == "xdot" or not xdot_only else None for key in out]
        work = (self.work.ctypes.data_as(rp), self.iwork.ctypes.data_as(ip))
        if prepared:
            status = self.c.lib.wm_mode_eval(ctypes.byref(self.sz), ctypes.byref(ko), self.data.ctypes.data_as(rp),
                                             self.idata.ctypes.data_as(ip), *outs, *work)
        else:
            status = self.fn(ctypes.byref(self.sz), ctypes.byref(kc), ctypes.byref(ko), ctypes.byref(rows), *outs,
                             *work)
        assert status == 0
        out["constraint_force"] = out["constraint_force"][:nh]
        return {key: v.astype(np.float64) for key, v in out.items()}


def fixed_sizes(model: Model) -> tuple[str, ...]:
    """The model's sizes at compile time (as the model's core build passes them)."""
    ks = kernel_sizes(model)
    return tuple(f"-D{macro}={ks[key]}" for macro, key in (("WM_N_EQ", "n_eq"), ("WM_N_ROWS", "n_rows"),
                 ("WM_N_CONTACTS", "n_contacts"), ("WM_NX", "nx"), ("WM_N_FORCE", "n_force")))


# the solve with the sizes from wm_sizes, and with the model's sizes fixed at compile time
# (its other code path: local arrays, unrolled loops), in both precisions
@pytest.fixture(scope="module", params=[(m, prec, sizes) for m in C_HEAVY_MODELS for prec in ("double", "float")
                                        for sizes in ("runtime", "fixed")],
                ids=lambda v: f"{v[0]}-{v[1]}-{v[2]}")
def structured(request, tmp_path_factory):
    name, precision, sizes = request.param
    out = tmp_path_factory.mktemp(f"structured_{name}_{precision}_{sizes}")
    model = Model(GENERATED / name)
    flags = ("-O1", "-I", str(CSRC)) + (("-DWM_REAL_FLOAT",) if precision == "float" else ()) + \
        (fixed_sizes(model) if sizes == "fixed" else ())
    lib = shared_library(name, precision, out, extra_sources=[CSRC / "wm_structured.c"], flags=flags)
    return name, precision, model, StructuredC(lib, model, precision)


def test_c_mode_solve_equals_the_closed_forms(structured):
    name, precision, model, sc = structured
    spec = load_spec(model.manifest)
    rng = np.random.default_rng(7)
    p0 = model.parameters()
    tol = 1e-11 if precision == "double" else 2e-4
    for k, mode in enumerate(spec.names):
        rhs, outs = model.function(f"{mode}_rhs"), model.function(f"{mode}_outputs")
        p_prepared = None
        for point in range(30):
            x = rng.normal(size=len(model.state_labels))
            u = rng.normal(size=len(model.input_labels)) * 3.0
            p = p0 * rng.uniform(0.9, 1.1, size=len(p0))
            if precision == "float":  # the float build sees the inputs rounded to float
                x, u, p = (np.float32(v).astype(np.float64) for v in (x, u, p))
            # even points: prepare and eval in one call at their own p; odd points: eval only,
            # on the data prepared once at the first odd point's p
            prepared = point % 2 == 1
            if prepared:
                if p_prepared is None:
                    p_prepared = p
                    sc.prepare(k, p)
                p = p_prepared
            got = sc(k, x, u, p, prepared=prepared)
            alone = sc(k, x, u, p, prepared=prepared, xdot_only=True)["xdot"]
            assert np.array_equal(alone, got["xdot"]), (name, precision, mode)
            ref = outs(x=x, u=u, p=p)
            want = {"xdot": rhs(x, u, p), "normal_load": ref["normal_load"], "contact_force": ref["contact_force"]}
            if spec.mode(mode).held:
                want["constraint_force"] = ref["constraint_force"]
            for key, w in want.items():
                w = np.array(w).ravel()
                err = np.max(np.abs(got[key] - w)) / max(1.0, np.max(np.abs(w)))
                assert err < tol, (name, precision, mode, key, err)


def test_a_non_finite_state_is_refused(structured):
    """A NaN in the velocities reaches the kernel's outputs: the solve returns -1, in every mode."""
    name, precision, model, sc = structured
    rp, ip = ctypes.POINTER(sc.real), ctypes.POINTER(ctypes.c_int)
    x = np.ones(len(model.state_labels))
    x[list(sc.force_states)] = np.nan
    _, ko = sc._kernel(x, np.ones(len(model.input_labels)), model.parameters())
    karrays, kc = sc._constants(model.parameters())
    for rows, _, nh in sc.modes:
        out = np.zeros(len(model.state_labels), sc.dtype)
        status = sc.fn(ctypes.byref(sc.sz), ctypes.byref(kc), ctypes.byref(ko), ctypes.byref(rows),
                       out.ctypes.data_as(rp), None, None, None, sc.work.ctypes.data_as(rp),
                       sc.iwork.ctypes.data_as(ip))
        assert status == -1, (name, precision, nh)


def test_fixed_sizes_refuse_another_model(tmp_path):
    """Built with one model's sizes, the solve refuses (-1) the sizes of another."""
    paper, castor = Model(GENERATED / "paper"), Model(GENERATED / "castor")
    lib = shared_library("castor", "double", tmp_path, extra_sources=[CSRC / "wm_structured.c"],
                         flags=("-O1", "-I", str(CSRC), *fixed_sizes(paper)))
    sc = StructuredC(lib, castor, "double")
    rp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    karrays, kc = sc._constants(castor.parameters())
    status = sc.c.lib.wm_mode_prepare(ctypes.byref(sc.sz), ctypes.byref(kc), ctypes.byref(sc.modes[0][0]),
                                      sc.data.ctypes.data_as(rp), sc.idata.ctypes.data_as(ip),
                                      sc.work.ctypes.data_as(rp), sc.iwork.ctypes.data_as(ip))
    assert status == -1


def test_the_solve_builds_strictly_in_both_precisions(tmp_path):
    from .c_support import HOST_CC, run
    paper = fixed_sizes(Model(GENERATED / "paper"))
    for extra in ((), ("-DWM_REAL_FLOAT",), paper, ("-DWM_REAL_FLOAT", *paper)):
        run([HOST_CC, *STRICT, "-Wconversion", "-Wdouble-promotion", "-Wshadow", *extra, "-O2", "-c",
             str(CSRC / "wm_structured.c"), "-o", str(tmp_path / "ws.o")])


def test_the_solve_equals_a_dense_solve_of_the_whole_system(tmp_path):
    """wm_mode_solve on made-up kernel outputs (every balance equation coupled to the friction
    forces, unlike the shipped models, whose vertical balance is free of them) against numpy's
    solve of the whole (n_eq + held) system, with the sizes from wm_sizes and fixed at compile time."""
    ne, nr, nc, nx = 3, 5, 3, 6
    force_states = np.array([3, 5], np.intc)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(nr, nr))
    k = {"w": rng.normal(size=nr), "dir2": rng.normal(size=4), "dir1": rng.normal(size=2),
         "dir_castor": rng.normal(size=2), "b_free": rng.normal(size=ne), "a_free": rng.normal(size=nr),
         "xdot_free": rng.normal(size=nx), "delassus": a @ a.T + np.eye(nr), "R_eff": rng.normal(size=(ne, nr)),
         "X_A": rng.normal(size=(len(force_states), nr)), "W": rng.normal(size=(nc, ne)) + 2 * np.eye(nc, ne)}
    # (held rows, sliding wheels (contact, lon row, lat row, wheel), castors (contact, x row, y row, castor))
    modes = [((1,), ((0, 0, 2, 0),), ((2, 3, 4, 0),)), ((0, 1, 2), (), ((2, 3, 4, 0),)),
             ((2,), ((0, 0, -1, 0), (1, 1, -1, 1)), ((2, 3, 4, 0),))]
    sized = ("-DWM_N_EQ=3", "-DWM_N_ROWS=5", "-DWM_N_CONTACTS=3", "-DWM_NX=6", "-DWM_N_FORCE=2")
    from .c_support import HOST_CC, run
    for variant, extra in (("runtime", ()), ("fixed", sized)):
        lib = tmp_path / f"libws_{variant}.so"
        run([HOST_CC, *STRICT, "-O2", "-fPIC", "-shared", *extra, str(CSRC / "wm_structured.c"), "-o", str(lib)])
        c = ctypes.CDLL(str(lib))
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        sz = Sizes(ne, nr, nc, nx, len(force_states), force_states.ctypes.data_as(ip))
        arrays = {f: np.ascontiguousarray(k[f], np.float64).ravel() for f in k}
        work = np.zeros(c.wm_solve_work_size(ctypes.byref(sz)))
        iwork = np.zeros(c.wm_solve_iwork_size(ctypes.byref(sz)), np.intc)
        # b_free and a_free may each be a constant or per state: both ways round
        for (held, wheels, castors), constant in itertools.product(modes, ("b_free", "a_free")):
            ko = _kernel_struct(ctypes.c_double)(**{f: arrays[f].ctypes.data_as(dp) for f in KERNEL_FIELDS
                                                    if f != constant})
            kc = _kernel_struct(ctypes.c_double, CONSTANT_FIELDS)(
                **{f: arrays[f].ctypes.data_as(dp) for f in CONSTANT_FIELDS if f not in ("b_free", "a_free")
                   or f == constant})
            ints = [np.array([v for t in group for v in t] or [0], np.intc) for group in ((held,), wheels, castors)]
            rows = ModeRows(len(held), ints[0].ctypes.data_as(ip), len(wheels), ints[1].ctypes.data_as(ip),
                            len(castors), ints[2].ctypes.data_as(ip))
            out = [np.zeros(nx), np.zeros(nc), np.zeros(nr), np.zeros(len(held))]
            status = c.wm_mode_solve(ctypes.byref(sz), ctypes.byref(kc), ctypes.byref(ko), ctypes.byref(rows),
                                     *(o.ctypes.data_as(dp) for o in out), work.ctypes.data_as(dp),
                                     iwork.ctypes.data_as(ip))
            assert status == 0, (variant, held)
            # the reference: the whole system in (beta, lambda), dense
            D = np.zeros((nr, nc))
            for contact, lon, lat, i in wheels:
                if lat >= 0:
                    D[lon, contact], D[lat, contact] = -k["dir2"][2 * i], -k["dir2"][2 * i + 1]
                else:
                    D[lon, contact] = -k["dir1"][i]
            for contact, xr, yr, i in castors:
                D[xr, contact], D[yr, contact] = -k["dir_castor"][2 * i], -k["dir_castor"][2 * i + 1]
            H = list(held)
            P = np.eye(nr)[:, H]
            K, R, W = k["delassus"], k["R_eff"], k["W"]
            A = np.block([[np.eye(ne) - R @ D @ W, -R @ P], [K[H, :] @ D @ W, K[np.ix_(H, H)]]])
            z = np.linalg.solve(A, np.concatenate([k["b_free"], -k["a_free"][H]]))
            beta, lam = z[:ne], z[ne:]
            Lam = D @ W @ beta + P @ lam
            xdot = k["xdot_free"].copy()
            xdot[force_states] += k["X_A"] @ Lam
            for got, want in zip(out, (xdot, W @ beta, Lam, lam)):
                assert np.max(np.abs(got - want)) < 1e-12 * max(1.0, np.max(np.abs(want))), (variant, held)
