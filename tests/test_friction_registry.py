"""The friction-law registry (wmrgen/base/friction/): a law is one module, and a new one touches
no other file.

A toy law is written here into a temporary module outside the package: a regularized Coulomb
law with its own regularization speed v_c and a grip factor k, F = -k mu N w / sqrt(|w|^2 +
v_c^2), with the condition k < 2.  Named in WMRGEN_FRICTION_LAWS, it is read, documented,
checked, derived and run like a built-in law.  Its force is, by construction, the shipped
smooth law's with mu -> k mu and eps -> v_c, so the derived toy model must reproduce
models/smooth.toml's generated dynamics at those numbers: a check through a second law module
and a second derivation, not through the toy's own code.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wmrgen
from wmrgen.base import friction
from wmrgen.base.errors import InputError

from .conftest import ROOT

pytestmark = pytest.mark.slow

TOY = '''
from wmrgen.base.fields import FieldSpec
from wmrgen.base.friction import Condition, Contact, FrictionLaw, LawOps, Sliding


def toy_force(ops: LawOps, c: Contact) -> Sliding:
    sq = c.w_lon ** 2 + (c.w_lat ** 2 if c.w_lat is not None else 0)
    norm = ops.let(f"s_{c.tag}", ops.sqrt(sq + c.shape["v_c"] ** 2))
    k = ops.let(f"k_{c.tag}", c.shape["k"] * c.mu / norm)
    dir_lat = ops.let(f"mu_dir_lat_{c.tag}", k * c.w_lat) if c.w_lat is not None else ops.zero()
    return Sliding(ops.sqrt(sq), ops.let(f"mu_dir_lon_{c.tag}", k * c.w_lon), dir_lat)


LAW = FrictionLaw(
    "toy", "a toy law: regularized Coulomb friction scaled by a grip factor", toy_force,
    fields=(FieldSpec("v_c", "quantity", "m/s", "positive", meaning="regularization speed of the toy law"),
            FieldSpec("k", "quantity", "1", "positive", meaning="grip factor of the toy law")),
    single_mode=True,
    conditions=(Condition("k_below_2", "k", None, 2.0, "more grip than the toy allows"),),
    mode_doc="every wheel slides with the toy law (a single-mode model)",
)
'''
SMOOTH = ROOT / "models" / "smooth.toml"
LAW_TEXT = 'friction = { law = "smooth", mu = "mu", eps = "eps_v" }'


def _toy_model(folder: Path, grip: float = 0.5) -> Path:
    text = SMOOTH.read_text()
    assert text.count(LAW_TEXT) == 2
    text = text.replace(LAW_TEXT, 'friction = { law = "toy", mu = "mu", v_c = "eps_v", k = "k_g" }')
    text = text.replace('name = "smooth"', 'name = "toy"')
    text = text.replace("[parameters]\n", f'[parameters]\nk_g = {{ value = {grip}, unit = "1", meaning = "grip" }}\n',
                        1)
    path = folder / "toy.toml"
    path.write_text(text)
    return path


def _derive(folder: Path, model: Path, with_law: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(folder), str(ROOT), env.get("PYTHONPATH", "")])
    env.pop(friction.PLUGINS, None)
    if with_law:
        env[friction.PLUGINS] = "toy_friction_law"
    return subprocess.run([sys.executable, "-m", "wmrgen.cli", "derive", "--model", str(model), "--out",
                           str(folder / "out"), "--quiet"], capture_output=True, text=True, timeout=1200, env=env)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    folder = tmp_path_factory.mktemp("toy_law")
    (folder / "toy_friction_law.py").write_text(TOY)
    model = _toy_model(folder)
    proc = _derive(folder, model)
    assert proc.returncode == 0, proc.stderr
    return folder, wmrgen.Model(str(folder / "out" / "toy"))


def test_the_toy_law_reproduces_the_smooth_law_it_scales(toy, rng):
    """slip of the toy model at (mu, k, v_c) = slip of the shipped smooth model at (k mu, eps = v_c),
    at random states and inputs: the law's force enters the dynamics, and nothing else changed."""
    _, m = toy
    ref = wmrgen.Model("smooth")
    assert m.modes == ("slip",) and m.all_roll is None
    p_toy = dict(zip(m.parameter_names, m.parameters()))
    for _ in range(20):
        k, mu, v_c = rng.uniform(0.2, 1.9), rng.uniform(0.1, 1.0), rng.uniform(1e-3, 0.1)
        p_toy.update(k_g=k, mu=mu, eps_v=v_c)
        p_ref = [k * mu if n == "mu" else p_toy[n] for n in ref.parameter_names]
        x = rng.normal(0, 0.5, len(m.state_labels))
        u = rng.normal(0, 5, len(m.input_labels))
        got = m.rhs("slip", x, u, [p_toy[n] for n in m.parameter_names])
        want = ref.rhs("slip", x, u, p_ref)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
        p_toy.update(k_g=0.8 * k)  # the grip is felt: the comparison is not between two frictionless robots
        assert np.abs(m.rhs("slip", x, u, [p_toy[n] for n in m.parameter_names]) - got).max() > 1e-6


