"""Reports of a run, as one list of typed blocks (blocks.py): the tables (tables.py, paired.py,
cells.py) and the run's document (document.py), rendered to Markdown (markdown.py) and to HTML
(html_pages.py, html_index.py, templates/); the figures (figures.py) and results/README.md's
summary (summary.py)."""
