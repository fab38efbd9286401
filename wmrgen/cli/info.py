"""`wmrgen info`: the generated models, or one model's states, inputs, parameters and modes."""

from __future__ import annotations

import argparse

from ..locate import generated_dir


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="list the generated models, or describe one (--model)",
                       description="Without --model: the shipped generated models.  With --model NAME or a "
                       "model folder: its model file, structure, states, inputs, parameters and modes.")
    p.add_argument("--model", metavar="NAME|DIR", help="a shipped model name or a generated model folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..model import Model, available_models
    if not args.model:
        base = generated_dir()
        names = available_models()
        print(f"generated models in {base}:")
        for name in names:
            m = Model(name)
            print(f"  {name:16s} {m.manifest['model'].get('description', '')}")
        print("`wmrgen info --model NAME` describes one; `wmrgen derive --model FILE --out DIR` derives your own")
        return 0
    m = Model(args.model)
    rec = m.manifest["model"]
    print(f"model {m.name}: {rec.get('description', '')}")
    print(f"  folder     {m.folder}")
    print(f"  model file {m.model_file_path or rec.get('file')} (structure {rec.get('structure_hash')})")
    print(f"  derived by wmrgen {m.manifest.get('wmrgen')} with SymPy {m.manifest.get('sympy')}, "
          f"CasADi {m.manifest.get('casadi')}")
    print(f"  state x ({len(m.state_labels)}): {', '.join(m.state_labels)}")
    print(f"  input u ({len(m.input_labels)}): "
          + ", ".join(f"{n} [{unit}]" for n, unit in zip(m.input_labels, m.input_units)))
    structure = rec.get("structure", {})
    for line in _structure_lines(structure):
        print(f"  {line}")
    print(f"  parameters p ({len(m.info)}):")
    for i in m.info:
        print(f"    {i.symbol:10s} = {i.value:<12.6g} {i.unit:8s} {i.meaning}")
    diag = m.diagnostics()
    if diag:
        print("  diagnostics at these parameters (reported, not refused):")
        for label, value, holds, what in diag:
            print(f"    {label:14s} = {value:<12.6g} {'holds' if holds else 'fails: ' + what}")
    print(f"  contact modes ({len(m.modes)}):")
    for mode, spec in m.manifest["modes"].items():
        print(f"    {mode:8s} {spec.get('doc', '')}")
    print(f"  {len(m.manifest['functions'])} CasADi functions in {m.folder / 'casadi'}; "
          f"C code in {m.folder / 'c'}")
    return 0


def _friction_text(f) -> str:
    if not isinstance(f, dict):
        return f"coulomb mu = {f}"
    fields = ", ".join(f"{k} = {v}" for k, v in f.items() if k != "law" and v is not None)
    return f"{f.get('law', 'coulomb')} {fields}"


def _structure_lines(structure: dict) -> list[str]:
    """The wheels (axle, drive, friction law), castors, motors and shared drives of the
    manifest's structure record."""
    out = []
    motors = {mo["wheel"]: mo["name"] for mo in structure.get("motors", [])}
    drives = {w: d["name"] for d in structure.get("drives", []) for w in d["wheels"]}
    wheels = structure.get("wheels", [])
    if wheels:
        out.append(f"wheels ({len(wheels)}):")
        for w in wheels:
            drive = w.get("drive", "torque")
            if drive != "passive":
                drive = f"motor {motors[w['name']]}" if w["name"] in motors else "torque"
                if w["name"] in drives:
                    drive += f" (shared drive {drives[w['name']]})"
            out.append(f"  {w['name']:8s} axle {w.get('axle')}, y = {w.get('y')}, {drive}, "
                       f"friction {_friction_text(w.get('friction'))}")
    for c in structure.get("castors", []):
        out.append(f"castor {c['name']}: x = {c.get('x')}, rolling resistance {c.get('rolling_resistance')}")
    for mo in structure.get("motors", []):
        out.append(f"motor {mo['name']} on wheel {mo['wheel']}: k_t = {mo.get('torque_constant')}, "
                   f"k_e = {mo.get('back_emf_constant')}, R = {mo.get('resistance')}, "
                   f"n = {mo.get('gear_ratio')}, eta = {mo.get('efficiency')}, J_r = {mo.get('rotor_inertia')}, "
                   + (f"L = {mo['inductance']} (current i_{mo['name']} a state)" if mo.get("inductance")
                      else "quasi-static current"))
    return out
