"""Sphinx configuration: the Markdown pages of docs/ as chapters (MyST), an API reference from
the docstrings (autodoc), sb3-contrib's theme."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

project = "sb3-pg"
author = "The sb3-pg developers"
copyright = "2026, The sb3-pg developers"
release = version = (ROOT / "sb3_pg" / "version.txt").read_text().strip()

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# The benchmark runs' outputs are linked from benchmarks.md as files; the summaries are pages
exclude_patterns = ["_build", "benchmarks/*/runs", "benchmarks/previous_settings/*/runs"]
myst_heading_anchors = 3
html_theme = "sphinx_rtd_theme"
html_title = f"sb3-pg {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]

autodoc_default_options = {"members": True, "show-inheritance": True, "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_mock_imports: list[str] = []
nitpicky = False

# No network where the docs are built: the link check is for the relative links inside docs/
linkcheck_ignore = [r"https?://.*"]
