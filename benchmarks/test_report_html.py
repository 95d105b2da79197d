"""The HTML report on a 300-point sweep: time to write the page, and its load time in chromium.

The tests check its size and structure (tests/test_html_report.py); speed is measured here,
never asserted in a unit test. Target of issue 20: < 2 s in the browser.
"""

import shutil

from magbench.report import html_pages
from tests.test_html_report import _browse, make_big_sweep


def test_write_large_sweep_page(benchmark, tmp_path):
    folder = make_big_sweep(tmp_path)
    benchmark.group = "HTML report, 300-point sweep"
    benchmark.extra_info["label"] = "html_pages.write_scenario_page"
    page = benchmark.pedantic(html_pages.write_scenario_page, args=(folder,), rounds=3, iterations=1)
    if shutil.which("chromium"):  # the page's own load time, from its load event (performance.now())
        dom, _, _ = _browse(page, tmp_path)
        benchmark.extra_info["browser_load_ms"] = float(dom.attrs["data-test-load-ms"])
