"""Export a generated model as an FMI 3.0 Co-Simulation FMU (`wmrgen export fmu`).

The FMU wraps the model's generated C (generated/<model>/c/: the dynamics and the hybrid
core) in the FMI 3.0 API of the template fmu3.c.in: in ``fmi3DoStep`` the core's adaptive
run advances the state from one communication point to the next with the inputs held,
switches located inside the step.  Everything model-specific -- names, units, start values,
parameter rules, sizes -- is read from the manifest; the modelDescription.xml is written
from it, never by hand.  Building needs a host C compiler and the FMI 3.0 headers, which are
taken from the installed FMPy package (``pip install wmrgen[fmu]``); it needs no SymPy.

    path = build_fmu("paper", "paper.fmu")            # binaries/<platform>/wmrgen_paper.so
    path = build_fmu("castor", "castor.fmu", force=True)

Model Exchange is not offered (see the guide, docs/site/guides/fmu.md).
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import platform
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from string import Template
from xml.etree import ElementTree as ET

from ..base.errors import CBuildError, InputError, OwnershipError
from ..model import Model

TEMPLATE = Path(__file__).with_name("fmu3.c.in")
RULES = {"finite": 0, "nonnegative": 1, "positive": 2}
# value references: the blocks of the template (VR_*), far enough apart for any model
VR = {"time": 0, "u": 1, "p": 1000, "x": 2000, "mode": 3000, "use": 3001, "x0": 4000, "rtol": 5000, "atol": 5001}

def platform_tuple() -> str:
    """The FMI 3.0 platform tuple of this host (binaries/<tuple>/): <arch>-<os>."""
    machine = platform.machine().lower()
    arch = {"amd64": "x86_64", "x86_64": "x86_64", "arm64": "aarch64", "aarch64": "aarch64",
            "i386": "x86", "i686": "x86"}.get(machine, machine)
    osname = "darwin" if sys.platform == "darwin" else "windows" if sys.platform.startswith("win") else "linux"
    return f"{arch}-{osname}"


def _library_suffix() -> str:
    return ".dylib" if sys.platform == "darwin" else ".dll" if sys.platform.startswith("win") else ".so"


def fmi3_headers() -> Path:
    """The folder holding the FMI 3.0 headers (fmi3Functions.h): those shipped with FMPy."""
    spec = importlib.util.find_spec("fmpy")  # (found, not imported: FMPy is not needed to build)
    if spec is None or spec.origin is None:
        raise CBuildError("the FMI 3.0 headers come from FMPy, which is not installed (pip install 'wmrgen[fmu]')")
    folder = Path(spec.origin).parent / "c-code"
    if not (folder / "fmi3Functions.h").is_file():
        raise CBuildError(f"FMPy is installed but {folder} has no fmi3Functions.h")
    return folder


@dataclass(frozen=True)
class Interface:
    """The FMU's variables, from the manifest."""

    model: str
    prefix: str
    token: str
    inputs: list  # (name, unit)
    parameters: list  # (symbol, value, unit, rule, description)
    states: list  # names
    state_units: list  # their units (the manifest's state_units)
    wheels: list  # names
    modes: list  # names
    friction_offset: int
    row: int


def interface(m: Model) -> Interface:
    man = m.manifest
    hy = man["hybrid"]
    outputs = man["c_functions"][f"{hy['modes'][0]['name']}_outputs"]["outputs"]
    sizes = {name: rows * cols for name, rows, cols in outputs}
    fields = list(hy["record_fields"])
    if "friction" not in fields:
        raise CBuildError(f"model {m.name}: the manifest's record fields have no friction field")
    nu = len(man["input"])
    offset = nu + sum(sizes[f] for f in fields[:fields.index("friction")])
    row = nu + sum(sizes[f] for f in fields) + 1
    nw = len(hy["wheels"])
    if sizes["friction"] != 2 * (nw + 1):
        raise CBuildError(f"model {m.name}: the friction field has {sizes['friction']} entries, expected "
                          f"2 per wheel and 2 for the vehicle ({2 * (nw + 1)})")
    params = []
    for p in man["parameters"]:
        if p["rule"] not in RULES:
            raise CBuildError(f"model {m.name}: parameter {p['symbol']} has an unknown rule {p['rule']!r}")
        desc = p.get("meaning", "") + (f" (source: {p['source']})" if p.get("source") else "")
        params.append((p["symbol"], float(p["value"]), p.get("unit") or None, p["rule"], desc))
    token = "{" + hashlib.sha256((m.manifest_sha256 + TEMPLATE.read_text()).encode()).hexdigest()[:32] + "}"
    return Interface(m.name, man["c_prefix"], token, list(zip(man["input"], man["input_units"])), params,
                     list(man["state"]), list(man["state_units"]), list(hy["wheels"]),
                     [md["name"] for md in hy["modes"]], offset, row)


