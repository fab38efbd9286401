"""What is emitted for a model: a declarative list of functions, each from one program.

Each entry names a function, the program and outputs it is built from, extra outputs
built by CasADi itself (Jacobians by automatic differentiation), its documentation,
and the targets it goes to.  The backends (backends/casadi.py, backends/c/) render
the entries; the manifest records them.  Nothing here knows CasADi's or C's syntax.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from wmrgen.base.conditions import parameter_conditions

from .contacts.kernels import KERNEL_OUTPUTS
from .derivation import Derivation
from .program import Program

CASADI, C = "casadi", "c"
# Built by the runtime from other generated functions (wmrgen/model.py, wmrgen/structured.py):
# recorded in the manifest with its recipe and signature, never written as a file.  A mode's
# Jacobians come from the kernel through the numeric solve (automatic differentiation), and
# the subsets of a mode's outputs are views of <mode>_outputs: neither costs a file per mode.
RUNTIME = "runtime"


@dataclass(frozen=True)
class Entry:
    name: str
    program: Program | None  # None: a function built from other functions (hybrid/functions.py)
    outputs: tuple[str, ...]  # program outputs, in order
    doc: str
    targets: frozenset = frozenset({CASADI, C})
    jacobian_of: str | None = None  # d(output)/d(input) for these inputs, by AD
    jacobian_inputs: tuple[str, ...] = ()
    inputs: tuple[str, ...] | None = None  # a subset of the program's inputs (default: all)
    labels: dict = field(default_factory=dict)
    function: ca.Function | None = None  # a prebuilt function (program None)
    recipe: dict | None = None  # target RUNTIME: how the runtime builds it (see RUNTIME)


# How the C core evaluates a contact mode's right-hand side (derive/backends/c/hybrid.py), the one
# rule: by the mode's closed form while a model has at most CLOSED_FORM_CORE_MODES modes (a
# two-wheel robot's four: smaller and faster than the generic solve -- on the Cortex-M4F at -Os the
# paper model's four closed forms are 2.8 KB of code, the kernel and the solve 4.3 KB, and on the
# host the solve takes 1.1-1.7x a closed form's time); beyond, "structured": the kernel and the
# runtime's solve (wmrgen/csrc/wm_structured.c), and the modes' closed forms are CasADi functions
# only (the routes in Python and the test oracle), so the C no longer grows with 2^wheels.
CLOSED_FORM_CORE_MODES = 4


def core_rhs(d: Derivation) -> str:
    """"closed_form" or "structured" (see CLOSED_FORM_CORE_MODES)."""
    return "closed_form" if len(d.mode_names) <= CLOSED_FORM_CORE_MODES else "structured"


def catalogue(d: Derivation) -> list[Entry]:
    out: list[Entry] = []
    for m in [*d.mode_names, "slip_smooth"]:
        prog = d.programs[m]
        doc = d.programs[m].doc
        smooth = m == "slip_smooth"
        jac_inputs = ("x", "u", "p", "eps") if smooth else ("x", "u", "p")
        # (a structured core's modes: their closed forms in CasADi only; the smooth variant, one
        # mode for optimal control and embedded use, keeps its C)
        per_mode = frozenset({CASADI, C}) if smooth or core_rhs(d) == "closed_form" else frozenset({CASADI})
        out.append(Entry(f"{m}_rhs", prog, ("xdot",), f"explicit ODE xdot = f(x, u, p) of mode {m}: {doc}",
                         per_mode))
        if not smooth:
            out.append(Entry(f"{m}_rhs_power", prog, ("xdot", "power"),
                             f"xdot of mode {m} with the power of the torques and of the ground forces (the work "
                             f"integrals of a simulation)", per_mode))
        if smooth:
            out.append(Entry(f"{m}_jacobian", prog, (), f"Jacobians of {m}_rhs by CasADi automatic differentiation",
                             jacobian_of="xdot", jacobian_inputs=jac_inputs))
        else:
            out.append(Entry(f"{m}_jacobian", prog, (), f"Jacobians of {m}_rhs: automatic differentiation "
                             f"through the structured kernel and the mode's numeric solve (wmrgen/structured.py)",
                             frozenset({RUNTIME}), jacobian_of="xdot", jacobian_inputs=jac_inputs,
                             recipe={"kind": "structured_jacobian", "mode": m}))
        out.append(Entry(f"{m}_outputs", prog, tuple(o for o in prog.outputs if o != "xdot"),
                         f"forces, loads, slip velocities, switching functions and power in mode {m}"))
        imp = d.implicit[m]
        z = ", z" if "z" in imp.inputs else ""
        out.append(Entry(f"{m}_implicit", imp, ("residual",),
                         f"implicit residual of mode {m}: residual(xdot, x, u{z}, p) = 0", per_mode))
        if smooth:
            continue
        views = [("traction", ("traction", "contact_force"), "ground forces"), ("normal_loads", ("normal_load",),
                 "normal loads"), ("switching", ("guard", "friction"), "switching functions"),
                 ("power", ("power",), "power of torques and ground forces")]
        if "constraint_force" in prog.outputs:
            views.append(("constraint_forces", ("constraint_force",), "constraint forces of the rolling contacts"))
        for suffix, outputs, what in views:
            out.append(Entry(f"{m}_{suffix}", prog, outputs, f"{what} in mode {m} (a view of {m}_outputs)",
                             frozenset({RUNTIME}), recipe={"kind": "view", "of": f"{m}_outputs",
                                                           "outputs": list(outputs)}))
    # slip velocities depend on the state only (the same in every mode): inputs (x, p)
    sv = d.programs["slip"].pruned(["slip_velocity"])
    sv.inputs = {"x": sv.inputs["x"], "p": sv.inputs["p"]}
    out.append(Entry("slip_velocities", sv, ("slip_velocity",), "slip velocities (eqs. 19-21) of a state"))
    out.append(Entry("energy", d.programs["energy"], ("kinetic_energy",), "kinetic energy T(x, p)"))
    out.append(Entry("potential_energy", d.programs["potential_energy"], ("potential_energy",),
                     "potential energy of gravity V(x, p) (constant on level ground)"))
    out.append(Entry("kinematics", d.programs["kinematics"], ("mass_matrix", "contact_jacobian"),
                     "mass matrix M(q) and contact Jacobian A(q) over v"))
    kern = d.programs["kernel"]
    out.append(Entry("kernel", kern, tuple(o for o in KERNEL_OUTPUTS if o in kern.outputs),
                     "the structured kernel every mode shares: forces, balance, row velocities, friction directions "
                     "and the other pieces of the mode's linear system that depend on the state (contacts/kernels.py)"))
    consts = d.programs["kernel_constants"]
    out.append(Entry("kernel_constants", consts, tuple(o for o in KERNEL_OUTPUTS if o in consts.outputs),
                     "the structured kernel's matrices that depend on the parameters only, once per parameter set "
                     "(contacts/kernels.py)"))
    out.append(Entry("velocity_reset", d.programs["velocity_reset"], ("x_new", "impulse"),
                     "mass-metric velocity reset at a mode switch: selected contact rows get the target slip velocity"))
    out.append(Entry("parameter_check", d.programs["parameter_check"], ("margin",),
                     "conditions on the parameters, each > 0 when it holds (contacts/conditions.py)",
                     frozenset({CASADI})))
    for name, (strict, _) in parameter_conditions().items():  # the other conditions a model has
        if name != "margin" and name in d.programs["parameter_check"].outputs:
            out.append(Entry(name, d.programs["parameter_check"], (name,),
                             d.programs["parameter_check"].output_docs[name]
                             + (" (each > 0 when it holds" if strict else " (each >= 0 when it holds")
                             + "; contacts/conditions.py)", frozenset({CASADI})))
    for key, prog in d.descriptors.items():
        out.append(Entry(f"{key}_descriptor", prog, tuple(prog.outputs), prog.doc, frozenset({CASADI})))
    return out


HYBRID_DOC = {
    "crossing": "dimensionless crossing values of the exit and tip guards of mode {m} (derive/hybrid/spec.py), "
                "positive while the mode holds",
    "crossing_post": "the crossing values and wheel forces of {m}_crossing from the mode's normal loads N (per "
                     "contact) and row forces Lambda (per row, held and free: the structured solve's normal_load and "
                     "contact_force, wmrgen/structured.py) given as inputs instead of solved",
}


def hybrid_entries(d: Derivation, hs, built: dict) -> list[Entry]:
    """The hybrid automaton's functions (derive/hybrid/functions.py), built from the
    functions already built for the other entries."""
    from .hybrid.functions import crossing_functions, first_crossing_function, select_function
    cross = crossing_functions(d, hs)
    out = []
    for m in hs.modes:
        for kind in ("crossing", "crossing_post"):
            f = cross[f"{m.name}_{kind}"]
            labels = {f.name_out(0): [c.label for c in m.crossings],
                      f.name_out(1): [f"F_{k}{w}" for w in hs.wheels for k in ("Lo", "La")]}
            out.append(Entry(f.name(), None, (f.name_out(0), f.name_out(1)), HYBRID_DOC[kind].format(m=m.name),
                             labels=labels, function=f))
    first = first_crossing_function(hs)
    out.append(Entry("first_crossing", None, ("value", "index"),
                     "the smallest armed crossing value of a mode (or a slip's passage near zero) and its index "
                     "(values within tie of it: the first in the mode's order); index -1: none armed",
                     labels={"value": ["value"], "index": ["index"]}, function=first))
    fns = {k: b.function for k, b in built.items()}
    fns.update(cross)
    sel = select_function(d, hs, fns)
    out.append(Entry("select", None, ("mode", "x_new", "score", "tip"),
                     "the contact mode to continue in at a switching point and the state after its reset "
                     "(derive/hybrid/functions.py); mode -1: no mode is consistent, and then tip = the mode it "
                     "would take if its loads were not required (the robot tips there), else -1",
                     labels={"mode": ["mode index"], "x_new": list(d.spec.state_labels), "score": ["score"],
                             "tip": ["tip mode"]},
                     function=sel))
    return out
