"""The runtime (wmrgen/): works without SymPy, equals the SymPy derivation,
linearizes correctly, refuses tampered generated files and bad input."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import GeneratedMismatch, InputError, WmrgenError

from .conftest import GENERATED, MODELS, ROOT, derivation

MODEL_NAMES = ["paper", "unequal_wheels"]
MODES = ["slip", "noslip", "slip_r", "slip_l"]
N_SYMPY_POINTS = 200


def random_parameters(model: wmrgen.Model, rng, spread=0.3) -> np.ndarray:
    """Defaults perturbed by +-spread (relative), mu in [0.05, 1]; valid for the runtime."""
    base = model.parameters()
    while True:
        p = base * (1 + spread * rng.uniform(-1, 1, size=base.size))
        for k, name in enumerate(model.parameter_names):
            if name.startswith("mu"):
                p[k] = rng.uniform(0.05, 1.0)
        d = dict(zip(model.parameter_names, p))
        mu = max(v for k, v in d.items() if k.startswith("mu"))
        if mu * d["h"] / d["b"] < 0.9:  # margin to the load-transfer limit (FD steps stay valid)
            return model.check_parameters(p)


def random_point(model: wmrgen.Model, rng):
    return rng.normal(size=13) * 2.0, rng.normal(size=2) * 4.0, random_parameters(model, rng)


@pytest.fixture(scope="module", params=MODEL_NAMES)
def model(request):
    return wmrgen.Model(request.param)


# --- no SymPy ---------------------------------------------------------------------

BLOCKED_IMPORT = textwrap.dedent("""
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            top = name.split(".")[0]
            if top in ("sympy", "derive", "mpmath"):
                raise ImportError(f"{name} is blocked in this test")
            return None

    sys.meta_path.insert(0, Block())
    try:
        import sympy  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the import blocker does not work")

    import numpy as np
    import wmrgen
    import wmrgen.ocp

    rng = np.random.default_rng(1)
    for name in wmrgen.available_models():
        m = wmrgen.Model(name)
        p = m.parameters()
        nx, nu = len(m.state_labels), len(m.input_labels)
        for mode in m.modes:
            for x in (rng.normal(size=nx), np.zeros(nx)):
                u = rng.normal(size=nu)
                xdot = m.rhs(mode, x, u, p)
                out = m.outputs(mode, x, u, p)
                A, B, P = m.linearize(mode, x, u, p)
                assert xdot.shape == (nx,) and np.all(np.isfinite(xdot)), (name, mode)
                assert A.shape == (nx, nx) and B.shape == (nx, nu) and P.shape == (nx, len(p)), (name, mode)
                assert all(np.all(np.isfinite(v)) for v in (A, B, P, *out.values())), (name, mode)
        m.energy(np.ones(nx)); m.kinematics(np.ones(nx)); m.slip_velocities(np.ones((3, nx)))
        magic = any(isinstance(w["friction"], dict) and w["friction"].get("law") == "magic"
                    for w in m.manifest["model"]["structure"]["wheels"])
        om = wmrgen.ocp.export_model(m, mode="slip", traction="coulomb" if magic else "smooth")
        assert om.f_expl_expr.shape == (nx, 1)
    bad = sorted(k for k in sys.modules if k.split(".")[0] in ("sympy", "derive", "mpmath"))
    assert not bad, bad
    print("ok", len(wmrgen.available_models()))
