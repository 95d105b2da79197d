"""The HTML report (`magbench report`, `magbench run --html`): its tables are tables.md's cell by
cell, it is self-contained, a large sweep stays small and fast, and the pages work in a real
browser (Debian's chromium, headless). Without chromium the browser tests skip, except with
CI=true, where they fail: .ci/run installs chromium."""

from __future__ import annotations

import base64
import html
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from magbench.bench.testing import ROOT
from magbench.cli import main
from magbench.io.results import TRIALS_FORMAT
from magbench.report import (
    blocks,
    cells,
    document,
    html_index,
    html_pages,
    markdown,
    paired,
)

RESULTS = ROOT / "results"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


# ----------------------------------------------------------------------------- helpers
class _Page(HTMLParser):
    """Tables (data-source, header, rows of cell text), images and links of an HTML page."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tables, self.images, self.links, self.attrs = [], [], [], {}
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "html":
            self.attrs = a
        elif tag == "table":
            self.tables.append({"source": a.get("data-source"), "id": a.get("id"), "scenario": a.get("data-scenario"),
                                "header": [], "rows": []})
        elif tag == "tr" and self.tables:
            self._row = []
        elif tag in ("td", "th") and self.tables:
            self._cell = []
        elif tag == "img":
            self.images.append(a)
        elif tag == "a" and a.get("href"):
            self.links.append(a["href"])

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self.tables:
            t = self.tables[-1]
            if t["header"]:
                t["rows"].append(self._row)
            else:
                t["header"] = self._row

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse(html_text: str) -> _Page:
    p = _Page()
    p.feed(html_text)
    return p


def md_tables(text: str) -> list[dict]:
    """The pipe tables of a tables.md/timing.md, parsed independently of report_html: cells as a
    browser shows them (inline code marks removed, whitespace collapsed)."""
    out, cur = [], None
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            if re.fullmatch(r"\|(-{3,}\|)+", line.strip()):
                continue
            cells = [" ".join(c.replace("`", "").split()) for c in line.strip()[2:-2].split(" | ")]
            if cur is None:
                cur = {"header": cells, "rows": []}
                out.append(cur)
            else:
                cur["rows"].append(cells)
        else:
            cur = None
    return out


def assert_tables_match(page: _Page, folder: Path) -> None:
    for source in ("tables.md", "timing.md"):
        want = md_tables((folder / source).read_text())
        got = [{"header": t["header"], "rows": t["rows"]} for t in page.tables if t["source"] == source]
        assert len(got) == len(want), f"{folder}: {len(got)} HTML tables from {source}, {len(want)} in it"
        for k, (g, w) in enumerate(zip(got, want, strict=True)):
            assert g["header"] == w["header"], (folder, source, k)
            assert len(g["rows"]) == len(w["rows"]), (folder, source, k)
            for i, (gr, wr) in enumerate(zip(g["rows"], w["rows"], strict=True)):
                assert gr == wr, f"{folder}/{source}, table {k}, row {i}: page {gr} != {wr}"


def assert_self_contained(text: str, allowed: str = "") -> None:
    """No resource fetched from anywhere: no <link>, no external script/img/url(); any http(s)
    URL in the page is one of `allowed`'s (the scenario YAML's data-source links)."""
    assert not re.search(r"<link\b", text, re.I)
    assert not re.search(r"""<(script|img|iframe|source|video|audio)\b[^>]*\bsrc=(?!["']?data:)""", text, re.I)
    assert not re.search(r"url\((?!\s*['\"]?data:)", text, re.I) and "@import" not in text
    for url in re.findall(r"https?://[^\s\"'<>)]+", text):
        assert url in allowed, f"resource URL {url} is not a data-source link of the scenario"


def _png_of(uri: str) -> bytes:
    assert uri.startswith("data:image/png;base64,")
    return base64.b64decode(uri.split(",", 1)[1])


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A quick run with figures and --html (2 seeds, 2 estimators)."""
    out = tmp_path_factory.mktemp("run")
    rc = main(["run", str(ROOT / "scenarios" / "geomagnetic.yaml"), "--seeds", "2", "--estimators", "vmf,ti-newton",
               "--out", str(out), "--quiet", "--jobs", "1", "--plots", "--html"])
    assert rc == 0
    return out / "geomagnetic"


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """`magbench report results/` on the committed results, written to a tmp folder."""
    out = tmp_path_factory.mktemp("report")
    assert main(["report", str(RESULTS), "--out", str(out / "index.html")]) == 0
    return out


@pytest.fixture(scope="module")
def big_sweep(tmp_path_factory) -> Path:
    return make_big_sweep(tmp_path_factory.mktemp("big"))


def make_big_sweep(parent: Path) -> Path:
    """A run folder of a 300-point sweep (tables.md and tables.json from one list of blocks, as `run` writes them) with
    an oversized, incompressible figure (also benchmarks/test_report_html.py's input)."""
    d = parent / "big-sweep"
    d.mkdir()
    rng = np.random.default_rng(0)
    rows = [{"format": TRIALS_FORMAT, "seed": s, "estimator": e, "status": "converged", "message": "",
             "ct_theory_mean": 0.1 * k,
             "iterations": 5, "ct_rms": rng.random(), "tensor_rmse": rng.random(), "err_E13": rng.random(),
             "fit_s": 0.01, "build_s": 0.0, "nfev": 7, "motion.samples": 100 + k}
            for k in range(300) for e in ("vmf", "ti-newton") for s in (1, 2)]
    t = pd.DataFrame(rows)
    result = SimpleNamespace(scenario=SimpleNamespace(name="big-sweep", raw={}, seed=1), trials=t,
                             sweep_keys=("motion.samples",))
    doc = document.tables_blocks(result, 2, figures=["sweep.png"])
    (d / "tables.md").write_text(markdown.render(doc) + "\n")
    (d / "tables.json").write_text(blocks.to_json(doc))
    (d / "timing.md").write_text(markdown.render(document.timing_blocks("big-sweep", t, array_sweep=True)) + "\n")
    t.to_csv(d / "trials.csv", index=False)
    from PIL import Image

    Image.fromarray(rng.integers(0, 255, (1600, 2400, 3), dtype=np.uint8)).save(d / "sweep.png")
    return d


# ----------------------------------------------------------------------------- static checks
def test_run_html_page_is_tables_md_cell_by_cell(run_dir):
    text = (run_dir / "index.html").read_text()
    page = parse(text)
    assert_tables_match(page, run_dir)
    stored = blocks.from_json((run_dir / "tables.json").read_text())  # the page's source: tables.md's blocks
    assert markdown.render(stored) + "\n" == (run_dir / "tables.md").read_text()
    figs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (run_dir / "tables.md").read_text())
    assert figs and [i["data-figure"] for i in page.images] == figs
    for img in page.images:  # small figures are embedded byte for byte
        assert _png_of(img["src"]) == (run_dir / img["data-figure"]).read_bytes()
    import json

    doc = json.loads((run_dir / "run.json").read_text())
    assert doc["magbench"]["commit"] in text and "is the one in run.json" in text
    assert "geomagnetic: 2 seed(s)" in text and "this machine only" in text
    yaml_text = (ROOT / "scenarios" / "geomagnetic.yaml").read_text()
    assert html.escape(yaml_text, quote=False) in text.replace("&#34;", '"').replace("&#39;", "'")
    assert_self_contained(text, yaml_text)


def test_report_of_the_committed_results(tree):
    """The index: an overview, one leaderboard per scenario (ranked by the headline median, the
    tables' cells, best only by the paired test), and the uses as a legend."""
    folders = sorted(p.parent for p in RESULTS.glob("*/trials.csv"))
    text = (tree / "index.html").read_text()
    page = parse(text)
    (index,) = [t for t in page.tables if t["id"] == "index"]
    assert [r[0] for r in index["rows"]] == [f.name for f in folders]  # readable without JS: name order
    boards = [t for t in page.tables if t["source"] in ("leaderboard", "sweep")]
    assert [t["scenario"] for t in boards] == [f.name for f in folders]  # one per scenario
    (legend,) = [t for t in page.tables if t["source"] == "uses"]
    everyone = list(dict.fromkeys(e for f in folders for e in pd.read_csv(f / "trials.csv").estimator.astype(str)))
    assert len(legend["rows"]) == len(everyone)  # the uses: a legend, not headings
    assert dict(map(tuple, legend["rows"])) == {e: cells.uses(e) for e in everyone}
    assert all("uses" not in h for h in index["header"])
    for f, row, board in zip(folders, index["rows"], boards, strict=True):
        t = pd.read_csv(f / "trials.csv")
        kind, col, label = html_index.headline(t)
        names = [r[0] if board["source"] == "sweep" else r[1].split(" best")[0] for r in board["rows"]]
        assert sorted(names) == sorted(set(map(str, t.estimator))), f.name
        if kind == "sweep":
            assert board["source"] == "sweep" and row[1] == "sweep"
            continue
        assert row[1] == label and board["header"][2] == label
        medians = []
        for _rank, est, value, interval, _ in board["rows"]:
            g = t[(t.estimator == est.split(" best")[0]) & (t.status != "failed")]
            m, _, ci = cells.med(g[col]).partition(" [")
            assert (value, interval) == (m, f"[{ci}" if ci else ""), (f.name, est)
            medians.append(float(g[col].median()) if g[col].notna().any() else float("inf"))
        assert medians == sorted(medians), f.name  # ranked, lowest first
        # best marked only where the paired test says so
        pairs = paired.paired_rows(t, ((col, label),))
        want = pairs[0]["better"] if pairs and pairs[0]["significant"] else None
        got = [r[1].split(" best")[0] for r in board["rows"] if r[1].endswith(" best")]
        assert got == ([want] if want else []) and row[3] == (want or "—"), f.name
        if not (f / "run.json").exists():
            assert row[-1] == "no provenance recorded"
    assert any(r[3] != "—" for r in index["rows"])
    assert text.count('<svg class="chart"') == sum(t["source"] == "leaderboard" for t in boards)
    for f in folders:
        href = f"{f.name}/index.html"
        assert href in page.links and (tree / href).is_file()
        sub = (tree / href).read_text()
        if (f / "tables.json").is_file():
            assert_tables_match(parse(sub), f)
        else:  # written before tables.json: tables.md shown verbatim, and the page says why
            assert "has no tables.json" in sub
            unquoted = sub.replace("&#34;", '"').replace("&#39;", "'")
            assert html.escape((f / "tables.md").read_text(), quote=False) in unquoted
        assert "../index.html" in sub
        if not (f / "run.json").exists():
            assert "No provenance recorded" in sub
        scn = ROOT / "scenarios" / f"{f.name}.yaml"
        assert_self_contained(sub, scn.read_text() if scn.exists() else "")
        assert len(sub.encode()) < 5e6
    assert_self_contained(text)


def test_report_of_one_run_folder_and_bad_input(run_dir, tmp_path, capsys):
    out = tmp_path / "one.html"
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    assert_tables_match(parse(out.read_text()), run_dir)
    capsys.readouterr()
    (tmp_path / "empty").mkdir()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "trials.csv").write_text("a,b\n1,2\n")
    future = tmp_path / "future"  # tables.json of another format version
    shutil.copytree(run_dir, future)
    (future / "tables.json").write_text('{"format": "magbench-blocks-99", "blocks": []}')
    for bad in (tmp_path / "missing", tmp_path / "empty", tmp_path / "other", future):
        assert main(["report", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("magbench: error: ") and str(bad) in err[0]


def test_large_sweep_stays_small(big_sweep):
    """Size and structure only; the time to write and to load it is measured in
    benchmarks/test_report_html.py (no wall-clock asserts in tests: the machine is shared)."""
    path = html_pages.write_scenario_page(big_sweep)
    text = path.read_text()
    assert len(text.encode()) < 5e6 and (big_sweep / "sweep.png").stat().st_size > 5e6
    page = parse(text)
    assert_tables_match(page, big_sweep)
    assert "<details><summary>table of 600 rows" in text
    (img,) = page.images
    png = _png_of(img["src"])
    assert int.from_bytes(png[16:20], "big") <= html_pages.MAX_FIGURE_WIDTH and "downsampled" in text


# ----------------------------------------------------------------------------- in a real browser
PROBE = """<script>(function () {
  var d = document.documentElement, errors = [];
  function note(m) { errors.push(String(m)); d.setAttribute("data-test-errors", errors.join(" | ")); }
  window.addEventListener("error", function (e) {
    note(e.message || ("resource failed: " + (e.target && (e.target.src || e.target.href))));
  }, true);
  var ce = console.error;
  console.error = function () { note(Array.prototype.join.call(arguments, " ")); return ce.apply(console, arguments); };
  window.addEventListener("load", function () {
    d.setAttribute("data-test-load-ms", String(performance.now()));
    var ok = 0;
    for (var i = 0; i < document.images.length; i++)
      if (document.images[i].complete && document.images[i].naturalWidth > 0) ok++;
    d.setAttribute("data-test-images", ok + "/" + document.images.length);
    var t = document.getElementById("index");
    if (t) {
      t.tHead.rows[0].cells[2].click();
      d.setAttribute("data-test-sorted", Array.prototype.map.call(t.tBodies[0].rows,
        function (r) { return r.cells[0].textContent.trim(); }).join(","));
    }
  });
})();</script>"""


def _chromium() -> str:
    if CHROMIUM:
        return CHROMIUM
    if os.environ.get("CI") == "true":
        pytest.fail("CI=true but chromium is not installed: .ci/run installs it with apt-get install chromium")
    pytest.skip("chromium not installed (apt-get install chromium): the HTML pages are not checked in a browser")


def _browse(page: Path, tmp: Path) -> tuple[_Page, str, Path]:
    """(rendered DOM, chromium's log, screenshot) of `page` with PROBE injected into its head."""
    exe = _chromium()
    probed = tmp / page.parent.name / page.name
    probed.parent.mkdir(parents=True, exist_ok=True)
    probed.write_text(page.read_text().replace("<head>", "<head>\n" + PROBE, 1))
    base = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--user-data-dir={tmp / 'profile'}", "--enable-logging=stderr", "--v=0"]
    url = probed.resolve().as_uri()
    dom = subprocess.run(base + ["--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    shot = tmp / f"{page.parent.name}.png"
    run = subprocess.run(base + [f"--screenshot={shot}", "--window-size=1280,2000", url], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    return parse(dom.stdout), dom.stderr + run.stderr, shot


def _check_in_browser(page: Path, tmp: Path) -> _Page:
    source = parse(page.read_text())
    dom, log, shot = _browse(page, tmp)
    assert "data-test-load-ms" in dom.attrs, "the page's load event never ran"
    assert "data-test-errors" not in dom.attrs, dom.attrs.get("data-test-errors")
    console = [ln for ln in log.splitlines() if ":CONSOLE" in ln and re.search(r"Uncaught|Error", ln)]
    assert not console, console
    # every table and figure of the file is in the rendered DOM, and every figure decoded
    assert [(t["source"], t["header"], len(t["rows"])) for t in dom.tables] == \
        [(t["source"], t["header"], len(t["rows"])) for t in source.tables]
    assert [i.get("data-figure") for i in dom.images] == [i.get("data-figure") for i in source.images]
    n = len(source.images)
    assert dom.attrs["data-test-images"] == f"{n}/{n}"
    from matplotlib.image import imread

    rgb = imread(shot)[..., :3]
    assert rgb.shape[:2] == (2000, 1280)
    assert np.mean(np.any(rgb < 0.95, axis=-1)) > 0.01 and bool(np.any(rgb != rgb[0, 0]))  # not blank
    return dom


def test_run_page_in_browser(run_dir, tmp_path):
    _check_in_browser(run_dir / "index.html", tmp_path)


def test_index_and_scenario_pages_in_browser(tree, tmp_path):
    dom = _check_in_browser(tree / "index.html", tmp_path)
    rows = parse((tree / "index.html").read_text()).tables[0]["rows"]
    by_seeds = [r[0] for r in sorted(rows, key=lambda r: int(r[2]))]  # the sort button, clicked by PROBE
    assert dom.attrs["data-test-sorted"] == ",".join(by_seeds)
    for name in ("background-sweep", "broad-magnet"):
        _check_in_browser(tree / name / "index.html", tmp_path)


WIDE = """<script>window.addEventListener("load", function () {
  var wide = [document.documentElement]
    .concat(Array.prototype.slice.call(document.querySelectorAll(".scroll, table, svg")))
    .filter(function (e) {
      return e.scrollWidth > e.clientWidth + 1 || e.getBoundingClientRect().right > window.innerWidth;
    })
    .map(function (e) { return e.tagName + "." + (e.getAttribute("data-scenario") || e.className || e.id); });
  document.documentElement.setAttribute("data-test-wide", wide.join(" ") || "none");
  document.documentElement.setAttribute("data-test-width", String(window.innerWidth));
});</script>"""


def test_index_needs_no_horizontal_scrolling_at_1400_px(tree, tmp_path):
    """Issue 29 item 6: each scenario's ranking readable at 1400 px without scrolling sideways:
    neither the page nor any table, scroll box or figure is wider than the window."""
    exe = _chromium()
    probed = tmp_path / "index.html"
    probed.write_text((tree / "index.html").read_text().replace("<head>", "<head>\n" + WIDE, 1))
    dom = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                          f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,1000", "--dump-dom",
                          probed.resolve().as_uri()], capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    attrs = parse(dom.stdout).attrs
    assert attrs.get("data-test-width") == "1400" and attrs.get("data-test-wide") == "none", attrs


def test_large_sweep_in_browser(big_sweep, tmp_path):
    _check_in_browser(html_pages.write_scenario_page(big_sweep), tmp_path)