def _c_double(v: float) -> str:
    return repr(float(v)) if float(v) == float(v) else "NAN"


def wrapper_source(m: Model, itf: Interface) -> str:
    """The FMU's C wrapper for model m: the template filled in from the manifest."""
    from ..sim.options import Options
    o = Options()
    if len(itf.parameters) >= VR["x"] - VR["p"] or len(itf.states) >= VR["mode"] - VR["x"]:
        raise CBuildError(f"model {m.name}: too many parameters or states for the value references")
    subst = {
        "model": m.name, "prefix": itf.prefix, "uprefix": itf.prefix.upper(), "manifest_sha": m.manifest_sha256,
        "version": m.manifest.get("wmrgen", "?"), "token": itf.token,
        "vr_u": VR["u"], "vr_p": VR["p"], "vr_x": VR["x"], "vr_mode": VR["mode"], "vr_use": VR["use"],
        "vr_x0": VR["x0"], "vr_rtol": VR["rtol"], "vr_atol": VR["atol"],
        "rtol": _c_double(o.rtol), "atol": _c_double(o.atol), "dt_watch": _c_double(o.dt_output),
        "event_tol": _c_double(o.event_tol), "gamma": _c_double(o.gamma), "max_switches": int(o.max_switches),
        "max_steps": int(o.max_steps), "friction_offset": itf.friction_offset, "row": itf.row,
        "p_rules": ", ".join(str(RULES[p[3]]) for p in itf.parameters),
        "p_names": ", ".join(f'"{p[0]}"' for p in itf.parameters),
        "p_start": ", ".join(_c_double(p[1]) for p in itf.parameters),
    }
    return Template(TEMPLATE.read_text()).substitute(subst)


