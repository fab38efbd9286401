"""The notebooks in notebooks/ run top to bottom without errors, and are committed
without outputs (so no stale results are ever shown)."""

from __future__ import annotations

import re
import time

import pytest

from .conftest import ROOT

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# what each notebook needs beyond Python (the embedded one builds C, natively and for a Cortex-M4F;
# the URDF one compiles the derived model's C core and its FMU)
NEEDS = {"05_embedded_c": [pytest.mark.compiler, pytest.mark.arm], "08_urdf_fmu": [pytest.mark.compiler]}
RUNS = [pytest.param(p, marks=[pytest.mark.slow, *NEEDS.get(p.stem, [])], id=p.stem) for p in NOTEBOOKS]
# seconds per cell: a guard against a hung kernel, not a timing test (a Monte Carlo cell
# took over 120 s on a loaded 2-core machine)
CELL_TIMEOUT = 600


def test_the_notebooks_are_the_documented_ones():
    """Every notebook is listed, and rendered, on the documentation site's notebooks page (and
    every listed one exists)."""
    listed = (ROOT / "docs" / "site" / "notebooks.md").read_text(encoding="utf-8")
    for p in NOTEBOOKS:
        assert f"notebooks/{p.name}" in listed, f"{p.name} is not on the site's notebooks page"
    assert [p.name[:3] for p in NOTEBOOKS] == [f"{k:02d}_" for k in range(1, len(NOTEBOOKS) + 1)]
    rendered = re.findall(r"^notebooks/(\S+)$", listed, re.MULTILINE)  # the page's toctree entries
    assert rendered == [p.stem for p in NOTEBOOKS], rendered
    for name in re.findall(r"`notebooks/([^`]+\.ipynb)`", listed):
        assert (ROOT / "notebooks" / name).is_file(), f"the notebooks page lists {name}, which does not exist"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stripped(path):
    nb = nbformat.read(path, as_version=4)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: cell {k} has outputs"


@pytest.mark.parametrize("path", RUNS)
def test_notebook_runs(path):
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    started = time.perf_counter()
    client.execute()  # raises CellExecutionError with the failing cell and its traceback
    errors = [(k, o.get("ename"), o.get("evalue")) for k, cell in enumerate(nb.cells) if cell.cell_type == "code"
              for o in cell.outputs if o.output_type == "error"]
    assert not errors, f"{path.name}: cells with errors: {errors}"
    print(f"{path.name}: {time.perf_counter() - started:.1f} s")
