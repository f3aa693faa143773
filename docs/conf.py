"""Sphinx configuration of the trav-env documentation (MyST Markdown, the furo theme).

Built offline by ``make docs`` (``sphinx-build -W --keep-going -n``): no intersphinx,
nothing downloaded. The local extension ``travdocs`` (``docs/_ext``) renders the env
docstrings, the config tables from the schemas and the results tables from
``docs/results/*.json``.
"""

from __future__ import annotations

import sys
from importlib.metadata import version as _version
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "trav-env"
author = "trav-env developers"
copyright = "trav-env developers, MIT License"
release = _version("trav-env")
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "travdocs",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "scripts", "README.md"]
templates_path: list[str] = []

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# The docstrings are Google style with numpy shapes; napoleon turns them into fields.
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_inherit_docstrings = False
# Type hints name third-party classes (numpy, gymnasium, cvxpy...) that have no page here.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|gym|gymnasium|cvxpy|cp|scipy|matplotlib|torch|stable_baselines3)\..*"),
    (r"py:.*", r"(NDArray|ArrayLike|Any|Callable|Sequence|Mapping|Iterable|Iterator|Path)"),
    (r"py:.*", r".*\.(NDArray|ArrayLike)"),
    (r"py:class", r"(collections\.abc|typing|os|pathlib|concurrent\.futures|argparse)\..*"),
    (r"py:.*", r"(os|clarabel|casadi|noise|minari|ray|sb3_contrib|filelock|numba|tqdm)\..*"),
]

html_theme = "furo"
html_title = f"trav-env {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
html_theme_options = {"navigation_with_keys": True}
html_show_sourcelink = False