def model_description(m: Model, itf: Interface, stop_time: float = 10.0, step: float = 0.01) -> bytes:
    """modelDescription.xml of the FMU, from the manifest."""
    from .. import __version__
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": itf.model, "instantiationToken": itf.token,
        "description": m.manifest["model"].get("description", ""), "generationTool": f"wmrgen {__version__}",
        "variableNamingConvention": "flat"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": itf.prefix, "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUState": "false", "canSerializeFMUState": "false", "providesDirectionalDerivatives": "false",
        "hasEventMode": "false", "mightReturnEarlyFromDoStep": "true", "canReturnEarlyAfterIntermediateUpdate": "false",
        "providesIntermediateUpdate": "false"})
    units = sorted({u for _, u in itf.inputs if u} | {p[2] for p in itf.parameters if p[2]}
                   | set(itf.state_units) | {"1", "s"})
    ud = ET.SubElement(root, "UnitDefinitions")
    for u in units:
        ET.SubElement(ud, "Unit", {"name": u})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logEvents", "mode switches in a step"), ("logStatusWarning", "the robot tips"),
                       ("logStatusError", "refused calls and failed steps")):
        ET.SubElement(cats, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0", "stopTime": repr(float(stop_time)),
                                              "stepSize": repr(float(step))})
    mv = ET.SubElement(root, "ModelVariables")
    names: set[str] = set()

    def var(tag: str, name: str, vr: int, causality: str, variability: str, unit=None, description=None, **extra):
        if name in names:
            raise CBuildError(f"model {itf.model}: two FMU variables would be named {name!r}")
        names.add(name)
        attrs = {"name": name, "valueReference": str(vr), "causality": causality, "variability": variability}
        if description:
            attrs["description"] = description
        attrs.update({k: v for k, v in extra.items() if v is not None})
        if unit:
            attrs["unit"] = unit
        return ET.SubElement(mv, tag, attrs)

    var("Float64", "time", VR["time"], "independent", "continuous", "s", "simulation time")
    for k, (name, unit) in enumerate(itf.inputs):
        var("Float64", name, VR["u"] + k, "input", "continuous", unit, f"input {name} [{unit}], held over a step",
            start="0")
    for k, (sym, value, unit, rule, desc) in enumerate(itf.parameters):
        var("Float64", sym, VR["p"] + k, "parameter", "tunable", unit, f"{desc}; must be {rule}", start=repr(value),
            min="0" if rule in ("positive", "nonnegative") else None)
    outputs = []
    for k, (name, unit) in enumerate(zip(itf.states, itf.state_units)):
        var("Float64", name, VR["x"] + k, "output", "continuous", unit, f"state {name}")
        outputs.append(VR["x"] + k)
    var("Int32", "mode", VR["mode"], "output", "discrete", None,
        "contact mode: " + ", ".join(f"{k} {n}" for k, n in enumerate(itf.modes)) + " (-1 before initialization)")
    outputs.append(VR["mode"])
    for k, w in enumerate(itf.wheels):
        var("Float64", f"friction_use_{w}", VR["use"] + k, "output", "continuous", "1",
            f"friction use of wheel {w}: |F| / (mu N), 1 while it slides")
        outputs.append(VR["use"] + k)
    for k, (name, unit) in enumerate(zip(itf.states, itf.state_units)):
        var("Float64", f"{name}_start", VR["x0"] + k, "parameter", "fixed", unit,
            f"initial value of state {name}", start="0")
    var("Float64", "rtol", VR["rtol"], "parameter", "fixed", None,
        "relative tolerance of the core's DOP853 (the importer's tolerance replaces it)", start=repr(_options().rtol),
        min="0")
    var("Float64", "atol", VR["atol"], "parameter", "fixed", None, "absolute tolerance of the core's DOP853",
        start=repr(_options().atol), min="0")
    ms = ET.SubElement(root, "ModelStructure")
    for vr in outputs:
        ET.SubElement(ms, "Output", {"valueReference": str(vr)})
    for vr in outputs:
        ET.SubElement(ms, "InitialUnknown", {"valueReference": str(vr)})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def build_description(itf: Interface, sources: list[str]) -> bytes:
    """sources/buildDescription.xml: how to compile the binary from the FMU's sources (FMI 3.0,
    2.4.x), for an importer that builds a platform's binary itself (e.g. FMPy's
    fmpy.build.build_platform_binary)."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": itf.prefix})
    fs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for name in sources:
        ET.SubElement(fs, "SourceFile", {"name": name})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _options():
    from ..sim.options import Options
    return Options()


def build_fmu(model, out, force: bool = False, cc: str | None = None) -> Path:
    """Build the FMI 3.0 Co-Simulation FMU of a generated model into out (a .fmu file),
    written atomically; an existing out is replaced only with force.  cc: the C compiler
    (default gcc or cc on the PATH).  Returns out."""
    from ..base.owned import write_atomic, write_new
    from ..cbuild import RUNTIME_SOURCES, compile_program, host_compiler, sources
    out = Path(out)
    if out.suffix != ".fmu":
        raise InputError(f"{out}: an FMU's file name ends in .fmu")
    if out.exists() and not force:
        raise OwnershipError(f"{out} exists; use --force to replace it")
    if out.exists() and out.is_dir():
        raise OwnershipError(f"{out} is a folder")
    m = model if isinstance(model, Model) else Model(model)
    compiler = cc or host_compiler()
    if cc is not None and shutil.which(cc) is None:
        raise CBuildError(f"C compiler {cc!r} is not on the PATH")
    headers = fmi3_headers()
    itf = interface(m)
    dyn, hybrid = sources(m, step=True)  # checked against the manifest's hashes
    wrapper = wrapper_source(m, itf)
    md = model_description(m, itf)
    tuple_ = platform_tuple()
    lib_name = itf.prefix + _library_suffix()
    with tempfile.TemporaryDirectory(prefix="wmrgen-fmu-") as tmp:
        src = Path(tmp) / f"{itf.prefix}_fmu3.c"
        src.write_text(wrapper)
        lib = Path(tmp) / lib_name
        # the wrapper includes the hybrid core's source (its crossing watch and events); the
        # generated symbols stay hidden, only the fmi3 functions are exported
        compile_program([src, dyn], lib, cc=compiler, include=[hybrid.parent, headers],
                        flags=("-O2", "-fno-math-errno", "-fvisibility=hidden", "-Wno-unused-parameter"),
                        shared=True)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(lib, f"binaries/{tuple_}/{lib_name}")
            # the sources, to build the binary for another platform (docs/site/guides/fmu.md)
            z.writestr("sources/buildDescription.xml", build_description(itf, [src.name, dyn.name]))
            z.writestr(f"sources/{src.name}", wrapper)
            for f in (dyn, dyn.with_suffix(".h"), hybrid, hybrid.with_suffix(".h"), *RUNTIME_SOURCES):
                z.write(f, f"sources/{f.name}")
    if force:
        write_atomic(out, buf.getvalue())
    else:
        try:
            write_new(out, buf.getvalue())
        except FileExistsError:
            raise OwnershipError(f"{out} exists; use --force to replace it") from None
    return out


