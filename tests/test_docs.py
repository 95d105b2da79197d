"""The documentation site (docs/): the reference pages generated from the code cover every
estimator, scenario key and metric, and the whole site builds with warnings as errors, its
notebooks executed (the `docs` mark: ~30 s; skipped without the docs extra)."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from magbench.analysis import registry
from magbench.estimators import REGISTRY, resolve
from magbench.io.schema import json_schema

ROOT = Path(__file__).resolve().parents[1]  # the checkout
DOCS = ROOT / "docs"
_spec = importlib.util.spec_from_file_location("magbench_docs_generate", DOCS / "generate.py")
generate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(generate)


def test_every_estimator_has_a_page_with_its_declared_options():
    pages = generate.pages()
    for name in REGISTRY:
        page = pages[f"estimator-{generate.slug(name)}.md"]
        cls = resolve(name)
        assert page.startswith(f"(estimator-{generate.slug(name)})=\n# `{name}`")
        for text in (cls.model_summary, cls.algorithm, cls.library, cls.uses_text()):
            assert generate.cell(generate.plain(text)) in page
        for option in (cls.declared_options() or {}).values():
            assert f"| `{option.name}` | {generate.plain(option.type_text())} | `{option.default!r}` |" in page
        assert f"estimator-{generate.slug(name)}" in pages["estimators.md"]


def test_citations_are_the_works_the_docstrings_name():
    assert generate.citations(resolve("sphere-fit")) == ["Li & Griffiths 2004"]  # split over two lines there
    assert generate.citations(resolve("vmf"))[0] == "Pang et al. 2014"
    assert generate.citations(resolve("ti-newton")) == [f"the reference paper: {generate.PAPER}"]  # eq. 19-20
    assert generate.citations(resolve("ml-joint")) == []


def test_every_scenario_key_and_metric_is_in_its_reference():
    scenarios, metrics = generate.scenario_page(), generate.metrics_page()
    for name, d in json_schema()["$defs"].items():
        assert f"({generate._label(name)})=\n## {name}\n" in scenarios
        for key in d.get("properties", {}):
            assert f"| `{key}` |" in scenarios, (name, key)
    for c in (*registry.COLUMNS, *registry.SUMMARIES):
        assert f"| `{c.name}` | {c.role} |" in metrics
    for eff in registry.efficiencies():
        assert f"| `{eff}` |" in metrics


def test_docstring_prose_is_shown_as_written():
    assert generate.cell(generate.plain("a|b <name>")) == "a\\|b \\<name\\>"
    text = "T_13 and *x* | y\n\n    s = (m1 - m3)_y / d\n\n- a list_item"
    assert generate.prose(text) == "T\\_13 and \\*x\\* \\| y\n\n    s = (m1 - m3)_y / d\n\n- a list\\_item"


def test_the_readme_warns_that_plugins_run_code():
    readme = (ROOT / "README.md").read_text()
    paragraph = readme.split("<!-- plugin-warning:")[1].split("<!-- /plugin-warning -->")[0]
    for words in ("package.module:Class", "import that module", "pytest and benchopt", "`--estimators`",
                  "scenario's `estimators`"):
        assert words in paragraph


@pytest.mark.docs
def test_the_site_builds_with_warnings_as_errors(tmp_path):
    for module in ("sphinx", "myst_nb", "numpydoc"):
        pytest.importorskip(module, reason='the docs extra: pip install -e ".[docs]"')
    html = tmp_path / "html"
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                          str(html)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for name in REGISTRY:
        assert (html / "generated" / f"estimator-{generate.slug(name)}.html").is_file()
    for page in ("getting-started", "tutorial", "api", "science", "design-notes", "generated/scenarios",
                 "generated/metrics", "generated/results"):
        assert (html / f"{page}.html").is_file(), page
    # the notebooks ran: their outputs are in the pages
    tutorial = (html / "tutorial.html").read_text()
    assert "RobustVMF passes the conformance checks" in tutorial
    assert re.search(r"<th>examples.my_estimator:RobustVMF\[loss=huber\]</th>\s*<td>2/2</td>", tutorial)
    api = (html / "api.html").read_text()
    assert "ct_along_motion.png" in api and re.search(r"<th>ti-newton</th>\s*<td>2/2</td>", api)
    started = (html / "getting-started.html").read_text()
    assert "Plug-ins run code" in started and "import that module" in started  # the README's paragraph
    # the science page's efficiency tables are the committed ones (ml-joint's E13 column)
    science = (html / "science.html").read_text()
    assert "<math" in science and not re.search(r"<script[^>]*mathjax", science, re.I)  # equations offline
    rows = [line.split(" | ") for line in generate.efficiency_tables().splitlines() if line.startswith("| ml-joint |")]
    assert rows and all(row[2] in science for row in rows)
