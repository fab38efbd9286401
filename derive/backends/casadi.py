"""The CasADi backend: catalogue entries -> SX Functions (backends/casadi_program.py turns a
program into a graph), saved as .casadi files with their signatures."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..catalogue import Entry
from .casadi_program import program_function


@dataclass
class Built:
    entry: Entry
    function: ca.Function
    labels: dict[str, list[str]]


def build(entry: Entry) -> Built:
    if entry.function is not None:
        return Built(entry, entry.function, dict(entry.labels))
    prog = entry.program
    assert prog is not None, f"{entry.name}: an entry has a program or a function"
    extra = None
    if entry.jacobian_of is not None:
        of = entry.jacobian_of

        def make(name):
            return lambda out, sx_in: ca.jacobian(out[of], sx_in[name])
        extra = {f"df_d{k}": make(k) for k in entry.jacobian_inputs}
    f = program_function(prog, entry.name, list(entry.outputs), extra)
    labels = {o: prog.output_labels[o] for o in entry.outputs}
    for o in extra or {}:
        labels[o] = []
    return Built(entry, f, labels)


def saved_bytes(f: ca.Function) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{f.name()}.casadi"
        f.save(str(path))
        return path.read_bytes()


def signature(f: ca.Function, labels: dict) -> dict:
    ins = [{"name": f.name_in(i), "rows": f.size1_in(i), "cols": f.size2_in(i)} for i in range(f.n_in())]
    outs = [{"name": f.name_out(i), "rows": f.size1_out(i), "cols": f.size2_out(i),
             "labels": labels.get(f.name_out(i), [])} for i in range(f.n_out())]
    return {"inputs": ins, "outputs": outs}


def runtime_signature(entry: Entry, built: dict[str, Built]) -> dict:
    """The signature of a function the runtime builds (catalogue.RUNTIME), from the
    generated functions it is built from: a view's outputs are those of its source; a
    structured Jacobian takes the mode's rhs inputs and gives one block per input."""
    recipe = entry.recipe or {}
    if recipe.get("kind") == "view":
        sig = signature(built[recipe["of"]].function, built[recipe["of"]].labels)
        by_name = {o["name"]: o for o in sig["outputs"]}
        return {"inputs": sig["inputs"], "outputs": [by_name[o] for o in recipe["outputs"]]}
    if recipe.get("kind") == "structured_jacobian":
        rhs = built[f"{recipe['mode']}_rhs"].function
        ins = signature(rhs, {})["inputs"]
        nx = rhs.size1_out(0)
        outs = [{"name": f"df_d{i['name']}", "rows": nx, "cols": i["rows"], "labels": []}
                for i in ins if i["name"] in entry.jacobian_inputs]
        return {"inputs": ins, "outputs": outs}
    # a bug: derive/catalogue.py names a recipe kind this function does not build (no model file reaches it)
    raise ValueError(f"{entry.name}: unknown recipe {recipe!r}")
