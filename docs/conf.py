"""Sphinx configuration of onepedal's documentation (build: make docs-html).

Sphinx with numpydoc, because the docstrings are numpydoc (as python-control's): numpydoc renders
them and validates them (``numpydoc_validation_checks``: a parameter missing from "Parameters" or
one the signature lacks is a warning, and the build runs with warnings as errors). MyST folds in
the Markdown pages, those generated from the schema (scenarios.md, cli.md, stages.md,
sweep-spec.md, api.md by ``python -m onepedal.docs``) and those written by hand, unchanged.
"""
import re

import onepedal
from onepedal.docs import api_records

project = "onepedal"
author = "the onepedal developers"
release = version = onepedal.__version__
copyright = "2026, the onepedal developers"

extensions = ["myst_parser", "sphinx.ext.autodoc", "numpydoc"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build"]
myst_heading_anchors = 4  # links such as scenarios.md#vehicle resolve to the headings
myst_enable_extensions = ["dollarmath"]

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc sections give the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = {"PR01", "PR02", "GL08"}  # every parameter documented, none unknown, a docstring
# pydantic's and the dataclasses' generated members are not ours to document; a record's fields are
# under "Attributes" (or in the schema), which tests/test_docstrings.py checks instead of "Parameters"
numpydoc_validation_exclude = {r"\.model_", r"\.__init__$"} | {re.escape(n) + "$" for n in api_records()}
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_title = f"onepedal {release}"
html_static_path: list = []
