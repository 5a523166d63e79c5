"""Sphinx configuration of rlverify's documentation.

Build: ``sphinx-build -W --keep-going -n -b html docs docs/_build/html`` (or ``nox -s docs``).
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

import rlverify  # noqa: E402

project = "rlverify"
author = "rlverify developers"
copyright = "rlverify developers"
release = rlverify.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_parser",
    "rlverify_docs.sphinx_ext",
    "rlverify_docs.conformance",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# The tutorial notebooks are downloads, not pages: the build never executes them
# (tests/docs/test_notebooks.py runs them with their smoke budget instead).
exclude_patterns = ["_build", "_ext", "tutorials/notebooks"]
nitpicky = True

# Math becomes MathML Core when the page is built: no script, no font download, no network.
html_math_renderer = "mathml"

html_theme = "furo"
html_title = f"rlverify {release}"
html_static_path = ["_static"]
html_css_files = ["rlverify.css"]

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_update_mathjax = False  # no MathJax here: math is MathML

autodoc_typehints = "description"
autodoc_typehints_description_target = "documented_params"
autodoc_member_order = "bysource"
autodoc_preserve_defaults = True
# Array parameters are annotated numpy.typing.ArrayLike: name the alias instead of expanding the union.
autodoc_type_aliases = {"ArrayLike": "numpy.typing.ArrayLike"}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

# Public symbols whose code has no docstring yet: their owners should move these texts into the code
# (a real docstring takes precedence, and the entry can then go).
rlverify_stand_in_docstrings: dict[str, str] = {}

# The offline build has no inventories of other projects to link their types to; their names stay
# plain text. Everything of rlverify's own must resolve.
# References in docstrings that have no target yet; each is for the owner of that file to fix (an
# attribute set in __init__ without a doc comment, a method named without its class).
nitpick_ignore = [
    *(("py:attr", name) for name in ("failures", "case", "expected", "got", "problem")),  # check.py
    ("py:attr", "schedule_total"),  # rlverify/agents/dqn.py: DQN.exploration_rate
    ("py:class", "rlverify.agents.buffer.UndoPoint"),  # ReplayBuffer.undo_point's private record
    (
        "py:class",
        "rlverify.agents.episode.EpisodeLog",
    ),  # OffPolicyAgent.episode_log: a dict of lists
]
nitpick_ignore_regex = [
    (
        r"py:.*",
        r"(numpy|np|torch|nn|hypothesis|st|gymnasium|gym|collections|typing|types|pathlib)(\..*)?",
    ),
    (r"py:.*", r"(Tensor|NDArray|SearchStrategy|DrawFn|Generator|Module|Parameter|Callable)"),
]
