"""Model files: the paper's robot and its variants load; bad model files are refused
before any derivation, naming the file, the table and the field; the reference is
written from the schema."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from wmrgen.base.errors import ModelFileError
from wmrgen.base.model_checks import static_loads
from wmrgen.base.reader import load_model
from wmrgen.base.schema import SCHEMA, reference_markdown

ROOT = Path(__file__).resolve().parent.parent
PAPER = (ROOT / "models" / "paper.toml").read_text()


def write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def refused(tmp_path, text) -> ModelFileError:
    path = write(tmp_path, text)
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    assert str(path) in str(info.value), "the error must name the file"
    return info.value


# A small full-physics robot: two driven wheels, a loaded castor, the pitch balance.
FULL = """
[model]
name = "full"
description = "test robot"

[parameters]
g = 9.8

[ground]
gravity = "g"

[platform]
mass = 30.0
com = [0.1, 0.0, 0.2]
yaw_inertia = 2.0

[[axles]]
name = "rear"
x = -0.1

[[wheels]]
name = "r"
axle = "rear"
y = -0.2
radius = 0.1
mass = 1.0
spin_inertia = 0.05
yaw_inertia = 0.03
friction = 0.7

[[wheels]]
name = "l"
axle = "rear"
y = 0.2
radius = 0.1
mass = 1.0
spin_inertia = 0.05
yaw_inertia = 0.03
friction = 0.7

