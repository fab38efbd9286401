"""The package list in pyproject.toml names every package of the source tree (a wheel
built without one would fail to import it; tests/test_install.py builds one)."""

from __future__ import annotations

import tomllib

from .conftest import ROOT


def test_every_package_is_listed():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("wmrgen", "derive")
             for p in (ROOT / top).rglob("__init__.py")}
    assert found <= listed, f"missing from pyproject.toml: {sorted(found - listed)}"
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    templates = ROOT / "derive" / "backends" / "c" / "templates"
    assert any(templates.glob("*.in")) and "templates/*" in data["derive.backends.c"]


def test_the_docs_extra_is_in_dev():
    """The README's first command installs '.[dev]': it must bring what scripts/docs.sh needs."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["docs"], "no docs extra"
    assert set(extras["docs"]) <= set(extras["dev"]), f"not in dev: {sorted(set(extras['docs']) - set(extras['dev']))}"
