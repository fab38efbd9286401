"""Bad model files are refused before any derivation, naming file and field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from wmrgen.model_file import ModelFileError, load_model

PAPER = (Path(__file__).resolve().parent.parent / "models" / "paper.toml").read_text()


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


def test_paper_model_loads_with_its_defaults():
    spec = load_model(Path(__file__).resolve().parent.parent / "models" / "paper.toml")
    d = spec.defaults
    assert spec.name == "paper" and spec.per_wheel == ()
    assert d["m_p"] == 34.648 and d["m_w"] == 1.556 and d["r"] == 0.096 and d["b"] == 0.207
    # I_p is solved from the paper's I = 5.716 (eq. 9); it must reproduce that I.
    I = d["I_p"] + d["m_p"] * d["Delta"] ** 2 + 2 * d["m_w"] * (d["b"] ** 2 + d["d"] ** 2) + 2 * d["I_m"]
    assert I == pytest.approx(5.716, abs=1e-9)
    not_from_paper = [p.symbol for p in spec.parameters if p.source.startswith("NOT IN PAPER")]
    assert sorted(not_from_paper) == ["I_p", "h"]


def test_variant_has_per_wheel_parameters():
    spec = load_model(Path(__file__).resolve().parent.parent / "models" / "unequal_wheels.toml")
    assert spec.per_wheel == ("r", "mu")
    assert "r_r" in spec.symbols and "r_l" in spec.symbols and "mu_l" in spec.symbols and "r" not in spec.symbols
    assert spec.structure_hash() != load_model(
        Path(__file__).resolve().parent.parent / "models" / "paper.toml").structure_hash()


def test_missing_field(tmp_path):
    err = refused(tmp_path, PAPER.replace('radius       = { value = 0.096, source = "paper, Sec. IV (r)" }\n', ""))
    assert err.field == "wheels.radius" and "missing" in err.message


def test_missing_section(tmp_path):
    text = PAPER[: PAPER.index("[environment]")]
    err = refused(tmp_path, text)
    assert err.field == "[environment]" and "missing section" in err.message


def test_unknown_field(tmp_path):
    err = refused(tmp_path, PAPER.replace("[geometry]\n", "[geometry]\nwheelbase = 0.5\n"))
    assert err.field == "geometry.wheelbase" and "unknown field" in err.message


def test_unknown_key_in_entry(tmp_path):
    err = refused(tmp_path, PAPER.replace("{ value = 0.207,", "{ vlaue = 0.207,"))
    assert err.field == "geometry.half_track" and "vlaue" in err.message


def test_unknown_section(tmp_path):
    err = refused(tmp_path, PAPER + "\n[castor]\nmass = 1.0\n")
    assert err.field == "[castor]"


def test_wrong_type(tmp_path):
    err = refused(tmp_path, PAPER.replace("{ value = 1.556,", '{ value = "1.556",'))
    assert err.field == "wheels.mass.value" and "must be a number" in err.message


def test_boolean_is_not_a_number(tmp_path):
    err = refused(tmp_path, PAPER.replace("gravity = { value = 9.8,", "gravity = { value = true,"))
    assert err.field == "environment.gravity.value"


@pytest.mark.parametrize("needle, replacement, field", [
    ("mass        = { value = 34.648,", "mass        = { value = 0.0,", "platform.mass.value"),
    ("mass         = { value = 1.556,", "mass         = { value = -1.556,", "wheels.mass.value"),
    ("yaw_inertia = { value = 5.45611964,", "yaw_inertia = { value = -5.0,", "platform.yaw_inertia.value"),
    ("spin_inertia = { value = 0.0708,", "spin_inertia = { value = 0,", "wheels.spin_inertia.value"),
    ("radius       = { value = 0.096,", "radius       = { value = -0.096,", "wheels.radius.value"),
    ("friction     = { value = 0.7,", "friction     = { value = -0.1,", "wheels.friction.value"),
    ("com_height  = { value = 0.20,", "com_height  = { value = -0.2,", "geometry.com_height.value"),
    ("half_track  = { value = 0.207,", "half_track  = { value = 0.0,", "geometry.half_track.value"),
    ("gravity = { value = 9.8,", "gravity = { value = nan,", "environment.gravity.value"),
])
def test_non_physical_values(tmp_path, needle, replacement, field):
    assert needle in PAPER
    err = refused(tmp_path, PAPER.replace(needle, replacement))
    assert err.field == field
    assert "must be" in err.message


def test_zero_friction_and_height_are_allowed(tmp_path):
    text = PAPER.replace("friction     = { value = 0.7,", "friction     = { value = 0.0,")
    text = text.replace("com_height  = { value = 0.20,", "com_height  = { value = 0.0,")
    spec = load_model(write(tmp_path, text))
    assert spec.defaults["mu"] == 0.0 and spec.defaults["h"] == 0.0


def test_half_per_wheel_entry(tmp_path):
    err = refused(tmp_path, PAPER.replace("radius       = { value = 0.096,", "radius       = { right = 0.096,"))
    assert err.field == "wheels.radius" and "'left'" in err.message


def test_per_wheel_only_in_wheels(tmp_path):
    err = refused(tmp_path, PAPER.replace("half_track  = { value = 0.207,", "half_track  = { right = 0.2, left = 0.2,"))
    assert err.field == "geometry.half_track" and "unknown key" in err.message


def test_invalid_toml(tmp_path):
    err = refused(tmp_path, PAPER + "\n[[[\n")
    assert "not valid TOML" in err.message


def test_bad_model_name(tmp_path):
    err = refused(tmp_path, PAPER.replace('name = "paper"', 'name = "Paper Robot"'))
    assert err.field == "model.name"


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
    assert str(bad) in proc.stderr and "wheels.radius.value" in proc.stderr
    assert not out.exists()
