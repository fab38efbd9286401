"""Roles by data, not by names (issue 21): which parameter a paper case's mu sets, and which
parameters a sweep's rolled runs do not depend on, come from the manifest's roles.

A copy of the paper's generated folder whose friction coefficient is renamed (``k_ground``),
or whose roles are edited, must be treated as the roles say; the shipped models as before.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import wmrgen
from wmrgen.cases import get_case, scenario_parameters
from wmrgen.locate import generated_dir
from wmrgen.sweep.worker import rolling_free_parameters


def _variant(tmp_path: Path, name: str, edit) -> wmrgen.Model:
    """The paper's generated folder, its manifest edited by edit(manifest) (the function files
    are the paper's: the manifest's hashes of them still hold)."""
    folder = tmp_path / name
    shutil.copytree(generated_dir() / "paper", folder)
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    edit(manifest)
    path.write_text(json.dumps(manifest))
    return wmrgen.Model(folder)


def _rename(manifest: dict, new: str = "k_ground") -> None:
    for entry in manifest["parameters"]:
        if entry["symbol"] == "mu":
            entry["symbol"] = new
    manifest["roles"]["friction"] = {new: manifest["roles"]["friction"].pop("mu")}


def test_a_case_sets_the_shared_coefficient_whatever_its_name(tmp_path):
    case = get_case("II")
    paper = scenario_parameters(wmrgen.Model("paper"), case)
    renamed = scenario_parameters(_variant(tmp_path, "renamed", _rename), case)
    assert paper == ({"mu": case.mu}, [f"mu = {case.mu:g} (Case II)"])
    assert renamed == ({"k_ground": case.mu}, [f"k_ground = {case.mu:g} (Case II)"])


def test_a_case_leaves_a_coefficient_that_is_not_every_wheels_one(tmp_path):
    case = get_case("II")

    def one_wheel(m):
        m["roles"]["friction"]["mu"]["wheels"] = ["r"]

    def static(m):
        m["roles"]["friction"]["mu"]["kind"] = "mu_s"
    for name, edit in (("one_wheel", one_wheel), ("static", static)):
        params, words = scenario_parameters(_variant(tmp_path, name, edit), case)
        assert params == {} and words[0].endswith("(model paper)"), name


def test_the_rolling_free_parameters_follow_the_roles(tmp_path):
    paper = wmrgen.Model("paper")
    assert rolling_free_parameters(paper) == [paper.parameter_names.index("mu")]
    renamed = _variant(tmp_path, "renamed", _rename)
    assert rolling_free_parameters(renamed) == [renamed.parameter_names.index("k_ground")]

    def also_elsewhere(m):  # mu used by one more field than its wheels' friction
        next(e for e in m["parameters"] if e["symbol"] == "mu")["used_in"].append("body.mass")

    def no_rolling_mode(m):
        m["roles"]["all_roll"] = None

    def static(m):
        m["roles"]["friction"]["mu"]["kind"] = "mu_s"
    for name, edit in (("elsewhere", also_elsewhere), ("no_rolling", no_rolling_mode), ("static", static)):
        assert rolling_free_parameters(_variant(tmp_path, name, edit)) == [], name


@pytest.mark.parametrize("name", wmrgen.available_models())
def test_the_shipped_models_keep_the_field_rule(name):
    """What the roles give is what the field paths gave before (the coefficients written as a
    wheel's plain ``friction`` and nowhere else, in a model with an all-rolling mode)."""
    m = wmrgen.Model(name)
    by_fields = [m.parameter_names.index(i.symbol) for i in m.info
                 if i.used_in and all(u.endswith(".friction") for u in i.used_in)]
    assert rolling_free_parameters(m) == by_fields


def _ekf(model: wmrgen.Model, estimate: tuple) -> wmrgen.SlipEKF:
    import numpy as np
    nx = len(model.state_labels)
    return wmrgen.SlipEKF(model, model.parameters(), np.zeros(nx), np.full(nx, 1e-6), 0.2 ** 2, np.full(nx, 1e-6),
                          1e-4, np.full(5, 1e-4), estimate=estimate)


def test_the_estimator_takes_a_kind_of_friction_coefficient_by_the_roles(tmp_path):
    """SlipEKF's estimate = ("mu",) means every coefficient of kind mu: the renamed paper's
    k_ground, unequal_wheels's mu_r and mu_l; a parameter is taken by its name; a name that is
    neither is refused naming both choices."""
    assert _ekf(_variant(tmp_path, "renamed", _rename), ("mu",)).param_names == ("k_ground",)
    assert _ekf(wmrgen.Model("unequal_wheels"), ("mu",)).param_names == ("mu_r", "mu_l")
    assert _ekf(wmrgen.Model("paper"), ("mu", "h")).param_names == ("mu", "h")
    with pytest.raises(wmrgen.InputError, match=r"cannot estimate 'mu_x': give a parameter \(.*\) or a kind of "
                                               r"friction coefficient \(mu\)"):
        _ekf(wmrgen.Model("paper"), ("mu_x",))


def test_a_name_sets_the_parameters_the_roles_and_the_wheels_say(tmp_path):
    """Model.parameters(mu=...) and a sweep's axis take the same targets (Model.parameter_targets):
    the renamed coefficient by its kind, unequal_wheels's per-wheel radii by the model's wheel
    names; a name that is none of these is refused."""
    from wmrgen.sweep.axes import parameter_targets
    renamed = _variant(tmp_path, "renamed", _rename)
    k = renamed.parameter_names.index("k_ground")
    assert renamed.parameters(mu=0.25)[k] == 0.25
    assert parameter_targets(renamed, "mu", "axes") == [k]
    unequal = wmrgen.Model("unequal_wheels")
    p = unequal.parameters(r=0.11)
    assert [p[unequal.parameter_names.index(n)] for n in ("r_r", "r_l")] == [0.11, 0.11]
    assert [unequal.parameter_names[i] for i in unequal.parameter_targets("mu")] == ["mu_r", "mu_l"]
    with pytest.raises(wmrgen.InputError, match="unknown parameter 'radius'"):
        unequal.parameters(radius=0.1)


def test_the_friction_ceiling_respects_the_refusing_conditions():
    """coulomb_static's kinetic coefficient stops below its static one (the generated condition
    friction_order, which check_parameters refuses), not at the load-transfer bound alone."""
    m = wmrgen.Model("coulomb_static")
    mu_s = m.parameter_dict()["mu_s"]
    top = m.friction_ceiling("mu_k")
    assert top == pytest.approx(0.99 * mu_s, rel=1e-9)
    p = m.parameters()
    p[m.parameter_names.index("mu_k")] = top
    m.check_parameters(p)  # accepted just below, refused just above
    p[m.parameter_names.index("mu_k")] = 1.01 * mu_s
    with pytest.raises(wmrgen.InputError, match="mu_k_below_mu_s"):
        m.check_parameters(p)