def test_the_toy_law_is_documented_and_its_condition_checked_at_run_time(toy):
    """The reference written with the model lists the toy law and its fields; the generated
    condition (toy_shape, recorded in the manifest's roles) refuses k >= 2 at run time in a
    process that has never heard of the law."""
    folder, m = toy
    assert "toy" not in friction.laws()  # this process: the law is only in the temporary module
    reference = (folder / "out" / "model_file.md").read_text()
    assert "### `toy`" in reference and "| `v_c` | m/s | positive | required |" in reference
    assert "toy_shape" in m.conditions
    p = dict(zip(m.parameter_names, m.parameters()))
    p["k_g"] = 2.5
    with pytest.raises(InputError, match=r"k_below_2_r.*the toy friction law needs k < 2"):
        m.check_parameters([p[n] for n in m.parameter_names])


def test_the_toy_law_is_refused_where_its_condition_fails_or_it_is_unknown(tmp_path):
    """At the file's numbers the toy's condition names the field; without its module the law is
    unknown -- each in one line, with a non-zero exit and nothing written."""
    (tmp_path / "toy_friction_law.py").write_text(TOY)
    bad = _derive(tmp_path, _toy_model(tmp_path, grip=2.5))
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "wheels[r].friction.k" in bad.stderr and "need k < 2" in bad.stderr
    unknown = _derive(tmp_path, _toy_model(tmp_path), with_law=False)
    assert unknown.returncode == 2 and len(unknown.stderr.strip().splitlines()) == 1
    assert "wheels[r].friction.law" in unknown.stderr and "must be one of" in unknown.stderr
    assert "Traceback" not in bad.stderr + unknown.stderr and not (tmp_path / "out").exists()


def test_a_law_is_checked_when_registered_and_its_name_is_registered_once():
    """register() refuses a law whose data does not hang together (one line naming the fault),
    and a second law under a known name; an unknown name is refused naming the known ones."""
    from wmrgen.base.fields import FieldSpec
    law = friction.law("smooth")
    eps = FieldSpec("eps", "quantity", "m/s", "positive")
    for bad, words in [
        (friction.FrictionLaw("toy_a", "", law.force, fields=(eps,), defaults={"v": "eps"}), "default 'v'"),
        (friction.FrictionLaw("toy_b", "", law.force, fields=(FieldSpec("mu", "quantity"),)), "field 'mu'"),
        (friction.FrictionLaw("toy_c", "", law.force, single_mode=True), "mode_doc"),
        (friction.FrictionLaw("toy_d", "", law.force, conditions=(friction.Condition("x", "v", 0.0, None, ""),)),
         "condition 'x'"),
        (friction.FrictionLaw("Toy", "", law.force), "lower-case identifier"),
    ]:
        with pytest.raises(InputError, match=words):
            friction.register(bad)
        assert bad.name not in friction.laws()
    assert friction.register(law) is law  # the same law again: no change
    clash = friction.FrictionLaw("smooth", "another", law.force)
    with pytest.raises(InputError, match="registered already"):
        friction.register(clash)
    with pytest.raises(InputError, match="unknown friction law 'viscous'; laws: coulomb, magic, smooth"):
        friction.law("viscous")