""")


def test_runtime_works_without_sympy():
    proc = subprocess.run([sys.executable, "-c", BLOCKED_IMPORT], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.split() == ["ok", str(len(wmrgen.available_models()))], proc.stdout


# --- CasADi functions equal the SymPy programs ---------------------------------------

def _relative_errors(errors, sizes):
    """max |CasADi - SymPy| / max(|SymPy|, median over the sample of |SymPy|), per output."""
    worst = {}
    for key in errors:
        e, s = np.array(errors[key]), np.array(sizes[key])
        worst[key] = float(np.max(e / np.maximum(np.maximum(s, np.median(s)), 1e-300)))
    return worst


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_casadi_equals_sympy_programs(name):
    from derive.program import lambdify_program

    d = derivation(name)
    m = wmrgen.Model(name)
    assert [str(s) for s in d.programs["slip"].inputs["p"]] == list(m.parameter_names)
    assert [str(s) for s in d.programs["slip"].inputs["x"]][:8] == list(m.state_labels)[:8]  # q; then v
    assert len(d.programs["slip"].inputs["x"]) == len(m.state_labels)
    rng = np.random.default_rng(7)
    errors, sizes = {}, {}
    for mode in MODES:
        prog = d.programs[mode]
        names = list(prog.outputs)
        reference = lambdify_program(prog, names)
        casadi_outputs = set(m.outputs(mode, np.ones(13), [1.0, 1.0]))
        assert casadi_outputs == set(names) - {"xdot"}, mode
        for _ in range(N_SYMPY_POINTS):
            x, u, p = random_point(m, rng)
            ref = dict(zip(names, reference(*x, *u, *p)))
            got = dict(m.outputs(mode, x, u, p), xdot=m.rhs(mode, x, u, p))
            for out in names:
                r, g = np.asarray(ref[out], dtype=float), got[out]
                assert g.shape == r.shape, (mode, out, g.shape, r.shape)
                assert np.all(np.isfinite(r))
                errors.setdefault((mode, out), []).append(np.abs(g - r).max())
                sizes.setdefault((mode, out), []).append(np.abs(r).max())
    worst = _relative_errors(errors, sizes)
    print(f"{name}: max relative CasADi-SymPy error {max(worst.values()):.2e} "
          f"({max(worst, key=worst.get)}) over {N_SYMPY_POINTS} points per mode")
    assert all(len(v) == N_SYMPY_POINTS for v in errors.values())
    bad = {k: v for k, v in worst.items() if not v <= 1e-10}
    assert not bad, f"CasADi differs from the SymPy program: {bad}"


# --- Jacobians against finite differences ------------------------------------------------

def smooth_here(model, mode, x, p, margin=0.3):
    """The mode's traction law is smooth at x: its sliding contacts slide at > margin m/s."""
    w = model.slip_velocities(x, p)  # delta_r_dot, delta_l_dot, zeta_dot
    speeds = {"slip": [np.hypot(w[0], w[2]), np.hypot(w[1], w[2])], "noslip": [],
              "slip_r": [abs(w[0])], "slip_l": [abs(w[1])]}[mode]
    return all(s > margin for s in speeds)


def central_difference(f, z, rel=6e-6):
    cols = []
    for j in range(z.size):
        h = rel * max(abs(z[j]), 0.1)
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        cols.append((f(zp) - f(zm)) / (zp[j] - zm[j]))
    return np.column_stack(cols)


@pytest.mark.parametrize("mode", MODES)
def test_jacobians_equal_finite_differences(model, mode):
    rng = np.random.default_rng(11)
    worst = {"x": 0.0, "u": 0.0, "p": 0.0}
    checked = 0
    while checked < 25:
        x, u, p = random_point(model, rng)
        if not smooth_here(model, mode, x, p):
            continue
        A, B, P = model.linearize(mode, x, u, p)
        fd = {"x": central_difference(lambda z, u=u, p=p: model.rhs(mode, z, u, p), x),
              "u": central_difference(lambda z, x=x, p=p: model.rhs(mode, x, z, p), np.asarray(u, float)),
              "p": central_difference(lambda z, x=x, u=u: model.rhs(mode, x, u, z), p)}
        for key, J in zip("xup", (A, B, P)):
            assert J.shape == fd[key].shape
            err = np.abs(J - fd[key]).max() / max(1.0, np.abs(J).max())
            worst[key] = max(worst[key], err)
        checked += 1
    print(f"{model.name} {mode}: max relative |AD - FD| {worst}")
    assert all(v < 1e-7 for v in worst.values()), worst
    # and the Jacobians are not trivially zero
    assert np.abs(A[8:, 8:]).max() > 0 and np.abs(B[8:]).max() > 0 and np.abs(P[8:]).max() > 0


