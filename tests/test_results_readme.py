"""results/README.md cannot drift from the committed results: its headline block is generated
from them, and every decimal number in its prose is copied from a committed results file."""

import re

from magbench.bench.testing import ROOT
from magbench.report import summary

RESULTS = ROOT / "results"


def _readme() -> str:
    return (RESULTS / "README.md").read_text()


def test_headline_block_is_the_committed_results():
    block = summary.summary(RESULTS)
    assert block in _readme(), ("results/README.md's block is stale: "
                                "run `magbench summarize results --readme results/README.md`")


def test_every_decimal_number_in_the_prose_is_in_the_results():
    text = _readme()
    head, rest = text.split(summary.SUMMARY_BEGIN, 1)
    block, tail = rest.split(summary.SUMMARY_END, 1)
    prose = re.sub(r"`[^`]*`", "", head + tail)  # code spans: commands, options, file names
    corpus = block + "".join(p.read_text() for p in RESULTS.rglob("*.md") if p.name != "README.md")
    numbers = re.findall(r"(?<![\w.])\d+\.\d+(?:e[-+]?\d+)?", prose)
    assert numbers, "no numbers found: the check would pass vacuously"
    missing = sorted({n for n in numbers if n not in corpus})
    assert not missing, f"numbers in results/README.md found in no committed results file: {missing}"
