"""Load the generated functions of a model and call them safely.

Every .casadi file is checked against generated/<model>/manifest.json (its
SHA-256 and its input/output signature) before it is used, and the manifest is
checked against the model it is loaded for: files from another model, or from
an out-of-date derivation, are refused with a clear error.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from . import filecache
from .base.conditions import PARAMETER_DIAGNOSTICS
from .base.errors import GeneratedMismatch, InputError
from .base.spec import Parameter
from .locate import generated_dir, models_dir
from .validate import finite_outputs, scalar, vector

#: The contact modes of the paper's model (each model lists its own: ``Model.modes``).
MODES = ("slip", "noslip", "slip_r", "slip_l")  # the paper model's modes (a model lists its own: Model.modes)
TRACTIONS = ("coulomb", "smooth")  # the traction variants of the generated right-hand sides (slip_smooth_*)


# a parameter's record (the manifest's "parameters" entries): the base's, as the model file reader makes it
ParameterInfo = Parameter


class Model:
    """The generated dynamics of one robot model: its CasADi functions, each checked against
    the folder's manifest (SHA-256 and signature) when it is loaded.

    >>> m = Model("paper")
    >>> p = m.parameters(mu=0.3)
    >>> xdot = m.rhs("noslip", x, u, p)
    """

    def __init__(self, name: str | Path = "paper", generated: str | Path | None = None,
                 model_file: str | Path | None = None, check_model_file: bool = True):
        """name: a shipped model ("paper"), or the folder `wmrgen derive --out DIR` wrote for a
        model (DIR/<model>); generated: a folder holding model folders, to look `name` up in;
        model_file: the model file the folder was derived from (default: the one the manifest
        records, or the shipped one of that name); check_model_file: compare that file with the
        manifest (when it can be found): edited numbers give a StaleModelWarning and become the
        defaults; an edited structure is refused (regenerate)."""
        if not isinstance(name, (str, Path)):
            raise InputError(f"model must be a model name or a folder, got {type(name).__name__}")
        self.folder = _model_folder(name, generated)
        self._folder_str = str(self.folder)
        manifest_path = os.path.join(self._folder_str, "manifest.json")
        try:
            loaded = _loaded_manifest(manifest_path)
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as e:
            what = f"lacks the entry {e}" if isinstance(e, KeyError) else f"is not a valid manifest ({e})"
            raise GeneratedMismatch(f"{manifest_path} {what}; run `wmrgen derive`") from None
        # shared by every Model of this manifest in the process: read-only
        self.manifest_sha256, self.manifest = loaded.sha256, loaded.manifest
        owner, self.info = loaded.owner, list(loaded.info)
        self.state_labels, self.input_labels, self.input_units = loaded.state, loaded.input, loaded.input_units
        self.modes = loaded.modes
        # the mode in which every wheel rolls (None: a single-mode law, its wheels always slide)
        self.all_roll: str | None = loaded.all_roll
        self._friction = loaded.friction
        # the parameter conditions it generates, each a refusal: name -> (strict, what fails)
        self.conditions: dict[str, tuple[bool, str]] = loaded.conditions
        expected = self.folder.name if generated is not None or not _is_path(name) else owner
        if owner != expected:
            raise GeneratedMismatch(f"{manifest_path} belongs to model {owner!r}, not {expected!r}")
        self.name = owner
        self.parameter_names = tuple(p.symbol for p in self.info)
        self._functions: dict[str, ca.Function] = {}
        # parameter vectors that passed check_parameters (shared by the Models of this manifest: the
        # conditions are generated functions whose files the manifest's hashes fix)
        self._passed_checks: set[bytes] = loaded.passed_checks
        self.model_file_path: Path | None = None
        if model_file is not None:
            self.check_model_file(model_file)
        elif check_model_file:
            found = self._find_model_file()
            if found is not None:
                self.check_model_file(found, numbers="adopt")

    # --- provenance -----------------------------------------------------------
    def _find_model_file(self) -> Path | None:
        """The model file this folder was derived from, if it can be found: the path the
        manifest records (relative to the folder), else a shipped model file of that name."""
        rec = self.manifest["model"]
        rel = rec.get("path")
        if isinstance(rel, str):
            cand = os.path.join(self._folder_str, rel)
            if os.path.isfile(cand):
                return Path(cand)
        shipped = models_dir()
        if shipped is not None and isinstance(rec.get("file"), str):
            cand = os.path.join(str(shipped), os.path.basename(rec["file"]))
            if os.path.isfile(cand) and _same_folder(self.folder.parent, generated_dir()):
                return Path(cand)
        return None

    def check_model_file(self, path: str | Path, numbers: str = "ignore") -> None:
        """Compare the model file at path with what this folder was derived from.

        A different structure (or model name) is refused with GeneratedMismatch: the
        functions no longer fit; regenerate.  Different numbers only: numbers="ignore"
        (default, for an explicit check) accepts them, as parameters are
        run-time inputs; numbers="adopt" (automatic check on load) warns
        (StaleModelWarning) and makes the file's values the defaults."""
        from .base.reader import load_model
        path = Path(path)
        try:
            digest = filecache.digest(path)
        except OSError:  # missing, or not a file: load_model says so
            digest = None
        if digest is not None and digest == self.manifest["model"].get("file_sha256"):
            self.model_file_path = path
            return
        spec = load_model(path)
        have = self.manifest["model"]["structure_hash"]
        if spec.structure_hash() != have or spec.name != self.name:
            raise GeneratedMismatch(
                f"{path} (model {spec.name!r}, structure {spec.structure_hash()}) does not match "
                f"{self.folder} (model {self.name!r}, structure {have}): the model file changed its structure "
                f"since it was derived; run `wmrgen derive --model {path}`")
        self.model_file_path = path
        if numbers != "adopt":
            return
        new = spec.defaults
        changed = [(i.symbol, i.value, new[i.symbol]) for i in self.info if new.get(i.symbol) != i.value]
        if changed:
            import warnings

            from .base.errors import StaleModelWarning
            text = ", ".join(f"{s} {a:g} -> {b:g}" for s, a, b in changed)
            path, out = Path(os.path.normpath(path)), Path(os.path.normpath(self.folder.parent))
            warnings.warn(f"{path} changed since {self.folder} was derived: {text}; using the file's values as "
                          f"the defaults (run `wmrgen derive --model {path} --out {out}` to update the manifest and "
                          f"the C defaults)",
                          StaleModelWarning, stacklevel=3)
            self.info = [dataclasses.replace(i, value=float(new[i.symbol])) for i in self.info]

    def function(self, name: str) -> ca.Function:
        """The generated CasADi function called name (``manifest["functions"]``), verified
        against the manifest; the views and Jacobians the manifest lists as built at run time
        are built from verified files."""
        if name in self._functions:
            return self._functions[name]
        meta = self.manifest["functions"].get(name)
        if meta is None:
            raise InputError(f"model {self.name!r} has no generated function {name!r}; "
                             f"available: {', '.join(sorted(self.manifest['functions']))}")
        manifest_path = self.folder / "manifest.json"
        try:
            expected = ([(i["name"], i["rows"], i["cols"]) for i in meta["inputs"]],
                        [(o["name"], o["rows"], o["cols"]) for o in meta["outputs"]])
            recipe = meta.get("built_from")  # built here from other generated functions (catalogue.RUNTIME)
            if recipe is None:
                path, sha256 = self.folder / meta["file"], str(meta["sha256"])
            else:
                path, sha256 = manifest_path, ""
        except (KeyError, TypeError, AttributeError) as e:
            raise GeneratedMismatch(f"{manifest_path}: the entry of function {name!r} is incomplete ({e!r}); "
                                    f"run `wmrgen derive`") from None
        f = self._load(name, path, sha256, manifest_path) if recipe is None else self._built(name, recipe)
        signature = ([(f.name_in(i), f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())],
                     [(f.name_out(i), f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())])
        if signature != expected:
            raise GeneratedMismatch(f"{path}: function {name} has the signature {signature}, the manifest "
                                    f"{expected}")
        # The vectors the runtime validates must have the lengths the function takes.
        sizes = {"x": len(self.state_labels), "xdot": len(self.state_labels), "u": len(self.input_labels),
                 "p": len(self.parameter_names)}
        for arg, rows, cols in signature[0]:
            if arg in sizes and (rows, cols) != (sizes[arg], 1):
                raise GeneratedMismatch(f"{path}: input {arg} has {rows}x{cols} entries but {manifest_path} "
                                        f"lists {sizes[arg]}; run `wmrgen derive`")
        self._functions[name] = f
        return f

    def _built(self, name: str, recipe: dict[str, Any]) -> ca.Function:
        """A function the runtime builds from generated ones: a view of some outputs of
        another function, or a mode's Jacobians through the structured kernel."""
        kind = recipe.get("kind") if isinstance(recipe, dict) else None
        if kind == "view":
            src = self.function(recipe["of"])
            args = [ca.SX.sym(src.name_in(i), src.sparsity_in(i)) for i in range(src.n_in())]
            res = src.call(dict(zip(src.name_in(), args)))
            return ca.Function(name, args, [res[o] for o in recipe["outputs"]], src.name_in(),
                               list(recipe["outputs"]))
        if kind == "structured_jacobian":
            from .structured import mode_function
            f = mode_function(self, recipe["mode"])
            args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
            xdot = f.call(dict(zip(f.name_in(), args)))["xdot"]
            return ca.Function(name, args, [ca.jacobian(xdot, a) for a in args], f.name_in(),
                               [f"df_d{n}" for n in f.name_in()], {"cse": True})
        raise GeneratedMismatch(f"{self.folder / 'manifest.json'}: function {name!r} has an unknown recipe "
                                f"{recipe!r}; run `wmrgen derive`")

    def _load(self, name: str, path: Path, sha256: str, manifest_path: Path) -> ca.Function:
        """The CasADi function in path, which must hash to sha256 (the manifest's).  A function
        is loaded once per process and content (_FUNCTIONS); each call checks the file's hash,
        by its stat while the file is unchanged (filecache)."""
        for _ in range(3):
            try:
                before = filecache.stamp(path)
                digest = filecache.digest(path)
            except OSError:
                raise GeneratedMismatch(f"{path} is missing; run `wmrgen derive`") from None
            if digest != sha256:
                raise GeneratedMismatch(f"{path} does not match {manifest_path} (sha256 {digest[:12]} "
                                        f"!= {sha256[:12]}): it was not generated for model {self.name!r} "
                                        f"by this derivation; run `wmrgen derive`")
            f = _FUNCTIONS.get((sha256, name))
            if f is not None:
                return f
            try:
                f = ca.Function.load(str(path))
            except RuntimeError as e:
                reason = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                raise GeneratedMismatch(f"{path} is not a loadable CasADi function ({reason}); "
                                        f"run `wmrgen derive`") from None
            if f.name() != name:
                raise GeneratedMismatch(f"{path} holds function {f.name()!r}, not {name!r}; run `wmrgen derive`")
            try:
                unchanged = filecache.stamp(path) == before
            except OSError:
                unchanged = False
            if unchanged:  # what was loaded is what was hashed
                _FUNCTIONS[(sha256, name)] = f
                return f
        raise GeneratedMismatch(f"{path} changed while it was loaded; is `wmrgen derive` writing it?")

    def check_file(self, rel: str, missing: type[Exception] = GeneratedMismatch) -> str:
        """Check that the generated file rel (a path inside this folder, with "/", as the
        manifest's "files" table lists it: "c/wmrgen_paper.c") hashes to what the manifest
        records, else GeneratedMismatch naming it (a missing file: the error `missing`); its
        SHA-256.  Checked by the file's stat while it is unchanged (filecache)."""
        path = os.path.join(self._folder_str, rel)
        try:
            digest = filecache.digest(path)
        except OSError:
            raise missing(f"{path} is missing; run `wmrgen derive`") from None
        files = self.manifest.get("files")
        want = files.get(rel) if isinstance(files, dict) else None
        if not isinstance(want, str):
            raise GeneratedMismatch(f"{path} is not listed in {self.folder / 'manifest.json'}: it was not generated "
                                    f"for model {self.name!r} by this derivation; run `wmrgen derive`")
        if digest != want:
            raise GeneratedMismatch(f"{path} does not match {self.folder / 'manifest.json'} (sha256 {digest[:12]} != "
                                    f"{want[:12]}): it was not generated for model {self.name!r} by this derivation; "
                                    f"run `wmrgen derive`")
        return digest

    def labels(self, function: str, output: str) -> list[str]:
        """The labels of the entries of one output of a generated function (function: its
        name; output: the output's name), from the manifest."""
        if function not in self.manifest["functions"]:
            raise InputError(f"model {self.name!r} has no generated function {function!r}")
        for o in self.manifest["functions"][function]["outputs"]:
            if o["name"] == output:
                labels: list[str] = o["labels"]
                return labels
        raise InputError(f"{function} has no output {output!r}")

    # --- parameters -------------------------------------------------------------
    def parameters(self, values: ArrayLike | None = None, **overrides: float) -> np.ndarray:
        """The parameter vector p: values (a whole vector, checked), else the defaults from the
        model file; then the overrides by name, in the parameters' own units (``info``).

        A name that is not a parameter sets several (``parameter_targets``): ``mu=0.3`` sets every
        wheel's friction coefficient, ``r=0.1`` the per-wheel radii r_r and r_l."""
        if values is not None:
            p = vector(values, "p", self.parameter_names).copy()
        else:
            p = np.array([i.value for i in self.info])
        for key, val in overrides.items():
            targets = self.parameter_targets(key)
            if not targets:
                raise InputError(f"unknown parameter {key!r} for model {self.name!r}; "
                                 f"parameters: {', '.join(self.parameter_names)}")
            val = scalar(val, f"parameter {key}")
            for k in targets:
                p[k] = val
        return self.check_parameters(p)

    def check_parameters(self, p: ArrayLike) -> np.ndarray:
        """The parameter vector p, checked: its length, each parameter's sign rule, and the
        model's parameter conditions (an InputError naming the first that fails)."""
        p = vector(p, "p", self.parameter_names)
        for val, info in zip(p, self.info):
            if info.rule == "positive" and val <= 0:
                raise InputError(f"parameter {info.symbol} ({info.meaning}) must be > 0, got {val!r}")
            if info.rule == "nonnegative" and val < 0:
                raise InputError(f"parameter {info.symbol} ({info.meaning}) must be >= 0, got {val!r}")
        key = p.tobytes()
        if key in self._passed_checks:  # the same vector passed before (the common case: one p, many runs)
            return p
        # the model's parameter conditions (the manifest's roles, generated by derive/contacts/
        # conditions.py): each value > 0 (strict) or >= 0 where it holds
        for name, (strict, what) in self.conditions.items():
            values = np.array(self.function(name)(p)).ravel()
            for label, value in zip(self.labels(name, name), values):
                if not (value > 0 if strict else value >= 0):
                    raise InputError(f"the parameters fail the model's condition {label!r} (value {value:.3g}"
                                     f"{' <= 0' if strict else ' < 0'}): {what}")
        if len(self._passed_checks) >= 256:
            self._passed_checks.clear()
        self._passed_checks.add(key)
        return p

    def diagnostics(self, p: ArrayLike | None = None) -> list[tuple[str, float, bool, str]]:
        """The model's parameter diagnostics at p (conditions.PARAMETER_DIAGNOSTICS: reported,
        not refused), as (label, value, holds, what it means when it fails)."""
        p = self._p(p)
        out = []
        for name, (strict, what) in PARAMETER_DIAGNOSTICS.items():
            first = "parameter_check" if name == "margin" else name
            if first not in self.manifest["functions"]:
                continue
            values = np.array(self.function(first)(p)).ravel()
            for label, value in zip(self.labels(first, name), values):
                out.append((label, float(value), bool(value > 0 if strict else value >= 0), what))
        return out

    def friction_parameters(self) -> list[str]:
        """The model's friction coefficients (one shared ``mu``, one per wheel, or static and
        kinetic ones ``mu_s``, ``mu_k``), in parameter order: the manifest's roles
        (ModelSpec.friction_coefficients), not their names."""
        return list(self._friction)

    def parameter_targets(self, name: str) -> list[int]:
        """The indices of the parameters a name stands for: the parameter of that name; else the
        friction coefficients of that kind (the manifest's roles: "mu" is every wheel's one
        coefficient, whatever it is called; "mu_s", "mu_k"); else the per-wheel parameters
        <name>_<wheel> for the model's wheels (r_r and r_l for r).  Empty: none."""
        names = self.parameter_names
        if name in names:
            return [names.index(name)]
        kind = [names.index(n) for n in self._friction if self.friction_kind(n) == name]
        if kind:
            return kind
        return [names.index(f"{name}_{w}") for w in self.manifest["wheels"] if f"{name}_{w}" in names]

    def friction_ceiling(self, parameter: str | Sequence[str], p: ArrayLike | None = None) -> float:
        """The largest value of a friction coefficient the model's generated parameter condition
        (``parameter_check``: for the paper's robot the load-transfer bound mu h / b < 1, eq. 26)
        allows, the other parameters as in p: 0.99 of where a margin reaches zero, by bisection;
        1e3 for a model without a condition, or where none binds below 1e3; the refusing
        conditions (``conditions``: mu_k <= mu_s) bind too.  Several names: the largest value
        they may share (all moved together; where the condition couples the wheels, below each
        one's own ceiling)."""
        checks = [(self.function(n), strict) for n, (strict, _) in self.conditions.items()]
        if "parameter_check" in self.manifest["functions"]:
            checks.append((self.function("parameter_check"), True))
        if not checks:
            return 1e3
        names = [parameter] if isinstance(parameter, str) else list(parameter)
        k = [self.parameter_names.index(n) for n in names]
        base = self.parameters() if p is None else np.array(p, dtype=float)

        def ok(v: float) -> bool:
            q = base.copy()
            q[k] = v
            return all(bool(np.all(np.array(f(q)).ravel() > 0 if strict else np.array(f(q)).ravel() >= 0))
                       for f, strict in checks)

        lo, hi = 0.0, 1.0
        while ok(hi) and hi < 1e3:
            lo, hi = hi, 2 * hi
        if hi >= 1e3:
            return 1e3
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        return 0.99 * lo

    def friction_wheels(self, parameter: str) -> tuple[str, ...]:
        """The wheels whose friction coefficient a parameter is (empty for another parameter)."""
        return tuple(self._friction.get(parameter, {}).get("wheels", ()))

    def friction_kind(self, parameter: str) -> str | None:
        """"mu" (a wheel's one coefficient), "mu_s" or "mu_k" (static, kinetic); None for another
        parameter."""
        kind = self._friction.get(parameter, {}).get("kind")
        return None if kind is None else str(kind)

    def parameter_dict(self, p: ArrayLike | None = None) -> dict[str, float]:
        """The parameter vector p (default: the defaults) as {name: value}, SI units."""
        p = self.parameters() if p is None else self.check_parameters(p)
        return dict(zip(self.parameter_names, map(float, p)))

    # --- validated calls ----------------------------------------------------------
    def _mode(self, mode: str) -> str:
        if mode not in self.modes:
            raise InputError(f"unknown mode {mode!r}; modes: {', '.join(self.modes)}")
        return mode

    def _p(self, p: ArrayLike | None) -> np.ndarray:
        return self.parameters() if p is None else self.check_parameters(p)

    def _call(self, fname: str, args: dict[str, Any], batch: bool) -> dict[str, np.ndarray]:
        f = self.function(fname)
        if batch:
            n = next(len(a) for a in args.values() if np.ndim(a) == 2)
            f = f.map(n)
            args = {k: (a.T if np.ndim(a) == 2 else np.tile(np.reshape(a, (-1, 1)), (1, n))) for k, a in args.items()}
        res = f.call(args)
        out: dict[str, np.ndarray] = {}
        for k, v in res.items():
            a = np.array(v)
            if batch:
                rows = next(o["rows"] for o in self.manifest["functions"][fname]["outputs"] if o["name"] == k)
                cols = next(o["cols"] for o in self.manifest["functions"][fname]["outputs"] if o["name"] == k)
                a = a.T if cols == 1 else a.reshape(rows, cols, -1, order="F").transpose(2, 0, 1)
            elif a.shape[1] == 1:
                a = a[:, 0]
            out[k] = a
        return finite_outputs(out, fname)

    def _xup(self, x: ArrayLike, u: ArrayLike, p: ArrayLike | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        x = vector(x, "x", self.state_labels, allow_batch=True)
        u = vector(u, "u", self.input_labels, allow_batch=True)
        batch = x.ndim == 2 or u.ndim == 2
        if x.ndim == 2 and u.ndim == 2 and len(x) != len(u):
            raise InputError(f"x has {len(x)} rows but u has {len(u)}")
        return x, u, self._p(p), batch

    def rhs(self, mode: str, x: ArrayLike, u: ArrayLike, p: ArrayLike | None = None) -> np.ndarray:
        """Explicit ODE xdot = f(x, u, p) of a mode (one of ``modes``).

        x: the state (``state_labels``: positions, then velocities, SI units), one row or a
        batch of rows; u: the wheel torques (``input_labels``) [N m]; p: the parameter vector
        (default: ``parameters()``)."""
        x, u, p, batch = self._xup(x, u, p)
        return self._call(f"{self._mode(mode)}_rhs", {"x": x, "u": u, "p": p}, batch)["xdot"]

    def outputs(self, mode: str, x: ArrayLike, u: ArrayLike, p: ArrayLike | None = None) -> dict[str, np.ndarray]:
        """The outputs of a mode (one of ``modes``) at (x, u, p): slip velocities [m/s],
        normal loads and traction [N], friction demand and limit, switching functions,
        power [W]; the labels are in the manifest (``labels``).

        x: the state (``state_labels``: positions, then velocities, SI units), one row or a
        batch of rows; u: the wheel torques (``input_labels``) [N m]; p: the parameter vector
        (default: ``parameters()``)."""
        x, u, p, batch = self._xup(x, u, p)
        return self._call(f"{self._mode(mode)}_outputs", {"x": x, "u": u, "p": p}, batch)

    def linearize(self, mode: str, x: ArrayLike, u: ArrayLike,
                  p: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A = df/dx, B = df/du, P = df/dp of a mode's ODE at one (x, u, p), by CasADi
        automatic differentiation.

        mode: one of ``modes``; x: the state (``state_labels``: positions, then velocities, SI
        units), one row; u: the wheel torques (``input_labels``) [N m]; p: the parameter vector
        (default: ``parameters()``)."""
        x, u, p, batch = self._xup(x, u, p)
        if batch:
            raise InputError("linearize takes one state at a time")
        out = self._call(f"{self._mode(mode)}_jacobian", {"x": x, "u": u, "p": p}, False)
        return out["df_dx"], out["df_du"], out["df_dp"]

    def energy(self, x: ArrayLike, p: ArrayLike | None = None) -> float | np.ndarray:
        """The kinetic energy [J] at the state x (one row, or a batch: one value per row);
        p: the parameter vector (default: the defaults)."""
        x = vector(x, "x", self.state_labels, allow_batch=True)
        out = self._call("energy", {"x": x, "p": self._p(p)}, x.ndim == 2)["kinetic_energy"]
        return out.ravel() if x.ndim == 2 else float(out[0])

    def slip_velocities(self, x: ArrayLike, p: ArrayLike | None = None) -> np.ndarray:
        """The contacts' slip velocities [m/s] at the state x (one row or a batch); p: the
        parameter vector (default: the defaults)."""
        x = vector(x, "x", self.state_labels, allow_batch=True)
        return self._call("slip_velocities", {"x": x, "p": self._p(p)}, x.ndim == 2)["slip_velocity"]

    def kinematics(self, x: ArrayLike, p: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Mass matrix M(q) (5x5) and contact Jacobian A(q) (3x5) over v, at the state x
        (one row); p: the parameter vector (default: the defaults)."""
        x = vector(x, "x", self.state_labels)
        out = self._call("kinematics", {"x": x, "p": self._p(p)}, False)
        return out["mass_matrix"], out["contact_jacobian"]

    def descriptor(self, mode: str, x: ArrayLike, p: ArrayLike | None = None,
                   printed: bool = False) -> dict[str, np.ndarray]:
        """The M, C, B, F of the paper's 8-coordinate form of mode "slip" or "noslip", at the
        state x with the parameter vector p (default: the defaults): as derived, or with
        printed=True as the paper prints them (the paper's model only)."""
        if mode not in ("slip", "noslip"):
            raise InputError(f"descriptor matrices exist for the paper's modes slip and noslip, not {mode!r}")
        name = f"paper_{mode}_descriptor" if printed else f"{mode}_descriptor"
        if name not in self.manifest["functions"]:
            raise InputError(f"model {self.name!r} has no {name} (the paper's printed form exists only for "
                             f"the paper's model)")
        x = vector(x, "x", self.state_labels)
        return self._call(name, {"x": x, "p": self._p(p)}, False)


@dataclass(frozen=True)
class _Manifest:
    """A parsed manifest, kept per process by its SHA-256 (_MANIFESTS)."""

    sha256: str
    manifest: dict[str, Any]
    owner: str
    info: tuple[ParameterInfo, ...]
    state: tuple[str, ...]
    input: tuple[str, ...]
    input_units: tuple[str, ...]
    modes: tuple[str, ...]
    passed_checks: set[bytes]
    friction: dict[str, dict[str, Any]]  # the manifest's roles: friction coefficient -> {"kind", "wheels"}
    all_roll: str | None  # ... the mode in which every wheel rolls
    conditions: dict[str, tuple[bool, str]]  # ... and the parameter conditions: name -> (strict, what fails)


_MANIFESTS: dict[str, _Manifest] = {}  # manifest sha256 -> its parsed content
_FUNCTIONS: dict[tuple[str, str], ca.Function] = {}  # (file sha256, name) -> the loaded CasADi function


def _loaded_manifest(path: str) -> _Manifest:
    """The parsed manifest at path: by its hash (filecache: a stat while the file is
    unchanged) from _MANIFESTS, else read, parsed and kept."""
    hit = _MANIFESTS.get(filecache.known(path) or "")
    if hit is not None:
        return hit
    digest, data = filecache.read(path)
    if digest in _MANIFESTS:
        return _MANIFESTS[digest]
    manifest = json.loads(data.decode())
    owner = manifest["model"]["name"]
    info = tuple(ParameterInfo(p["symbol"], float(p["value"]), p["unit"], p["rule"], p["source"], p["meaning"],
                               p["field"], tuple(p.get("used_in", ()))) for p in manifest["parameters"])
    inputs = tuple(manifest["input"])
    # the unit of each input (a manifest written before units were recorded: torques)
    units = tuple(manifest.get("input_units", ["N m"] * len(inputs)))
    if not isinstance(manifest["functions"], dict):
        raise TypeError("'functions' is not a table")  # Model.__init__ turns it into GeneratedMismatch
    roles = manifest["roles"]
    loaded = _Manifest(digest, manifest, owner, info, tuple(manifest["state"]), inputs, units,
                       tuple(manifest["modes"]), set(), dict(roles["friction"]), roles["all_roll"],
                       {name: (bool(c["strict"]), str(c["fails"])) for name, c in roles["conditions"].items()})
    if len(_MANIFESTS) >= 64:
        _MANIFESTS.clear()
    _MANIFESTS[digest] = loaded
    return loaded


def available_models(generated: str | Path | None = None) -> list[str]:
    """The names of the model folders (those with a manifest.json) in generated (default: the
    shipped generated models)."""
    base = Path(generated) if generated is not None else generated_dir()
    return sorted(p.parent.name for p in base.glob("*/manifest.json"))


def _same_folder(a: Path, b: Path) -> bool:
    try:
        return a == b or os.path.samefile(a, b)
    except OSError:
        return False


def _is_path(name: str | Path) -> bool:
    text = str(name)
    return isinstance(name, Path) or "/" in text or os.sep in text or text.startswith(".")


def _model_folder(name: str | Path, generated: str | Path | None) -> Path:
    """The folder of a model: generated/<name>, a folder path, or a shipped model."""
    if generated is not None:
        base = Path(generated)
        folder = base / str(name)
    elif _is_path(name):
        folder = Path(name)
        if folder.name == "manifest.json":
            folder = folder.parent
        if not (folder / "manifest.json").is_file():
            raise GeneratedMismatch(f"{folder} is not a generated model folder (no manifest.json); "
                                    f"write one with `wmrgen derive --model FILE --out DIR` and pass DIR/<model>")
        return folder
    else:
        base = generated_dir()
        folder = base / str(name)
    if not os.path.isfile(os.path.join(folder, "manifest.json")):
        available = sorted(p.parent.name for p in base.glob("*/manifest.json"))
        raise GeneratedMismatch(f"no generated model {str(name)!r} in {base} (available: "
                                f"{', '.join(map(repr, available)) or 'none'}); for a model of your own, run "
                                f"`wmrgen derive --model FILE --out DIR` and pass DIR/<model>")
    return folder