def test_jacobian_check_detects_a_wrong_jacobian(model):
    """The finite-difference comparison above is sensitive: a relative 1e-5 change of one entry fails it."""
    rng = np.random.default_rng(3)
    x, u, p = random_point(model, rng)
    A, _, _ = model.linearize("noslip", x, u, p)
    fd = central_difference(lambda z: model.rhs("noslip", z, u, p), x)
    assert np.abs(A - fd).max() / max(1.0, np.abs(A).max()) < 1e-7
    A[10, 2] += 1e-5 * max(1.0, np.abs(A).max())
    assert np.abs(A - fd).max() / max(1.0, np.abs(A).max()) > 1e-7


# --- tampered or mismatched generated files --------------------------------------------

@pytest.fixture
def copy(tmp_path):
    """A private copy of generated/paper (and a way to edit its manifest)."""
    shutil.copytree(GENERATED / "paper", tmp_path / "paper")

    class Copy:
        base = tmp_path
        folder = tmp_path / "paper"
        manifest = tmp_path / "paper" / "manifest.json"

        def edit_manifest(self, change):
            data = json.loads(self.manifest.read_text())
            change(data)
            self.manifest.write_text(json.dumps(data, indent=1))

        def casadi(self, name):
            return self.folder / "casadi" / f"{name}.casadi"

    return Copy()


X0, U0 = np.linspace(-1, 1, 13), np.array([1.0, -0.5])


def expect_refused(copy, call, *names):
    """call(Model) raises GeneratedMismatch whose message names each of ``names``."""
    with pytest.raises(GeneratedMismatch) as info:
        call(lambda: wmrgen.Model("paper", generated=copy.base))
    for n in names:
        assert str(n) in str(info.value), (n, str(info.value))
    return str(info.value)


def test_untouched_copy_loads_and_agrees(copy):
    m = wmrgen.Model("paper", generated=copy.base)
    assert m.folder == copy.folder
    for mode in MODES:
        np.testing.assert_array_equal(m.rhs(mode, X0, U0), wmrgen.Model("paper").rhs(mode, X0, U0))


def test_modified_casadi_file_is_refused(copy):
    path = copy.casadi("slip_rhs")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit
    path.write_bytes(bytes(data))
    msg = expect_refused(copy, lambda M: M().rhs("slip", X0, U0), path, copy.manifest, "sha256")
    assert "wmrgen derive" in msg
    # the other functions of the model are still usable
    assert wmrgen.Model("paper", generated=copy.base).rhs("noslip", X0, U0).shape == (13,)


def test_casadi_file_of_another_model_is_refused(copy):
    shutil.copy(GENERATED / "unequal_wheels" / "casadi" / "noslip_rhs.casadi", copy.casadi("noslip_rhs"))
    expect_refused(copy, lambda M: M().rhs("noslip", X0, U0), copy.casadi("noslip_rhs"))


def test_swapped_function_with_updated_hash_is_refused(copy):
    """Even with the manifest's hash made to match, the file must hold the named function."""
    shutil.copy(copy.casadi("noslip_rhs"), copy.casadi("slip_rhs"))
    digest = hashlib.sha256(copy.casadi("slip_rhs").read_bytes()).hexdigest()
    copy.edit_manifest(lambda d: d["functions"]["slip_rhs"].update(sha256=digest))
    expect_refused(copy, lambda M: M().rhs("slip", X0, U0), copy.casadi("slip_rhs"), "noslip_rhs")


def test_unloadable_casadi_file_with_updated_hash_is_refused(copy):
    copy.casadi("slip_rhs").write_bytes(b"not a casadi function\n")
    digest = hashlib.sha256(b"not a casadi function\n").hexdigest()
    copy.edit_manifest(lambda d: d["functions"]["slip_rhs"].update(sha256=digest))
    expect_refused(copy, lambda M: M().rhs("slip", X0, U0), copy.casadi("slip_rhs"), "not a loadable")


def test_missing_casadi_file_is_refused(copy):
    copy.casadi("slip_outputs").unlink()
    expect_refused(copy, lambda M: M().outputs("slip", X0, U0), copy.casadi("slip_outputs"), "missing")


def test_manifest_with_another_hash_is_refused(copy):
    copy.edit_manifest(lambda d: d["functions"]["noslip_outputs"].update(sha256="0" * 64))
    expect_refused(copy, lambda M: M().outputs("noslip", X0, U0), copy.casadi("noslip_outputs"), copy.manifest)


