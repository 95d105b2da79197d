"""Reports of a run: Markdown tables and figures (markdown.py), the HTML report (html_pages.py) and its templates."""
