"""Sphinx configuration of the magbench docs: Markdown pages (MyST), executed notebooks
(myst-nb), numpydoc docstrings, the built-in alabaster theme, equations as MathML; nothing
is fetched at build time, and the pages load no script from the network.

Build: python -m sphinx -W --keep-going -b html docs docs/_build/html
The reference pages are generated into docs/generated/ by docs/generate.py at every build.
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# This checkout's magbench and examples/, here and in the notebooks' kernels (child processes).
sys.path[:0] = [str(ROOT), str(DOCS)]
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
os.environ.setdefault("MPLBACKEND", "Agg")

import magbench  # noqa: E402

project = "magbench"
author = "the magbench authors"
copyright = "magbench authors, MIT licence"
version = release = magbench.__version__

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "myst_nb",  # MyST Markdown pages and notebooks in Markdown (myst-parser underneath)
    "generate",  # docs/generate.py: the reference pages from the code
    "mathml",  # docs/mathml.py: equations as MathML, readable offline
]
source_suffix = {".md": "myst-nb"}
root_doc = "index"
smartquotes = False  # command lines and options as typed: --seeds, 'vmf'
exclude_patterns = ["_build", "jupyter_execute", ".jupyter_cache", "generated/efficiency.md"]  # included by science.md

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
html_math_renderer = "mathml"
myst_heading_anchors = 3

# Every notebook page runs at every build: the tutorial and the API example cannot go stale.
nb_execution_mode = "force"
nb_execution_raise_on_error = True
nb_execution_timeout = 300
nb_execution_in_temp = False  # the kernel runs in docs/: ../scenarios, ../examples
nb_merge_streams = True

numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
autodoc_member_order = "bysource"

html_theme = "alabaster"
html_theme_options = {"description": "benchmarks for calibrating magnetometer arrays", "fixed_sidebar": True,
                      "page_width": "1200px", "sidebar_width": "240px"}
html_title = f"magbench {release}"
html_static_path = []