def test_a_function_built_from_a_tampered_kernel_is_refused(copy):
    """A mode's Jacobians are built at run time from the kernel: a kernel that does not match
    the manifest refuses them too."""
    copy.edit_manifest(lambda d: d["functions"]["kernel"].update(sha256="0" * 64))
    expect_refused(copy, lambda M: M().linearize("noslip", X0, U0), copy.casadi("kernel"), copy.manifest)


def test_an_unknown_recipe_is_refused(copy):
    copy.edit_manifest(lambda d: d["functions"]["noslip_jacobian"].update(built_from={"kind": "guess"}))
    expect_refused(copy, lambda M: M().linearize("noslip", X0, U0), copy.manifest, "unknown recipe")


def test_manifest_of_another_model_is_refused(copy):
    copy.edit_manifest(lambda d: d["model"].update(name="unequal_wheels"))
    expect_refused(copy, lambda M: M(), copy.manifest, "unequal_wheels")


def test_folder_of_another_model_is_refused(copy):
    shutil.rmtree(copy.folder)
    shutil.copytree(GENERATED / "unequal_wheels", copy.folder)
    expect_refused(copy, lambda M: M(), copy.manifest, "unequal_wheels")


@pytest.mark.parametrize("damage", ["truncated", "not json", "no functions", "no model"])
def test_unreadable_manifest_is_refused(copy, damage):
    text = copy.manifest.read_text()
    if damage == "truncated":
        copy.manifest.write_text(text[: len(text) // 2])
    elif damage == "not json":
        copy.manifest.write_bytes(b"\xff\xfe garbage")
    else:
        copy.edit_manifest(lambda d: d.pop(damage.split()[1]))
    expect_refused(copy, lambda M: M().rhs("slip", X0, U0), copy.manifest)


def test_manifest_signature_differing_from_the_file_is_refused(copy):
    copy.edit_manifest(lambda d: d["functions"]["slip_rhs"]["outputs"][0].update(rows=12))
    expect_refused(copy, lambda M: M().rhs("slip", X0, U0), copy.casadi("slip_rhs"), "signature")


def test_manifest_parameter_list_differing_from_the_functions_is_refused(copy):
    copy.edit_manifest(lambda d: d.update(parameters=d["parameters"][:-1]))
    # (the first function loaded with p names the mismatch: the paper's model has no refusing
    # parameter condition -- its load-transfer bound is a diagnostic -- so the right-hand side)
    expect_refused(copy, lambda M: M().rhs("slip", X0, U0, M().parameters()), copy.casadi("slip_rhs"),
                   copy.manifest, "lists 11")


def test_model_file_of_another_structure_is_refused(copy):
    with pytest.raises(GeneratedMismatch) as info:
        wmrgen.Model("paper", generated=copy.base, model_file=MODELS / "unequal_wheels.toml")
    assert "unequal_wheels.toml" in str(info.value) and str(copy.folder) in str(info.value)
    wmrgen.Model("paper", generated=copy.base, model_file=MODELS / "paper.toml")  # the right one is accepted


def test_unknown_model_is_refused(copy):
    with pytest.raises(GeneratedMismatch) as info:
        wmrgen.Model("nonexistent", generated=copy.base)
    assert "nonexistent" in str(info.value) and "'paper'" in str(info.value)


# --- bad input ---------------------------------------------------------------------

def _nan_at(n, k, value=np.nan):
    a = np.ones(n)
    a[k] = value
    return a


P_DEFAULT = wmrgen.Model("paper").parameters()
BAD_XUP = {
    # case: (x, u, p, words the message must contain)
    "x too short": (np.ones(12), U0, None, ["x must have shape (13,)", "(12,)"]),
    "x too long": (np.ones(14), U0, None, ["x must have shape", "(14,)"]),
    "x 3-D": (np.ones((2, 1, 13)), U0, None, ["x must have shape"]),
    "x transposed batch": (np.ones((13, 3)), U0, None, ["x must have shape", "(13, 3)"]),
    "x empty batch": (np.ones((0, 13)), U0, None, ["x is an empty batch"]),
    "x text": (["a"] * 13, U0, None, ["x must be 13 real numbers"]),
    "x complex": (np.ones(13) * 1j, U0, None, ["x must be 13 real numbers", "complex"]),
    "x ragged": ([[1.0, 2.0], [3.0]], U0, None, ["x must be 13 real numbers"]),
    "x None": (None, U0, None, ["x must have shape"]),
    "x nan": (_nan_at(13, 4), U0, None, ["x[theta_l] is nan"]),
    "x inf": (_nan_at(13, 10, np.inf), U0, None, ["x[phidot] is inf"]),
    "x -inf in a batch row": (np.vstack([np.ones(13), _nan_at(13, 0, -np.inf)]), U0, None,
                              ["x[x_c] in row 1 is -inf"]),
    "u scalar": (X0, 1.0, None, ["u must have shape (2,)"]),
    "u too long": (X0, np.ones(3), None, ["u must have shape (2,)"]),
    "u nan": (X0, [np.nan, 1.0], None, ["u[T_r] is nan"]),
    "u inf": (X0, [1.0, np.inf], None, ["u[T_l] is inf"]),
    "u batch rows differ": (np.ones((3, 13)), np.ones((4, 2)), None, ["x has 3 rows but u has 4"]),
    "p too short": (X0, U0, P_DEFAULT[:-1], ["p must have shape (12,)", "(11,)"]),
    "p too long": (X0, U0, np.append(P_DEFAULT, 1.0), ["p must have shape (12,)"]),
    "p batch": (X0, U0, np.tile(P_DEFAULT, (2, 1)), ["p must have shape (12,)"]),
    "p nan": (X0, U0, np.where(np.arange(12) == 7, np.nan, P_DEFAULT), ["p[mu] is nan"]),
    "p inf": (X0, U0, np.where(np.arange(12) == 0, np.inf, P_DEFAULT), ["p[m_p] is inf"]),
    "p zero mass": (X0, U0, np.where(np.arange(12) == 0, 0.0, P_DEFAULT), ["m_p", "must be > 0"]),
    "p negative wheel mass": (X0, U0, np.where(np.arange(12) == 3, -1.0, P_DEFAULT), ["m_w", "must be > 0"]),
    "p negative friction": (X0, U0, np.where(np.arange(12) == 7, -0.1, P_DEFAULT), ["mu", "must be >= 0"]),
    "p zero radius": (X0, U0, np.where(np.arange(12) == 6, 0.0, P_DEFAULT), ["parameter r ", "must be > 0"]),
}


def _calls(m):
    return {"rhs": lambda x, u, p: m.rhs("slip", x, u, p),
            "outputs": lambda x, u, p: m.outputs("noslip", x, u, p),
            "linearize": lambda x, u, p: m.linearize("slip_r", x, u, p)}


@pytest.mark.parametrize("method", ["rhs", "outputs", "linearize"])
@pytest.mark.parametrize("case", list(BAD_XUP))
def test_bad_input_is_an_input_error_naming_the_argument(case, method):
    x, u, p, words = BAD_XUP[case]
    with pytest.raises(InputError) as info:
        _calls(wmrgen.Model("paper"))[method](x, u, p)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    assert "casadi" not in str(info.value).lower()


@pytest.mark.parametrize("kwargs, words", [
    ({"mass": 10.0}, ["unknown parameter 'mass'", "m_p"]),
    ({"mu_r": 0.5}, ["unknown parameter 'mu_r'"]),  # the paper's model has one mu
    ({"m_p": 0.0}, ["m_p", "> 0"]),
    ({"m_p": -3.0}, ["m_p", "> 0"]),
    ({"I_w": -1e-3}, ["I_w", "> 0"]),
    ({"mu": -0.01}, ["mu", ">= 0"]),
    ({"mu": np.nan}, ["mu"]),
    ({"g": np.inf}, ["g"]),
    ({"mu": "high"}, ["parameter mu", "number"]),
    ({"mu": None}, ["parameter mu", "number"]),
    ({"mu": [0.1, 0.2]}, ["parameter mu"]),
])
def test_bad_parameter_override(kwargs, words):
    with pytest.raises(InputError) as info:
        wmrgen.Model("paper").parameters(**kwargs)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_per_wheel_overrides():
    m = wmrgen.Model("unequal_wheels")
    p = m.parameter_dict(m.parameters(mu=0.3))
    assert p["mu_r"] == p["mu_l"] == 0.3
    p = m.parameter_dict(m.parameters(mu_l=0.2))
    assert p["mu_l"] == 0.2 and p["mu_r"] == m.parameter_dict()["mu_r"]
    with pytest.raises(InputError, match="mu_l"):
        m.parameters(mu_l=-1.0)
    with pytest.raises(InputError, match="unknown parameter 'mu_x'"):
        m.parameters(mu_x=0.3)


@pytest.mark.parametrize("mode", ["Slip", "no-slip", "slip_smooth", "", None, 3])
def test_unknown_mode(mode):
    m = wmrgen.Model("paper")
    for call in (m.rhs, m.outputs, m.linearize):
        with pytest.raises(InputError, match="unknown mode"):
            call(mode, X0, U0)


def test_other_bad_calls():
    m = wmrgen.Model("paper")
    with pytest.raises(InputError, match="one state at a time"):
        m.linearize("noslip", np.ones((2, 13)), U0)
    with pytest.raises(InputError, match="no generated function 'nope'"):
        m.function("nope")
    with pytest.raises(InputError, match="no generated function 'nope'"):
        m.labels("nope", "xdot")
    with pytest.raises(InputError, match="has no output 'nope'"):
        m.labels("slip_rhs", "nope")
    with pytest.raises(InputError, match="descriptor matrices exist"):
        m.descriptor("slip_r", X0)
    with pytest.raises(InputError, match="paper's printed form"):
        wmrgen.Model("unequal_wheels").descriptor("slip", X0, printed=True)
    with pytest.raises(InputError, match="model name"):
        wmrgen.Model(3)
    with pytest.raises(InputError, match="x must have shape"):
        m.energy(np.ones(5))
    with pytest.raises(InputError, match="x must have shape"):
        m.kinematics(np.ones((2, 13)))
    with pytest.raises(InputError, match="p must have shape"):
        m.slip_velocities(X0, np.ones(3))


@pytest.mark.parametrize("x, u", [(np.full(13, 1e200), U0), (X0, [1e308, 1e308])])
def test_overflowing_input_is_refused_not_nan(x, u):
    m = wmrgen.Model("paper")
    for call in (m.rhs, m.outputs, m.linearize):
        with pytest.raises(InputError, match="non-finite"):
            call("slip", x, u)


def test_outputs_are_finite_at_zero_slip_and_at_rest(model):
    """At zero slip velocity the Coulomb direction is 0/0; every call is still finite."""
    p = model.parameters()
    rest = np.zeros(13)
    rolling = np.zeros(13)
    rolling[2] = 0.3  # heading
    rolling[11] = rolling[12] = 1.0  # both wheels turning ...
    _, A = model.kinematics(rolling, p)
    v = rolling[8:]
    rolling[8:] = v - np.linalg.pinv(A) @ (A @ v)  # ... and rolling: zero slip velocity
    assert np.abs(model.slip_velocities(rolling, p)).max() < 1e-12
    assert np.abs(rolling[8:]).max() > 0.05
    for x in (rest, rolling):
        for mode in MODES:
            for u in (np.zeros(2), np.array([1.0, -2.0])):
                values = [model.rhs(mode, x, u, p), *model.outputs(mode, x, u, p).values(),
                          *model.linearize(mode, x, u, p)]
                assert all(np.all(np.isfinite(v)) for v in values), mode
        assert np.isfinite(model.energy(x, p))


# --- batches ---------------------------------------------------------------------------

@pytest.mark.parametrize("mode", MODES)
def test_batch_equals_loop(model, mode):
    rng = np.random.default_rng(5)
    p = random_parameters(model, rng)
    X, U = rng.normal(size=(7, 13)), rng.normal(size=(7, 2)) * 3
    Xdot = model.rhs(mode, X, U, p)
    assert Xdot.shape == (7, 13)
    out = model.outputs(mode, X, U, p)
    for k in range(7):
        np.testing.assert_allclose(Xdot[k], model.rhs(mode, X[k], U[k], p), rtol=1e-14, atol=1e-14)
        single = model.outputs(mode, X[k], U[k], p)
        assert set(single) == set(out)
        for name, val in single.items():
            assert out[name].shape == (7, val.size)
            np.testing.assert_allclose(out[name][k], val, rtol=1e-14, atol=1e-14)
    # one input shared by every row of the other
    Xdot_u = model.rhs(mode, X, U[2], p)
    Xdot_x = model.rhs(mode, X[3], U, p)
    for k in range(7):
        np.testing.assert_allclose(Xdot_u[k], model.rhs(mode, X[k], U[2], p), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(Xdot_x[k], model.rhs(mode, X[3], U[k], p), rtol=1e-14, atol=1e-14)
    # a single row, and a column vector, keep their shapes
    assert model.rhs(mode, X[:1], U[:1], p).shape == (1, 13)
    np.testing.assert_array_equal(model.rhs(mode, X[0].reshape(13, 1), U[0], p), model.rhs(mode, X[0], U[0], p))


def test_state_only_batches(model):
    rng = np.random.default_rng(6)
    X = rng.normal(size=(5, 13))
    E, W = model.energy(X), model.slip_velocities(X)
    assert E.shape == (5,) and W.shape == (5, 3)
    for k in range(5):
        assert E[k] == pytest.approx(model.energy(X[k]), rel=1e-14)
        np.testing.assert_allclose(W[k], model.slip_velocities(X[k]), rtol=1e-14, atol=1e-14)
        assert E[k] > 0


def test_errors_share_a_base_class():
    assert issubclass(InputError, WmrgenError) and issubclass(InputError, ValueError)
    assert issubclass(GeneratedMismatch, WmrgenError)


# --- roles: the runtime asks the manifest, which the derivation wrote from the model file ----
def test_roles_in_the_manifest_are_the_model_files():
    from wmrgen.base.reader import load_model

    from .conftest import MODELS, STRUCTURES
    for name in STRUCTURES:
        m = wmrgen.Model(name)
        spec = load_model(MODELS / f"{name}.toml")
        coeffs = spec.friction_coefficients()
        assert m.friction_parameters() == list(coeffs), name
        for symbol, entry in coeffs.items():
            assert m.friction_wheels(symbol) == tuple(entry["wheels"]) and m.friction_kind(symbol) == entry["kind"]
        rolling = [k for k, v in m.manifest["modes"].items() if not v["sliding"]]
        assert m.all_roll == (rolling[0] if rolling else None), name
    assert wmrgen.Model("paper").all_roll == "noslip" and wmrgen.Model("smooth").all_roll is None
    assert wmrgen.Model("paper").friction_kind("b") is None and wmrgen.Model("paper").friction_wheels("b") == ()


def test_results_know_the_all_rolling_mode():
    res = wmrgen.Simulator("paper").run(torques=(1.0, 1.0), t_end=0.05)
    assert res.all_roll == "noslip" and not res.slipped()
    res = wmrgen.Simulator("smooth").run(torques=(1.0, 1.0), t_end=0.05)
    assert res.all_roll is None and res.slipped()  # its wheels always slide


def test_friction_ceiling_is_the_generated_load_transfer_bound():
    """Model.friction_ceiling reads the generated parameter condition: for the paper's robot the
    load-transfer bound of eq. (26), mu h / b < 1, so the ceiling is 0.99 b / h (by hand)."""
    m = wmrgen.Model("paper")
    for h in (0.2, 0.35):
        p = m.parameters(h=h)
        d = m.parameter_dict(p)
        assert abs(m.friction_ceiling("mu", p) - 0.99 * d["b"] / d["h"]) < 1e-12
    assert wmrgen.Model("smooth").friction_ceiling("mu") > 0


def test_a_peak_held_over_an_interval_is_reported_at_its_first_sample():
    """The tie rule of the reports' peaks (wmrgen.results.first_at_peak): values within 1e-9 of
    the largest count as the peak, the first wins, whatever the last bit (a sliding wheel's
    friction use is 1 over its whole slide); NaN is skipped."""
    from wmrgen.results import first_at_peak
    assert first_at_peak([0.2, 1.0 - 1e-15, 0.7, 1.0, 1.0 + 2e-16]) == 1
    assert first_at_peak([0.2, 0.999, 1.0]) == 2  # (a real difference is not a tie)
    assert first_at_peak([float("nan"), 0.5, 0.49]) == 1
