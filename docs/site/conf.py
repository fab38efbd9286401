"""Sphinx configuration of the wmrgen documentation site (sources: docs/site/).

Build with ``scripts/docs.sh`` (offline, warnings as errors, nitpicky).  The site includes
files other writers own without copying them: ``generated/model_file.md`` and
``generated/paper/paper_check.md`` (``wmrgen derive``), ``docs/reproduction.md`` and
``docs/figures/`` (``wmrgen reproduce``), ``benchmarks/README.md``, ``embedded/README.md``,
``wmrgen/sweep/README.md``; ``notebooks`` here is a symbolic link to the repository's
``notebooks/``.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(ROOT))

import wmrgen  # noqa: E402  (from this checkout, not an installed copy)

project = "wmrgen"
author = "the wmrgen authors"
copyright = "2026, the wmrgen authors"
version = release = wmrgen.__version__

extensions = [
    "myst_nb",               # Markdown (MyST) pages and the notebooks
    "sphinx.ext.autodoc",    # the API reference from the docstrings
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax copied into _static: the math renders without a network
]

root_doc = "index"
smartquotes = False  # code-like text in docstrings ("auto", 'local') stays as written
exclude_patterns = ["_build", "**/.ipynb_checkpoints"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}

# ---- MyST
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
suppress_warnings = [
    # the included generated pages start below their own top heading level
    "myst.header",
]

# ---- the notebooks
# They are committed without outputs (tests/test_notebooks.py checks it), so the site runs them
# at build time.  Their outputs are cached by jupyter-cache under build/docs/, in a folder whose
# name is a hash of everything a notebook's output depends on in this checkout (wmrgen/,
# generated/, models/, notebooks/): a change to any of them runs the notebooks again, so the
# site never shows an output of other code.  WMRGEN_DOCS_EXECUTE=force runs them regardless,
# =off renders them without outputs (a quick look at the text only; never for the real site).
nb_execution_mode = os.environ.get("WMRGEN_DOCS_EXECUTE", "cache")
nb_execution_timeout = 900          # seconds per cell: a guard against a hung kernel
nb_execution_raise_on_error = True  # a failing cell fails the build
nb_execution_show_tb = True
nb_merge_streams = True


def _source_key() -> str:
    h = hashlib.sha256()
    for top in ("wmrgen", "generated", "models", "notebooks", "derive"):
        for p in sorted((ROOT / top).rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
                h.update(str(p.relative_to(ROOT)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:16]


_CACHE_ROOT = ROOT / "build" / "docs" / "jupyter_cache"
nb_execution_cache_path = str(_CACHE_ROOT / _source_key())
if nb_execution_mode == "cache" and _CACHE_ROOT.is_dir():
    # the caches of other sources are never shown again: removed, and only what is one
    # (a folder named by a key, holding jupyter-cache's database)
    for old in _CACHE_ROOT.iterdir():
        if (old.is_dir() and str(old) != nb_execution_cache_path and re.fullmatch(r"[0-9a-f]{16}", old.name)
                and (old / "global.db").is_file()):
            shutil.rmtree(old, ignore_errors=True)

# ---- autodoc
autoclass_content = "both"      # a class's docstring and its __init__'s (tests/test_docstrings.py checks both)
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "undoc-members": False}

# ---- cross-references: nitpicky, every reference must resolve.  Offline: no intersphinx, so
# the types of other projects (and of the standard library) that signatures name cannot
# resolve; they are listed here, each one genuinely external.
nitpicky = True
# numpy.typing.ArrayLike (the signatures' "anything np.asarray takes") expands into numpy's private
# protocol classes, which cannot resolve offline
nitpick_ignore_regex = [("py:class", r"numpy\._typing\..*")]
nitpick_ignore = [
    ("py:class", "pathlib.Path"),               # standard library (no intersphinx offline)
    ("py:class", "collections.abc.Callable"),   # standard library
    ("py:class", "collections.abc.Mapping"),    # standard library
    ("py:class", "collections.abc.Sequence"),   # standard library
    ("py:class", "numpy.dtype"),                # numpy (inside numpy.typing.ArrayLike, which autodoc expands)
    # a dataclass's generated __init__ keeps its annotations as strings; Sphinx splits the nested
    # 'dict[str, tuple[float, ...]]' of wmrgen.sim.spec.HybridSpec.thresholds at its comma
    ("py:class", "dict[str"),
    ("py:class", "numpy.ndarray"),              # numpy
    ("py:class", "numpy.random._generator.Generator"),  # numpy (numpy.random.Generator)
    ("py:class", "casadi.casadi.SX"),           # CasADi's symbolic expression
    ("py:class", "casadi.casadi.Function"),     # CasADi's function object
]

# ---- HTML
html_theme = "furo"
html_title = f"wmrgen {release}"
html_static_path: list[str] = []
html_last_updated_fmt = None
html_copy_source = False
html_show_sourcelink = False