[[castors]]
name = "front"
x = 0.4
"""


def test_paper_model_loads_with_its_defaults():
    spec = load_model(ROOT / "models" / "paper.toml")
    d = spec.defaults
    assert spec.name == "paper" and spec.check_against_paper
    assert spec.symbols == ("m_p", "I_p", "Delta", "m_w", "I_w", "I_m", "r", "mu", "b", "d", "h", "g")
    assert d["m_p"] == 34.648 and d["m_w"] == 1.556 and d["r"] == 0.096 and d["b"] == 0.207
    # I_p is solved from the paper's I = 5.716 (eq. 9); it must reproduce that I.
    I = d["I_p"] + d["m_p"] * d["Delta"] ** 2 + 2 * d["m_w"] * (d["b"] ** 2 + d["d"] ** 2) + 2 * d["I_m"]
    assert I == pytest.approx(5.716, abs=1e-9)
    not_from_paper = [p.symbol for p in spec.parameters if p.source.startswith("NOT IN PAPER")]
    assert sorted(not_from_paper) == ["I_p", "h"]
    assert spec.state_labels == ("x_c", "y_c", "phi", "theta_r", "theta_l", "rho_r", "rho_l", "zeta",
                                 "xdot_c", "ydot_c", "phidot", "thetadot_r", "thetadot_l")
    assert spec.input_labels == ("T_r", "T_l")
    # the paper's assumptions are named, and the castor takes no part
    a = spec.assumptions
    assert a.castors_unloaded and a.pitch_ignored and a.lumped_height.text == "h" and a.no_wheel_gyroscopics
    assert spec.loaded_castors == () and len(spec.castors) == 0
    # rules come from the fields that use a parameter: a radius is positive, a position finite
    rules = {p.symbol: p.rule for p in spec.parameters}
    assert rules["r"] == "positive" and rules["mu"] == "nonnegative" and rules["d"] == "finite"


def test_variant_has_per_wheel_parameters():
    spec = load_model(ROOT / "models" / "unequal_wheels.toml")
    assert "r_r" in spec.symbols and "r_l" in spec.symbols and "mu_l" in spec.symbols and "r" not in spec.symbols
    assert spec.structure_hash() != load_model(ROOT / "models" / "paper.toml").structure_hash()


def test_numbers_are_parameters_and_quoted_numbers_constants(tmp_path):
    spec = load_model(write(tmp_path, FULL))
    names = spec.symbols
    assert "platform_mass" in names and "front_x" in names and "r_radius" in names
    assert "platform_com_x" in names
    # a field the file leaves out takes its default as a constant of the structure, not a
    # parameter: the castor's y and rolling resistance were not given, so there is nothing to tune
    assert "front_y" not in names and "front_rolling_resistance" not in names
    quoted = FULL.replace("com = [0.1, 0.0, 0.2]", 'com = [0.1, "0", 0.2]')
    assert "platform_com_y" not in load_model(write(tmp_path, quoted)).symbols


def test_changing_a_number_keeps_the_structure_changing_the_structure_does_not(tmp_path):
    a = load_model(write(tmp_path, FULL, "a.toml"))
    b = load_model(write(tmp_path, FULL.replace("mass = 30.0", "mass = 35.0"), "b.toml"))
    c = load_model(write(tmp_path, FULL.replace('radius = 0.1\nmass = 1.0\nspin_inertia = 0.05\nyaw_inertia = 0.03\n'
                                                'friction = 0.7\n\n[[wheels]]\nname = "l"',
                                                'radius = 0.1\nmass = 1.0\nspin_inertia = 0.05\nyaw_inertia = 0.03\n'
                                                'friction = 0.7\ndrive = "passive"\n\n[[wheels]]\nname = "l"'),
                              "c.toml"))
    assert a.structure_hash() == b.structure_hash() and a.defaults != b.defaults
    assert c.structure_hash() != a.structure_hash() and c.input_labels == ("T_l",)


def test_static_loads_of_the_full_robot(tmp_path):
    """The castor carries load: moments about the axle line."""
    spec = load_model(write(tmp_path, FULL))
    N = static_loads(spec)
    W = 32.0 * 9.8
    x_G = (30.0 * 0.1 + 2 * 1.0 * -0.1) / 32.0
    assert N["front"] == pytest.approx(W * (x_G + 0.1) / 0.5)
    assert N["r"] == pytest.approx(N["l"]) and N["r"] + N["l"] + N["front"] == pytest.approx(W)


# ---- refused, with file, table and field ------------------------------------------------
@pytest.mark.parametrize("edit, field, words", [
    (lambda t: t.replace('radius = "r"\n', "", 1), "wheels[r].radius", "missing field"),
    (lambda t: t.replace("[ground]\ngravity = \"g\"\n", ""), "[ground]", "missing table"),
    (lambda t: t.replace("[platform]\n", "[platform]\nwheelbase = 0.5\n"), "platform.wheelbase", "unknown field"),
    (lambda t: t + "\n[castor]\nmass = 1.0\n", "[castor]", "unknown table"),
    (lambda t: t.replace("{ value = 0.207,", "{ vlaue = 0.207,"), "parameters.b", "unknown key 'vlaue'"),
    (lambda t: t.replace("{ value = 1.556,", '{ value = "1.556",'), "parameters.m_w.value", "must be a number"),
    (lambda t: t.replace("{ value = 9.8,", "{ value = true,"), "parameters.g.value", "must be a number"),
    (lambda t: t.replace("{ value = 34.648,", "{ value = 0.0,"), "parameters.m_p.value", "must be > 0"),
    (lambda t: t.replace("{ value = 1.556,", "{ value = -1.556,"), "parameters.m_w.value", "must be > 0"),
    (lambda t: t.replace("{ value = 0.0708,", "{ value = 0,"), "parameters.I_w.value", "must be > 0"),
    (lambda t: t.replace("{ value = 0.096,", "{ value = -0.096,"), "parameters.r.value", "radius"),
    (lambda t: t.replace("{ value = 0.7,", "{ value = -0.1,"), "parameters.mu.value", "must be >= 0"),
    (lambda t: t.replace("{ value = 0.20,", "{ value = -0.2,"), "parameters.h.value", "must be >= 0"),
    (lambda t: t.replace("{ value = 0.207,", "{ value = 0.0,"), "parameters.b.value", "must be > 0"),
    (lambda t: t.replace("{ value = 9.8,", "{ value = nan,"), "parameters.g.value", "finite"),
    (lambda t: t.replace('name = "paper"', 'name = "Paper Robot"'), "model.name", "lower-case identifier"),
    (lambda t: t.replace('y = "-b"', 'y = "-q"'), "wheels[r].y", "unknown parameter 'q'"),
    (lambda t: t.replace('y = "-b"', 'y = "open(1)"'), "wheels[r].y", "not allowed"),
    (lambda t: t.replace('axle = "axle"', 'axle = "front"', 1), "wheels[r].axle", "unknown axle 'front'"),
    (lambda t: t.replace('name = "l"', 'name = "r"'), "wheels[r].name", "two wheels are named 'r'"),
    (lambda t: t.replace('y = "b"', 'y = "-b"'), "wheels[l]", "coincides"),
    (lambda t: t.replace('friction = "mu"\n\n[[wheels]]', 'friction = "mu"\ndrive = "passive"\n\n[[wheels]]')
     .replace('friction = "mu"\n\n#', 'friction = "mu"\ndrive = "passive"\n\n#'), "[[wheels]]", "no wheel is driven"),
    (lambda t: t.replace("\n[assumptions]\n", "\n[assumptions]\nwheel_count = 2\n"), "assumptions.wheel_count",
     "unknown field"),
    (lambda t: t.replace('g     = { value = 9.8,', 'k     = { value = 1.0, unit = "1" }\ng     = { value = 9.8,'),
     "parameters.k", "used by no structure field"),
    (lambda t: t.replace("pitch_ignored = true ", "pitch_ignored = false"), "assumptions.pitch_ignored",
     "cannot take the pitch moment"),
    (lambda t: t.replace("lumped_height = \"h\" ", "# lumped"), "platform.com", "needs [x, y, z]"),
    (lambda t: t.replace("[ground]\ngravity = \"g\"", "[ground]\ngravity = \"g\"\nslope_direction = 0.3"),
     "ground.slope_direction", "without ground.slope"),
    (lambda t: t.replace("[ground]\ngravity = \"g\"", "[ground]\ngravity = \"g\"\nslope = 0.9"), "ground.slope",
     "tips over standing at rest"),
])
def test_bad_model_files(tmp_path, edit, field, words):
    text = edit(PAPER)
    assert text != PAPER, "the edit must change the file"
    err = refused(tmp_path, text)
    assert err.field == field, (err.field, str(err))
    assert words in err.message, err.message


@pytest.mark.parametrize("edit, field, words", [
    (lambda t: t.replace("[[castors]]\nname = \"front\"\nx = 0.4\n", "[[castors]]\nname = \"front\"\nx = 0.4\n"
                         "[[castors]]\nname = \"back\"\nx = -0.4\n"), "assumptions.indeterminate_loads",
     "statically indeterminate"),
    (lambda t: t.replace("mass = 30.0\n", "", 1), "platform.mass", "missing field"),
    (lambda t: t + "\n[[payloads]]\nname = \"box\"\ncom = [0, 0, 0.3]\n", "payloads[box].mass", "missing field"),
    (lambda t: t + "\n[[payloads]]\nname = \"box\"\nmass = -2\ncom = [0, 0, 0.3]\n", "payloads[box].mass",
     "must be > 0"),
    (lambda t: t.replace("x = -0.1\n", "x = -0.1\n\n[[axles]]\nname = \"front_axle\"\nx = -0.1\n"),
     "axles[front_axle]", "no wheel turns on this axle"),
    (lambda t: t.replace("x = 0.4", "x = -0.1\ny = 0.2"), "castors[front]", "coincides"),
])
def test_bad_structures(tmp_path, edit, field, words):
    text = edit(FULL)
    assert text != FULL
    err = refused(tmp_path, text)
    assert err.field == field, (err.field, str(err))
    assert words in err.message, err.message


def test_indeterminate_loads_with_a_rule(tmp_path):
    text = FULL.replace("[[castors]]\nname = \"front\"\nx = 0.4\n", "[[castors]]\nname = \"front\"\nx = 0.4\n"
                        "[[castors]]\nname = \"back\"\nx = -0.4\n")
    text = text.replace("[ground]", "[assumptions]\nindeterminate_loads = \"equal_stiffness\"\n\n[ground]")
    spec = load_model(write(tmp_path, text))
    N = static_loads(spec)
    assert sum(N.values()) == pytest.approx(32 * 9.8)


def test_zero_friction_and_height_are_allowed(tmp_path):
    text = PAPER.replace("{ value = 0.7,", "{ value = 0.0,").replace("{ value = 0.20,", "{ value = 0.0,")
    spec = load_model(write(tmp_path, text))
    assert spec.defaults["mu"] == 0.0 and spec.defaults["h"] == 0.0


def test_invalid_toml(tmp_path):
    err = refused(tmp_path, PAPER + "\n[[[\n")
    assert "not valid TOML" in err.message


def test_unreadable_file(tmp_path):
    with pytest.raises(ModelFileError) as info:
        load_model(tmp_path / "absent.toml")
    assert "absent.toml" in str(info.value) and "cannot read" in str(info.value)


def test_cli_refuses_before_deriving(tmp_path):
    """`wmrgen derive` on a bad file exits 2 with file and field, and writes nothing."""
    bad = write(tmp_path, PAPER.replace("{ value = 0.096,", "{ value = -0.096,"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(bad), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and "parameters.r.value" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_the_reference_names_every_field_of_the_schema():
    text = reference_markdown()
    for table in SCHEMA:
        assert (f"`[[{table.name}]]`" if table.array else f"`[{table.name}]`") in text
        for f in table.fields:
            assert f"| `{f.key}` |" in text, (table.name, f.key)
    committed = (ROOT / "generated" / "model_file.md").read_text()
    assert committed.split("\n", 1)[1] == text  # generated/ holds the reference of this schema


# --- roles: what a parameter is for, from the structure, never from its name ---------------
@pytest.mark.parametrize("model, expected", [
    ("paper", {"mu": {"kind": "mu", "wheels": ["r", "l"]}}),
    ("unequal_wheels", {"mu_r": {"kind": "mu", "wheels": ["r"]}, "mu_l": {"kind": "mu", "wheels": ["l"]}}),
    ("coulomb_static", {"mu_s": {"kind": "mu_s", "wheels": ["r", "l"]},
                        "mu_k": {"kind": "mu_k", "wheels": ["r", "l"]}}),
    ("skid_steer", {"mu": {"kind": "mu", "wheels": ["fr", "fl", "rr", "rl"]}}),
    ("magic", {"mu": {"kind": "mu", "wheels": ["r", "l"]}}),  # B, C, E shape the law: not coefficients
])
def test_friction_coefficients_are_read_from_the_structure(model, expected):
    assert load_model(ROOT / "models" / f"{model}.toml").friction_coefficients() == expected


def test_a_friction_coefficient_needs_no_particular_name(tmp_path):
    """The old name rules (mu, mu_*) would miss a coefficient called grip, and would take mu_d, the
    axle's offset here, for one."""
    text = (ROOT / "models" / "paper.toml").read_text()
    for old, new in [('friction = "mu"', 'friction = "grip"'), ("\nmu    = {", "\ngrip  = {"),
                     ("\nd     = {", "\nmu_d  = {"), ('x = "-d"', 'x = "-mu_d"'), ('name = "paper"', 'name = "grip"')]:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "grip.toml"
    path.write_text(text)
    assert load_model(path).friction_coefficients() == {"grip": {"kind": "mu", "wheels": ["r", "l"]}}
