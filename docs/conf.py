"""Sphinx configuration of the uavugv_env documentation (``make docs``).

Built with warnings as errors (``sphinx-build -W --keep-going``). Everything shown is made
by the build from the package: the env page from the env's docstring, the API reference
by autodoc, the tutorials by executing the notebooks (myst-nb), the env's frame and GIF
and the paper reproduction by ``_ext/figures.py``. ``UAVUGV_DOCS_QUICK=1`` builds with
small budgets (the test suite's build).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))
# The notebook kernels inherit the build's environment. MPLBACKEND (the Makefile exports
# Agg) would stop them from showing their figures, so it is removed: a kernel then uses the
# inline backend, and this process (headless) falls back to Agg by itself.
os.environ.pop("MPLBACKEND", None)
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p
)
QUICK = os.environ.get("UAVUGV_DOCS_QUICK", "") not in ("", "0")
if QUICK:
    os.environ["UAVUGV_NOTEBOOK_QUICK"] = "1"
    os.environ.setdefault("UAVUGV_NOTEBOOK_STEPS", "150")

import uavugv_env  # noqa: E402

project = "uavugv_env"
author = "uavugv_env developers"
copyright = "uavugv_env developers"
release = version = getattr(uavugv_env, "__version__", "0.1.0.dev0")

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_autodoc_typehints",
    "uavugv_docs",
]

exclude_patterns = [
    "_build",
    "_generated/paper/run",
    "_generated/*.md",
    "_generated/paper/*.md",
    "learning/table.md",
    "benchmarks/results/*.md",
    "Thumbs.db",
    ".DS_Store",
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"

html_theme = "furo"
html_title = "uavugv_env"
html_static_path: list[str] = []
html_theme_options = {"source_repository": "", "navigation_with_keys": True}

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist", "attrs_inline"]
myst_heading_anchors = 3

# notebooks: executed by every build (their plots are the tutorials' figures)
nb_execution_mode = "force"
nb_execution_timeout = 1800
nb_execution_raise_on_error = True
nb_execution_in_temp = True
nb_execution_show_tb = True
nb_merge_streams = True

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
typehints_fully_qualified = False
always_document_param_types = False
napoleon_google_docstring = True
napoleon_numpy_docstring = True
autosummary_generate = False

suppress_warnings = ["mystnb.unknown_mime_type"]
# our own docstrings only (the inherited Gymnasium/PettingZoo ones are not written for us)
autodoc_inherit_docstrings = False
