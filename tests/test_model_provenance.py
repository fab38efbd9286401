"""The runtime compares a model folder with the model file it was derived from: edited
numbers are noticed (a warning, and the file's values become the defaults), an edited
structure is refused, an unchanged file passes silently."""

from __future__ import annotations

import shutil
import warnings

import pytest

import wmrgen
from wmrgen.base.errors import GeneratedMismatch, ModelFileError, StaleModelWarning

from .conftest import GENERATED, MODELS


@pytest.fixture
def layout(tmp_path):
    """generated/paper and models/paper.toml side by side, as in the repository."""
    shutil.copytree(GENERATED / "paper", tmp_path / "generated" / "paper")
    (tmp_path / "models").mkdir()
    shutil.copy(MODELS / "paper.toml", tmp_path / "models" / "paper.toml")
    return tmp_path


def test_an_unchanged_model_file_is_silent(layout):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = wmrgen.Model(layout / "generated" / "paper")
    assert m.model_file_path == layout / "generated" / "paper" / "../../models/paper.toml"


def test_an_edited_number_warns_and_becomes_the_default(layout):
    path = layout / "models" / "paper.toml"
    path.write_text(path.read_text().replace("mu    = { value = 0.7,", "mu    = { value = 0.45,"))
    with pytest.warns(StaleModelWarning, match=r"mu 0.7 -> 0.45.*run `wmrgen derive --model ") as record:
        m = wmrgen.Model(layout / "generated" / "paper")
    assert m.parameter_dict()["mu"] == 0.45
    # the hint is a command that works from anywhere: the model file and the output folder
    text = str(record[0].message)
    assert f"`wmrgen derive --model {layout / 'models' / 'paper.toml'} --out {layout / 'generated'}`" in text, text


def test_an_edited_structure_is_refused(layout):
    path = layout / "models" / "paper.toml"
    text = path.read_text()
    k = text.rindex('friction = "mu"')  # the left wheel gets a friction coefficient of its own
    path.write_text(text[:k] + "friction = 0.7" + text[k + len('friction = "mu"'):])
    with pytest.raises(GeneratedMismatch, match="changed its structure"):
        wmrgen.Model(layout / "generated" / "paper")


def test_a_broken_model_file_is_reported(layout):
    (layout / "models" / "paper.toml").write_text("[model\n")
    with pytest.raises(ModelFileError, match="not valid TOML"):
        wmrgen.Model(layout / "generated" / "paper")


def test_the_check_can_be_skipped_and_a_missing_file_is_fine(layout):
    (layout / "models" / "paper.toml").write_text("[model\n")
    m = wmrgen.Model(layout / "generated" / "paper", check_model_file=False)
    assert m.model_file_path is None
    (layout / "models" / "paper.toml").unlink()
    assert wmrgen.Model(layout / "generated" / "paper").model_file_path is None
