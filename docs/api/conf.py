"""Sphinx configuration of the API reference: ``python -m sphinx -W -b html docs/api build/docs``
(docs/api/README.md). Sphinx with numpydoc, because every docstring of arap-gle is
numpy-style; MyST reads the Markdown pages (the architecture, the scene format, the
results) where they live, so they are not copied."""
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, ROOT)

project = "arap-gle"
author = "arap-gle"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.mathjax", "numpydoc",
              "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "README.md"]
root_doc = "index"
html_theme = "alabaster"
autosummary_generate = False
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc "Parameters" sections say the types and shapes
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# the pages are the repository's Markdown files, whose links point at files of the
# repository (scenes, sources) rather than at pages of this site
suppress_warnings = ["myst.xref_missing", "myst.header", "myst.strikethrough"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
# docstrings write a set's size as |R| (the ROI's vertex count), which reST would read as a
# substitution: define it as the text itself
rst_epilog = "\n.. |R| replace:: \\|R\\|\n"
