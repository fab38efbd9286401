"""The manifest of a model folder: what was derived from which model file, by which
versions, every function with its signature and SHA-256, the C functions, the modes,
and every file the pipeline wrote (which is what it owns; derive/tree.py)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from wmrgen.base.conditions import parameter_conditions
from wmrgen.base.owned import sha256
from wmrgen.base.spec import ModelSpec
from wmrgen.base.version import __version__ as WMRGEN_VERSION

from .catalogue import core_rhs
from .contacts.kernels import structured_table
from .contacts.modes import held_rows, wheel_rows
from .derivation import Derivation
from .versions import PINNED


def relative_model_path(spec: ModelSpec, out_root: Path | None) -> str:
    """The model file as seen from <out_root>/<model>/ (posix, relative)."""
    folder = Path(out_root) if out_root is not None else Path(__file__).resolve().parent.parent / "generated"
    folder = (folder / spec.name).resolve()
    return Path(os.path.relpath(Path(spec.path).resolve(), folder)).as_posix()


def manifest(d: Derivation, files: dict[str, bytes], functions: dict, op_counts: dict, c_signatures: dict,
             out_root: Path | None, hybrid=None) -> bytes:
    spec = d.spec
    model_text = Path(spec.path).read_bytes()
    data = {
        "generator": "wmrgen derive", "wmrgen": WMRGEN_VERSION, "sympy": PINNED["sympy"], "casadi": PINNED["casadi"],
        "model": {"name": spec.name, "description": spec.description, "file": spec.source_name,
                  "path": relative_model_path(spec, out_root),
                  "file_sha256": hashlib.sha256(model_text).hexdigest(), "structure": spec.structure(),
                  "structure_hash": spec.structure_hash()},
        "parameters": [p.as_dict() for p in spec.parameters],
        "state": list(spec.state_labels), "state_units": list(spec.state_units), "input": list(spec.input_labels),
        "input_units": list(spec.input_units),
        "wheels": [w.name for w in spec.wheels], "contact_rows": wheel_rows(spec),
        "modes": {m.name: {"doc": m.doc, "rolling": list(m.rolling), "sliding": list(m.sliding),
                           "held_rows": held_rows(spec, m), "lateral_slides": not m.rolling} for m in d.modes},
        "hybrid": hybrid.as_dict() if hybrid is not None else None,
        # what parameters and modes are for, so that no reader parses names: the friction
        # coefficients (ModelSpec.friction_coefficients), the mode in which every wheel rolls
        # (null for a single-mode law, whose wheels always slide), and the parameter conditions
        # the model generates (functions of those names; each a refusal: base/conditions.py, a
        # friction law's own among them, so the runtime needs no law to check them)
        "roles": {"friction": spec.friction_coefficients(),
                  "all_roll": next((m.name for m in d.modes if not m.sliding), None),
                  "conditions": {name: {"strict": strict, "fails": what}
                                 for name, (strict, what) in parameter_conditions().items()
                                 if name in d.programs["parameter_check"].outputs}},
        # every mode as data for the structured kernel's numeric solve (contacts/kernels.py)
        # and how the C core evaluates a mode's right-hand side (catalogue.core_rhs)
        "structured": {**structured_table(d.mech, d.modes, d.programs["kernel"]), "core_rhs": core_rhs(d)},
        "functions": functions, "op_counts": op_counts,
        "c_files": sorted(k for k in files if k.startswith("c/")),
        "c_prefix": f"wmrgen_{spec.name}", "c_functions": c_signatures,
        "paper_discrepancies": d.check.discrepancies if d.check is not None else None,
        # every file of the model folder the pipeline wrote (what it owns, see derive/tree.py)
        "files": {rel: sha256(b) for rel, b in sorted(files.items())},
    }
    return (json.dumps(data, indent=1) + "\n").encode()
