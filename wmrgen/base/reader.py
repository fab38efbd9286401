"""The model-file reader: a robot's structure and its default numbers (TOML), read and checked.

Pure Python (no SymPy): ``load_model`` returns a ``spec.ModelSpec``, from which the
derivation (``derive/``) builds its symbols and which the runtime uses to notice an
edited model file.  The reader checks the file against the schema (``schema.py``, the
same tables the model-file reference is written from) and parses structure fields in the
expression language (``expressions.py``); the physical checks are ``model_checks.py``.

A model file says *structure* -- bodies, axles, wheels, castors, the ground, which of
the paper's simplifications apply -- and *numbers*.  Every number stays a symbol of
the parameter vector p: the table ``[parameters]`` names them (in the order of p), a
structure field refers to one by name or by a small expression (``"-d"``,
``"0.5 * b"``), and a plain number in a structure field becomes a parameter of its
own, named ``<object>_<field>`` (e.g. ``front_x``); a number written as a string
(``"0"``) is a constant of the structure instead.  Changing a number never needs a
regeneration; changing the structure does.

Every error names the file, the table and the field, before any derivation starts.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import ModelFileError
from .expressions import Quantity, parse_expression, tree_names
from .fields import REQUIRED, FieldSpec
from .friction import DEFAULT as DEFAULT_LAW
from .friction import PLUGINS, FrictionLaw, laws
from .friction import law as friction_law
from .schema import NAME, PARAMETER_KEYS, RULES, SCHEMA, TABLES, TableSpec
from .spec import Assumptions, Axle, Body, Castor, Drive, Friction, Ground, ModelSpec, Motor, Parameter, Wheel

_STRICT = {"finite": 0, "nonnegative": 1, "positive": 2}  # a declared parameter takes its users' strictest rule


def _number(path: Path, where: str, value: Any, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(path, where, f"must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    _check_rule(path, where, v, rule)
    return v


def _check_rule(path: Path, where: str, v: float, rule: str, what: str = "") -> None:
    if not math.isfinite(v):
        raise ModelFileError(path, where, f"must be finite, got {v!r}{what}")
    if rule == "positive" and v <= 0.0:
        raise ModelFileError(path, where, f"must be > 0 (non-physical value {v!r}{what})")
    if rule == "nonnegative" and v < 0.0:
        raise ModelFileError(path, where, f"must be >= 0 (non-physical value {v!r}{what})")


class _Reader:
    """Builds a ModelSpec from TOML data, collecting the parameters as it goes."""

    def __init__(self, path: Path, data: dict[str, Any]):
        self.path, self.data = path, data
        self.declared: dict[str, dict[str, Any]] = {}  # name -> {value, unit, meaning, source, rule, where}
        self.auto: list[Parameter] = []
        self.uses: dict[str, list[tuple[str, str, str]]] = {}  # name -> [(where, rule, unit)]
        self.expression_names: set[str] = set()  # every parameter some quantity refers to

    def fail(self, where: str, message: str) -> ModelFileError:
        return ModelFileError(self.path, where, message)

    # ---- parameters -------------------------------------------------------------------
    def read_parameters(self) -> None:
        table = self.data.get("parameters", {})
        if not isinstance(table, dict):
            raise self.fail("[parameters]", "must be a table")
        for name, entry in table.items():
            where = f"parameters.{name}"
            if not name.isidentifier() or not name.isascii():
                raise self.fail(where, f"{name!r} is not a parameter name (letters, digits and _)")
            if isinstance(entry, dict):
                unknown = sorted(set(entry) - set(PARAMETER_KEYS))
                if unknown:
                    raise self.fail(where, f"unknown key {unknown[0]!r} (expected one of {list(PARAMETER_KEYS)})")
                if "value" not in entry:
                    raise self.fail(where, "missing field 'value'")
                for key in ("unit", "meaning", "source", "rule"):
                    if key in entry and not isinstance(entry[key], str):
                        raise self.fail(f"{where}.{key}", f"must be a string, got {type(entry[key]).__name__}")
                rule = entry.get("rule", "")
                if rule and rule not in RULES:
                    raise self.fail(f"{where}.rule", f"must be one of {list(RULES)}, got {rule!r}")
                value = _number(self.path, f"{where}.value", entry["value"], "finite")
                self.declared[name] = {"value": value, "unit": entry.get("unit", ""), "rule": rule,
                                       "meaning": entry.get("meaning", ""), "source": entry.get("source", ""),
                                       "where": f"{where}.value"}
            else:
                value = _number(self.path, where, entry, "finite")
                self.declared[name] = {"value": value, "unit": "", "rule": "", "meaning": "", "source": "",
                                       "where": where}

    def quantity(self, raw: Any, where: str, owner: str, key: str, spec: FieldSpec) -> Quantity:
        """A structure field's value: a number (a parameter of its own), a parameter name or
        an expression."""
        if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
            raise self.fail(where, f"must be a number, a parameter name or an expression, got "
                                   f"{type(raw).__name__} {raw!r}")
        if isinstance(raw, str):
            tree = parse_expression(raw, where, self.path)
            for name in sorted(tree_names(tree)):
                if name not in self.declared:
                    known = ", ".join(self.declared) or "none"
                    raise self.fail(where, f"unknown parameter {name!r} (declared in [parameters]: {known})")
            self.expression_names |= tree_names(tree)
            if tree[0] == "par":
                self.uses.setdefault(tree[1], []).append((where, spec.rule, spec.unit))
            return Quantity(raw.strip(), tree)
        value = _number(self.path, where, raw, spec.rule)
        symbol = f"{owner}_{key}" if owner else key
        if symbol in self.declared or any(p.symbol == symbol for p in self.auto):
            raise self.fail(where, f"the number here would become the parameter {symbol!r}, which exists already; "
                                   f"declare it in [parameters] and refer to it by name")
        self.auto.append(Parameter(symbol, value, spec.unit, spec.rule, "model file", spec.meaning, where))
        return Quantity(symbol, ("par", symbol))

    def parameters(self) -> tuple[Parameter, ...]:
        out = []
        for name, d in self.declared.items():
            uses = self.uses.get(name, [])
            rule = d["rule"] or max((u[1] for u in uses), key=lambda r: _STRICT[r], default="finite")
            _check_rule(self.path, d["where"], d["value"], rule,
                        f"; {name} is used as {uses[0][0]}" if uses and not d["rule"] else "")
            unit = d["unit"] or next((u[2] for u in uses), "")
            meaning = d["meaning"] or (f"{uses[0][0]}" if uses else "")
            out.append(Parameter(name, d["value"], unit, rule, d["source"], meaning, f"parameters.{name}",
                                 tuple(u[0] for u in uses)))
        unused = [p.symbol for p in out if not p.used_in and not self._used_in_expression(p.symbol)]
        if unused:
            raise self.fail(f"parameters.{unused[0]}", "declared but used by no structure field (remove it, "
                                                        "or refer to it)")
        return tuple(out) + tuple(self.auto)

    def _used_in_expression(self, name: str) -> bool:
        return name in self.expression_names

    # ---- tables -------------------------------------------------------------------------
    def table(self, spec: TableSpec, raw: Any, where: str, owner: str) -> dict[str, Any]:
        if not isinstance(raw, dict):
            raise self.fail(where, "must be a table")
        known = {f.key for f in spec.fields}
        for key in raw:
            if key not in known:
                raise self.fail(f"{where}.{key}", f"unknown field (expected one of {sorted(known)})")
        out: dict[str, Any] = {}
        for f in spec.fields:
            fw = f"{where}.{f.key}"
            if f.key not in raw:
                if f.default is REQUIRED and f.kind not in ("bool",):
                    raise self.fail(fw, "missing field")
                out[f.key] = self.default(f, fw, owner)
                continue
            out[f.key] = self.value(f, raw[f.key], fw, owner)
        return out

    def default(self, f: FieldSpec, where: str, owner: str) -> Any:
        if f.kind in ("bool",):
            return bool(f.default)
        if f.kind in ("choice", "text"):
            return f.default
        if f.kind == "quantity":
            if f.default is None or f.default is False:
                return None
            # a default is a constant of the structure (a quoted number), not a parameter: the
            # file gave no number to tune
            return self.quantity(repr(float(f.default)), where, owner, where.rsplit(".", 1)[-1], f)
        return f.default

    def value(self, f: FieldSpec, raw: Any, where: str, owner: str) -> Any:
        key = where.rsplit(".", 1)[-1]
        if f.kind == "name":
            if not isinstance(raw, str) or not NAME.match(raw):
                raise self.fail(where, f"must be a lower-case identifier (letters, digits, _), got {raw!r}")
            return raw
        if f.kind == "names":
            if not isinstance(raw, list) or not raw:
                raise self.fail(where, f"must be a non-empty list of names, got {raw!r}")
            for k, item in enumerate(raw):
                if not isinstance(item, str) or not NAME.match(item):
                    raise self.fail(f"{where}[{k}]", f"must be a lower-case identifier (letters, digits, _), "
                                                     f"got {item!r}")
            if len(set(raw)) != len(raw):
                dup = next(x for x in raw if raw.count(x) > 1)
                raise self.fail(where, f"names {dup!r} twice")
            return tuple(raw)
        if f.kind == "text":
            if not isinstance(raw, str):
                raise self.fail(where, f"must be a string, got {type(raw).__name__}")
            return raw
        if f.kind == "bool":
            if not isinstance(raw, bool):
                raise self.fail(where, f"must be true or false, got {raw!r}")
            return raw
        if f.kind == "choice":
            if raw not in f.choices or not isinstance(raw, str):
                raise self.fail(where, f"must be one of {[c for c in f.choices if c]}, got {raw!r}")
            return raw
        if f.kind == "quantity":
            if raw is False:
                return None
            return self.quantity(raw, where, owner, key, f)
        if f.kind == "vector3":
            if not isinstance(raw, list) or len(raw) not in (2, 3):
                raise self.fail(where, f"must be [x, y, z] (or [x, y] with lumped_height), got {raw!r}")
            comps = [self.quantity(v, f"{where}[{i}]", owner, f"{key}_{'xyz'[i]}", f) for i, v in enumerate(raw)]
            return (comps[0], comps[1], comps[2] if len(comps) == 3 else None)
        if f.kind == "friction":
            if isinstance(raw, dict):
                return self.friction(raw, where, owner, f)
            return Friction(DEFAULT_LAW, self.quantity(raw, where, owner, "mu", f), coefficient_keys=("",))
        raise AssertionError(f.kind)  # pragma: no cover

    def friction(self, raw: dict[str, Any], where: str, owner: str, f: FieldSpec) -> Friction:
        """{ law = ..., mu (or mu_s and mu_k), the law's own fields }: its law's fields (friction/)."""
        name = raw.get("law", DEFAULT_LAW)
        known = laws()
        law = known.get(name) if isinstance(name, str) else None
        if law is None:
            raise self.fail(f"{where}.law", f"must be one of {list(known)} (a law of your own: name its module in "
                                            f"{PLUGINS}), got {name!r}")
        coefficients = ("mu", "mu_s", "mu_k") if law.static_kinetic else ("mu",)
        takes = "mu" + (" or mu_s and mu_k" if law.static_kinetic else "") + "".join(f", {k}" for k in law.keys)
        for key in sorted(set(raw) - {"law", *coefficients, *law.keys}):
            if key in ("mu_s", "mu_k"):
                raise self.fail(f"{where}.{key}", f"the {law.name} law has one coefficient mu"
                                + (" (it has no stick phase)" if law.single_mode else ""))
            owners = [other for other in known.values() if key in other.keys]
            hint = "".join(f"; {_listed(o.keys)} {'belong' if len(o.keys) > 1 else 'belongs'} to the {o.name} law"
                           for o in owners)
            raise self.fail(f"{where}.{key}", f"unknown field (law = \"{law.name}\" takes {takes}{hint})")
        if "mu" in raw and ("mu_s" in raw or "mu_k" in raw):
            key = "mu_s" if "mu_s" in raw else "mu_k"
            raise self.fail(f"{where}.{key}", "give either mu (static = kinetic) or mu_s and mu_k, not both")
        needs = ("mu_s" if law.static_kinetic and ("mu_s" in raw or "mu_k" in raw) else "mu",) + law.required
        for key in needs:
            if key not in raw:
                optional = [k for k in law.keys if k in law.defaults]
                raise self.fail(f"{where}.{key}", f"missing field (law = \"{law.name}\" needs {_listed(needs)}"
                                + (f"; {_listed(optional)} optional" if optional else "") + ")")
        fields = self.law_fields(law, raw, where, owner)
        if "mu" in raw:
            return Friction(law.name, self.quantity(raw["mu"], f"{where}.mu", owner, "mu", f), fields=fields)
        mu_s = self.quantity(raw["mu_s"], f"{where}.mu_s", owner, "mu_s", f)
        mu_k = self.quantity(raw["mu_k"], f"{where}.mu_k", owner, "mu_k", f) if "mu_k" in raw else None
        return Friction(law.name, mu_s, mu_k, fields=fields, coefficient_keys=("mu_s", "mu_k"))

    def law_fields(self, law: FrictionLaw, raw: dict[str, Any], where: str,
                   owner: str) -> tuple[tuple[str, Quantity], ...]:
        """A law's own fields in its order, an absent optional one copying the field it defaults to."""
        given = {spec.key: self.quantity(raw[spec.key], f"{where}.{spec.key}", owner, spec.key, spec)
                 for spec in law.fields if spec.key in raw}
        return tuple((key, given[key] if key in given else given[law.defaults[key]]) for key in law.keys)


def _listed(keys: tuple[str, ...] | list[str]) -> str:
    return keys[0] if len(keys) == 1 else ", ".join(keys[:-1]) + " and " + keys[-1]


def load_model(path: str | Path) -> ModelSpec:
    """Read and validate a model file.  Raises ModelFileError naming file, table and field."""
    path = Path(path)
    try:
        raw_bytes = path.read_bytes()
        text = raw_bytes.decode("utf-8")
    except OSError as exc:
        raise ModelFileError(path, "", f"cannot read model file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ModelFileError(path, "", "not a text (UTF-8) file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(path, "", f"not valid TOML: {exc}") from None
    spec = _build(path, data)
    # the states, the inputs and the wheels' torques are symbols too: a parameter of the same name
    # would merge with one of them
    taken = set(spec.state_labels) | set(spec.input_labels) | {f"T_{w.name}" for w in spec.driven}
    for prm in spec.parameters:
        if prm.symbol in taken:
            raise ModelFileError(path, prm.field, f"the name {prm.symbol!r} is taken by a state or an input of this "
                                                  f"model: rename the parameter")
    object.__setattr__(spec, "text_sha256", hashlib.sha256(raw_bytes).hexdigest())
    from .model_checks import check_physics
    check_physics(spec)
    return spec


def _build(path: Path, data: dict[str, Any]) -> ModelSpec:
    for key in data:
        if key not in TABLES:
            raise ModelFileError(path, f"[{key}]", f"unknown table (expected {list(TABLES)})")
    for t in SCHEMA:
        if t.required and t.name not in data:
            raise ModelFileError(path, f"[{'[' + t.name + ']' if t.array else t.name}]", "missing table")
        if t.name in data and t.name != "parameters":
            is_array = isinstance(data[t.name], list)
            if t.array != is_array:
                form = f"[[{t.name}]] entries (a list)" if t.array else f"one [{t.name}] table"
                raise ModelFileError(path, f"[{t.name}]", f"must be {form}")
    r = _Reader(path, data)
    r.read_parameters()

    model = r.table(TABLES["model"], data["model"], "model", "")
    assumptions = r.table(TABLES["assumptions"], data.get("assumptions", {}), "assumptions", "")
    ground = r.table(TABLES["ground"], data["ground"], "ground", "")
    if ground["slope"] is None and ground["slope_direction"] is not None:
        raise ModelFileError(path, "ground.slope_direction", "given without ground.slope")
    if ground["slope"] is not None and ground["slope_direction"] is None:
        ground["slope_direction"] = r.quantity(0.0, "ground.slope_direction", "", "slope_direction",
                                               TABLES["ground"].field("slope_direction"))
    platform = r.table(TABLES["platform"], data["platform"], "platform", "platform")

    def objects(name: str) -> list[dict[str, Any]]:
        spec = TABLES[name]
        out, seen = [], set()
        entries = data.get(name, [])
        if spec.required and not entries:
            raise ModelFileError(path, f"[[{name}]]", "needs at least one entry")
        for k, raw in enumerate(entries):
            nm = raw.get("name") if isinstance(raw, dict) else None
            where = f"{name}[{nm}]" if isinstance(nm, str) else f"{name}[{k}]"
            if not isinstance(raw, dict) or "name" not in raw:
                raise ModelFileError(path, where, "missing field 'name'")
            obj = r.table(spec, raw, where, str(raw["name"]))
            if obj["name"] in seen:
                raise ModelFileError(path, f"{where}.name", f"two {name} are named {obj['name']!r}")
            seen.add(obj["name"])
            obj["_where"] = where
            out.append(obj)
        return out

    for raw in data.get("motors", []) if isinstance(data.get("motors"), list) else []:
        # an inductance of exactly 0 is the quasi-static current (no state): taken out before it
        # could become a parameter; any other value makes the current a state (L > 0)
        if isinstance(raw, dict) and "inductance" in raw:
            ind = raw["inductance"]
            if not isinstance(ind, bool) and ind in (0, 0.0, "0", "0.0"):
                raw.pop("inductance")
    payloads = objects("payloads")
    axles = objects("axles")
    wheels = objects("wheels")
    castors = objects("castors") if not assumptions["castors_unloaded"] else []
    motors = objects("motors")
    by_wheel = {w["name"]: w for w in wheels}
    driven_by: dict[str, str] = {}
    for mo in motors:
        w = by_wheel.get(mo["wheel"])
        if w is None:
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"unknown wheel {mo['wheel']!r} (wheels: "
                                                                f"{', '.join(by_wheel)})")
        if w["drive"] == "passive":
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"wheel {mo['wheel']!r} is passive "
                                                                f"(drive = \"passive\"): a motor needs a driven wheel")
        if mo["wheel"] in driven_by:
            raise ModelFileError(path, f"{mo['_where']}.wheel", f"wheel {mo['wheel']!r} has a motor already "
                                                                f"({driven_by[mo['wheel']]!r})")
        driven_by[mo["wheel"]] = mo["name"]
    drives = objects("drives")
    in_drive: dict[str, str] = {}
    for dr in drives:
        where = f"{dr['_where']}.wheels"
        for k, wn in enumerate(dr["wheels"]):
            if wn not in by_wheel:
                raise ModelFileError(path, f"{where}[{k}]", f"unknown wheel {wn!r} (wheels: {', '.join(by_wheel)})")
            if wn in in_drive:
                raise ModelFileError(path, f"{where}[{k}]", f"wheel {wn!r} is in drive {in_drive[wn]!r} already")
            in_drive[wn] = dr["name"]
        passive = [wn for wn in dr["wheels"] if by_wheel[wn]["drive"] == "passive"]
        if len(passive) == len(dr["wheels"]):
            raise ModelFileError(path, where, f"no driven wheel on this drive ({', '.join(passive)} "
                                              f"{'is' if len(passive) == 1 else 'are'} passive): a shared drive needs "
                                              f"driven wheels (drive = \"torque\")")
        if passive:
            raise ModelFileError(path, where, f"wheel {passive[0]!r} is passive (drive = \"passive\"): every wheel "
                                              f"of a shared drive takes its input")
        with_motor = [wn for wn in dr["wheels"] if wn in driven_by]
        if with_motor and len(with_motor) != len(dr["wheels"]):
            bare = next(wn for wn in dr["wheels"] if wn not in driven_by)
            raise ModelFileError(path, where, f"wheel {with_motor[0]!r} has a motor and {bare!r} has none: a drive "
                                              f"shares one voltage among motors or one torque among wheels")
    unloaded = data.get("castors", []) if assumptions["castors_unloaded"] else []
    for k, raw in enumerate(unloaded):  # castors that take no part: checked for form, create no parameters
        where = f"castors[{raw.get('name', k) if isinstance(raw, dict) else k}]"
        if not isinstance(raw, dict):
            raise ModelFileError(path, where, "must be a table")
        for key in raw:
            if key not in {f.key for f in TABLES["castors"].fields}:
                raise ModelFileError(path, f"{where}.{key}", "unknown field")

    names: dict[str, str] = {}
    for kind, objs in (("payload", payloads), ("axle", axles), ("wheel", wheels), ("castor", castors),
                       ("motor", motors), ("drive", drives)):
        for o in objs:
            if o["name"] in names and kind != "axle" and names[o["name"]] != "axle":
                raise ModelFileError(path, f"{o['_where']}.name", f"{o['name']!r} names a {names[o['name']]} "
                                                                  f"already")
            names.setdefault(o["name"], kind)
    axle_names = [a["name"] for a in axles]
    for w in wheels:
        if w["axle"] not in axle_names:
            raise ModelFileError(path, f"{w['_where']}.axle", f"unknown axle {w['axle']!r} (axles: "
                                                              f"{', '.join(axle_names)})")
    wheel_laws = [w["friction"].law for w in wheels]
    single = [w["friction"].single_mode for w in wheels]
    if any(single) and len(set(wheel_laws)) > 1:
        odd = next(w for w in wheels if w["friction"].law != wheel_laws[0])
        first = next(law for law in wheel_laws if friction_law(law).single_mode)
        raise ModelFileError(path, f"{odd['_where']}.friction.law",
                             f"the {first} law gives a single-mode model: every wheel needs it (or none; the laws "
                             f"cannot be mixed across wheels), got {wheel_laws[0]!r} and {odd['friction'].law!r}")
    for a in axles:
        if not any(w["axle"] == a["name"] for w in wheels):
            raise ModelFileError(path, f"{a['_where']}", "no wheel turns on this axle")

    lumped = assumptions["lumped_height"]
    for b, where in [(platform, "platform")] + [(p, p["_where"]) for p in payloads]:
        if b["com"][2] is None and lumped is None:
            raise ModelFileError(path, f"{where}.com", "needs [x, y, z]: the height z of the mass centre "
                                                       "(or set assumptions.lumped_height)")
    params = r.parameters()

    def body(d: dict[str, Any], name: str) -> Body:
        return Body(name, d["mass"], d["com"], d["yaw_inertia"])

    return ModelSpec(
        path=str(path), name=_model_name(path, model["name"]), description=model["description"],
        check_against_paper=model["check_against_paper"], parameters=params,
        platform=body(platform, "platform"), payloads=tuple(body(p, p["name"]) for p in payloads),
        axles=tuple(Axle(a["name"], a["x"]) for a in axles),
        wheels=tuple(Wheel(w["name"], w["axle"], w["y"], w["radius"], w["mass"], w["spin_inertia"],
                           w["yaw_inertia"], w["drive"], w["friction"]) for w in wheels),
        castors=tuple(Castor(c["name"], c["x"], c["y"], c["rolling_resistance"], c["resistance_speed"])
                      for c in castors),
        ground=Ground(ground["gravity"], ground["slope"], ground["slope_direction"]),
        assumptions=Assumptions(assumptions["castors_unloaded"], assumptions["pitch_ignored"], lumped,
                                assumptions["no_wheel_gyroscopics"], assumptions["indeterminate_loads"]),
        motors=tuple(Motor(mo["name"], mo["wheel"], mo["torque_constant"], mo["back_emf_constant"],
                           mo["resistance"], mo["gear_ratio"], mo["efficiency"], mo["rotor_inertia"],
                           mo["inductance"])
                     for mo in motors),
        drives=tuple(Drive(dr["name"], dr["wheels"]) for dr in drives),
    )


def _model_name(path: Path, name: str | None) -> str:
    if not isinstance(name, str) or not NAME.match(name):
        raise ModelFileError(path, "model.name", f"must be a lower-case identifier (it names generated files), "
                                                 f"got {name!r}")
    return name
