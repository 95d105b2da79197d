"""The report's document model: blocks survive tables.json, the Markdown renderer's layout, and
the report layer's place (it imports no bench module; no module over 500 lines)."""

from __future__ import annotations

import ast

import pytest

from magbench.bench.testing import ROOT
from magbench.errors import MagbenchInputError
from magbench.report import blocks, markdown
from magbench.report.blocks import BulletList, Code, Figure, Heading, Paragraph

EVERY_KIND = [Heading("run: 2 seed(s)", 1), Paragraph("Median over seeds, `tables.md`."), Heading("Section"),
              blocks.table(["estimator", "‖E13 err‖ nT"], [["`vmf`", "1.5 [1.2 – 1.8]"], ["ti", "—"]], note="(a note)"),
              BulletList(("vmf, seed 1: failed — singular", "ti, seed 2: not_converged — max_iter")),
              Figure("a.png", "a.png"), Figure("b.png", "b.png"), Code("x = 1\ny = 2", "python")]


def test_blocks_survive_tables_json():
    text = blocks.to_json(EVERY_KIND)
    assert blocks.from_json(text) == EVERY_KIND
    assert {type(b).__name__ for b in EVERY_KIND} == set(blocks.KINDS)


def test_tables_json_of_another_format_is_one_line():
    with pytest.raises(MagbenchInputError, match="format 'magbench-blocks-0'.*rerun `magbench run`"):
        blocks.from_json('{"format": "magbench-blocks-0", "blocks": []}', "x/tables.json")
    with pytest.raises(MagbenchInputError, match="unknown block"):
        blocks.from_json(f'{{"format": "{blocks.FORMAT}", "blocks": [{{"kind": "Video"}}]}}')


def test_markdown_layout():
    text = markdown.render(EVERY_KIND)
    assert text == "\n".join([
        "# run: 2 seed(s)", "", "Median over seeds, `tables.md`.", "", "## Section", "",
        "| estimator | ‖E13 err‖ nT |", "|---|---|", "| `vmf` | 1.5 [1.2 – 1.8] |", "| ti | — |", "", "(a note)", "",
        "- vmf, seed 1: failed — singular", "- ti, seed 2: not_converged — max_iter", "",
        "![a.png](a.png)", "![b.png](b.png)", "",  # consecutive figures: one per line
        "```python", "x = 1", "y = 2", "```"])


def test_report_layer_imports_no_bench_and_modules_stay_small():
    for path in sorted((ROOT / "magbench" / "report").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = ("." * node.level) + (node.module or "")
                assert not target.startswith(("..bench", "magbench.bench")), f"{path.name} imports {target}"
        assert len(path.read_text().splitlines()) <= 500, path.name
