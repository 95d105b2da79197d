"""Static HTML report: one self-contained page per run and an index across a results tree.

A page is what people open and share, a folder of Markdown and PNGs is not. Everything is
inline (CSS, a few lines of sorting JavaScript, figures as base64 PNG): the file opens without a
network and can be mailed. The tables are not recomputed here: they are parsed from the
tables.md text that markdown.render wrote (`magbench run`), so the page and tables.md cannot
disagree. A small parser for the Markdown subset markdown.py emits (headings, paragraphs, `- `
lists, `![f](f)` figures and `markdown._table`'s pipe tables) is used rather than a Markdown
package: magbench is the only producer, and keeping cell text verbatim is what the
page/table agreement test checks. The index's headline cells come from markdown._med (the same
median and bootstrap interval as the tables) and the best of a row from markdown.paired_rows.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import markdown
from ..analysis import registry
from ..bench.gate import scenario_digest
from ..errors import MagbenchInputError
from ..io.results import FormatVersionError, read_trials

PAGE = "index.html"  # a scenario's page, beside its tables.md
MAX_FIGURE_WIDTH = 1400  # px: wider PNGs are downsampled for the page (the folder keeps the original)
MAX_FIGURE_BYTES = 800_000  # a figure larger than this is resized and palette-quantized
COLLAPSE_ROWS = 40  # tables longer than this (and lists longer than COLLAPSE_ITEMS) start collapsed
COLLAPSE_ITEMS = 20


# ----------------------------------------------------------------------------- Markdown subset
@dataclass
class Block:
    """One block of tables.md: heading, para, list, table or image."""

    kind: str
    text: str = ""
    level: int = 0
    header: list[str] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    items: list[str] = field(default_factory=list)
    src: str = ""
    uri: str = ""  # images: the data: URI of the figure
    note: str = ""  # images: downsampled or missing


_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")


def split_row(line: str) -> list[str]:
    """Cells of one `| a | b |` row as markdown._table writes it (' | ' between cells)."""
    s = line.strip()
    inner = s[1:-1] if s.endswith("|") and len(s) > 1 else s[1:]
    if inner.startswith(" "):
        inner = inner[1:]
    if inner.endswith(" "):
        inner = inner[:-1]
    return [c.strip() for c in inner.split(" | ")]


def _is_rule(line: str) -> bool:
    return bool(re.fullmatch(r"\|(\s*:?-{3,}:?\s*\|)+", line.strip()))


def parse_markdown(text: str) -> list[Block]:
    """Blocks of the Markdown markdown.render writes (not general Markdown)."""
    blocks: list[Block] = []
    para: list[str] = []

    def flush():
        if para:
            blocks.append(Block("para", " ".join(para)))
            para.clear()

    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            flush()
        elif m := re.match(r"^(#{1,6})\s+(.*)$", line):
            flush()
            blocks.append(Block("heading", m.group(2).strip(), level=len(m.group(1))))
        elif line.lstrip().startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(lines[i])
                i += 1
            header, body = split_row(rows[0]), [split_row(r) for r in rows[1:] if not _is_rule(r)]
            blocks.append(Block("table", header=header, rows=body))
            continue
        elif line.startswith("- "):
            flush()
            if not blocks or blocks[-1].kind != "list":
                blocks.append(Block("list"))
            blocks[-1].items.append(line[2:])
        elif m := _IMAGE.match(line.strip()):
            flush()
            blocks.append(Block("image", m.group(1), src=m.group(2)))
        else:
            if para or not blocks or blocks[-1].kind != "list" or not line.startswith("  "):
                para.append(line.strip())
            else:
                blocks[-1].items[-1] += " " + line.strip()
        i += 1
    flush()
    return blocks


def inline(text: str):
    """Escaped HTML of one line of Markdown: `code`, **bold** and [links](url)."""
    from markupsafe import Markup

    out = html.escape(text, quote=True)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)
    out = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', out)
    return Markup(out)


def cell_text(md: str) -> str:
    """The text a browser shows for one Markdown cell (inline markup removed)."""
    return re.sub(r"\[([^\]]+)\]\([^)\s]+\)", r"\1", md.replace("`", "").replace("**", ""))


@dataclass
class Section:
    id: str
    title: str
    blocks: list[Block]


def sections(blocks: list[Block], prefix: str = "") -> tuple[str, list[Section]]:
    """(title of the `#` heading, the blocks grouped under their `##` headings)."""
    title, out = "", [Section(f"{prefix}intro", "", [])]
    for b in blocks:
        if b.kind == "heading" and b.level == 1 and not title:
            title = b.text
        elif b.kind == "heading" and b.level <= 2:
            slug = re.sub(r"[^a-z0-9]+", "-", b.text.lower()).strip("-") or "section"
            sid, k = f"{prefix}{slug}", 2
            while any(s.id == sid for s in out):
                sid, k = f"{prefix}{slug}-{k}", k + 1
            out.append(Section(sid, b.text, []))
        else:
            out[-1].blocks.append(b)
    return title, [s for s in out if s.blocks or s.title]


# ----------------------------------------------------------------------------- figures
def figure_uri(path: Path) -> tuple[str, str]:
    """(data: URI, note) of a PNG; figures wider than MAX_FIGURE_WIDTH px or larger than
    MAX_FIGURE_BYTES are resized and palette-quantized, so that a page stays small."""
    data = path.read_bytes()
    png = data[:8] == b"\x89PNG\r\n\x1a\n"
    width = int.from_bytes(data[16:20], "big") if png else 0
    if png and len(data) <= MAX_FIGURE_BYTES and width <= MAX_FIGURE_WIDTH:
        return "data:image/png;base64," + base64.b64encode(data).decode("ascii"), ""
    from PIL import Image

    img = Image.open(io.BytesIO(data))
    img.load()
    w0, h0 = img.size
    w = min(w0, MAX_FIGURE_WIDTH)
    while True:
        small = img if w == w0 else img.resize((w, max(1, round(h0 * w / w0))), Image.LANCZOS)
        buf = io.BytesIO()
        small.convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE).save(buf, "PNG", optimize=True)
        if buf.tell() <= MAX_FIGURE_BYTES or w <= 400:
            break
        w = max(400, int(w * min(0.8, 0.95 * math.sqrt(MAX_FIGURE_BYTES / buf.tell()))))  # bytes ~ pixels
    note = f"downsampled for this page from {w0}×{h0} px to {small.size[0]}×{small.size[1]} px; the original is {path.name} in the run's folder"
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii"), note


def _attach_figures(blocks: list[Block], folder: Path) -> set[str]:
    used = set()
    for b in blocks:
        if b.kind == "image":
            used.add(b.src)
            p = folder / b.src
            if p.is_file():
                try:
                    b.uri, b.note = figure_uri(p)
                except Exception as exc:  # an unreadable PNG must not lose the whole page
                    b.note = f"{b.src}: cannot be read ({exc})"
            else:
                b.note = f"{b.src}: not in {folder} (run with --plots to make the figures)"
    return used


# ----------------------------------------------------------------------------- provenance, scenario
def _seeds_text(seeds) -> str:
    s = sorted(int(x) for x in seeds)
    if s and s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}–{s[-1]} ({len(s)} seeds)"
    return ", ".join(map(str, s)) or "—"


def provenance_rows(doc: dict) -> list[tuple[str, str]]:
    """run.json as (what, value) rows for the page."""
    rows = []
    mb = doc.get("magbench", {})
    commit = mb.get("commit")
    rows.append(("magbench", f"{mb.get('version', '?')}, commit {commit or 'none (no git checkout)'}"
                 + (" (work tree had uncommitted changes)" if mb.get("dirty") else "")))
    rows.append(("Python", str(doc.get("python", "?"))))
    pk = doc.get("packages") or {}
    rows.append(("packages", ", ".join(f"{k} {v}" for k, v in pk.items() if v) or "—"))
    blas = doc.get("blas") or []
    rows.append(("BLAS", "; ".join(f"{b.get('internal_api')} {b.get('version')}, {b.get('num_threads')} thread(s)"
                                  + (f", {b['architecture']}" if b.get("architecture") else "") for b in blas) or "—"))
    m = doc.get("machine") or {}
    rows.append(("machine", f"{m.get('cpu', '?')}, {m.get('cores', '?')} core(s), {m.get('platform', '?')}"))
    cmd = doc.get("command")
    if cmd:
        rows.append(("command", " ".join(shlex.quote(str(c)) for c in cmd)))
    if "seeds" in doc:
        rows.append(("seeds", _seeds_text(doc["seeds"])))
    rows.append(("scenario digest", str(doc.get("scenario_digest", "—"))))
    rows.append(("started / finished (UTC)", f"{doc.get('started_utc', '?')} / {doc.get('finished_utc', '?')}"))
    known = {"format", "magbench", "python", "packages", "blas", "machine", "command", "seeds", "scenario_digest",
             "started_utc", "finished_utc"}
    rows += [(k, json.dumps(v)) for k, v in doc.items() if k not in known]
    return rows


def find_scenario(folder: Path, name: str, provenance: dict | None, hint: str | Path | None = None) -> Path | None:
    """The scenario YAML a run folder was made from: `hint` (run --html knows it), the .yaml
    in run.json's command, or scenarios/<name>.yaml beside the results tree or the working
    folder; only a file whose name: (or file stem) is the folder's name is taken."""
    import yaml

    cands: list[Path] = [Path(hint)] if hint else []
    roots = [folder.resolve().parent.parent, Path.cwd()]
    for arg in (provenance or {}).get("command") or []:
        if str(arg).endswith((".yaml", ".yml")):
            p = Path(arg)
            cands += [p] if p.is_absolute() else [r / p for r in roots]
    cands += [r / "scenarios" / f"{name}.yaml" for r in roots]
    for p in cands:
        try:
            raw = yaml.safe_load(p.read_text())
        except Exception:
            continue
        if isinstance(raw, dict) and str(raw.get("name", p.stem)) == name:
            return p
    return None


def _shown(path: Path) -> str:
    """A path as the page shows it: relative to the working folder where it is under it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _digest_note(text: str, provenance: dict | None) -> str:
    import yaml

    if not provenance or not provenance.get("scenario_digest"):
        return "No run.json: whether this file is the one that was run cannot be checked."
    try:
        raw = yaml.safe_load(text)
        digest = scenario_digest({k: v for k, v in raw.items() if k != "sweep"})
    except Exception:
        return "This file cannot be parsed."
    if digest == provenance["scenario_digest"]:
        return f"Its digest {digest} is the one in run.json: this is the scenario that was run."
    return (f"Its digest {digest} differs from run.json's {provenance['scenario_digest']}: "
            "the file has changed since this run.")


# ----------------------------------------------------------------------------- pages
def _env():
    from jinja2 import Environment, PackageLoader, select_autoescape

    env = Environment(loader=PackageLoader("magbench.report", "templates"), autoescape=select_autoescape(["html", "j2"]),
                      trim_blocks=True, lstrip_blocks=True)
    env.filters["md"] = inline
    env.globals.update(COLLAPSE_ROWS=COLLAPSE_ROWS, COLLAPSE_ITEMS=COLLAPSE_ITEMS)
    return env


def _read_trials(folder: Path) -> pd.DataFrame:
    csv = folder / "trials.csv"
    if not csv.is_file():
        raise MagbenchInputError(f"{csv}: no trials.csv (not a folder `magbench run` wrote)")
    try:
        t = read_trials(csv)
    except FormatVersionError:
        raise
    except Exception as exc:
        raise MagbenchInputError(f"{csv}: cannot be read as a trials table ({exc})") from None
    missing = [c for c in ("estimator", "seed", "status") if c not in t]
    if missing:
        raise MagbenchInputError(f"{csv}: no column {', '.join(missing)} (not a trials.csv of `magbench run`)")
    return t


def _provenance(folder: Path) -> dict | None:
    p = folder / "run.json"
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
        return doc if isinstance(doc, dict) else None
    except (OSError, ValueError):
        return None


def scenario_context(folder: str | Path, scenario_file: str | Path | None = None, index: str | None = None) -> dict:
    """Everything a scenario page shows, from the run folder (trials.csv, tables.md, timing.md,
    run.json, PNGs) and the scenario YAML."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MagbenchInputError(f"{folder}: not a folder")
    trials = _read_trials(folder)
    name = folder.resolve().name
    prov = _provenance(folder)
    md = folder / "tables.md"
    blocks = parse_markdown(md.read_text(encoding="utf-8", errors="replace")) if md.is_file() else []
    used = _attach_figures(blocks, folder)
    title, secs = sections(blocks, prefix="md-")  # ids apart from the page's own (provenance, ...)
    others = []
    for png in sorted(folder.glob("*.png")):
        if png.name not in used:
            b = Block("image", png.name, src=png.name)
            _attach_figures([b], folder)
            others.append(b)
    timing_md = folder / "timing.md"
    timing = parse_markdown(timing_md.read_text(encoding="utf-8", errors="replace")) if timing_md.is_file() else []
    yaml_path = find_scenario(folder, name, prov, scenario_file)
    yaml_text = yaml_path.read_text(encoding="utf-8", errors="replace") if yaml_path else None
    status = trials.status.value_counts().to_dict() if "status" in trials else {}
    return {
        "name": name, "title": title or name, "folder": str(folder), "index": index,
        "has_tables": md.is_file(), "sections": secs, "other_figures": others,
        "timing": [b for b in timing if b.kind != "heading"], "has_timing": timing_md.is_file(),
        "provenance": provenance_rows(prov) if prov else None,
        "scenario_path": _shown(yaml_path) if yaml_path else None, "scenario_yaml": yaml_text,
        "scenario_note": _digest_note(yaml_text, prov) if yaml_path else "",
        "n_trials": len(trials), "n_failed": int(status.get("failed", 0)),
        "n_not_converged": int(sum(v for k, v in status.items() if k not in ("converged", "failed"))),
        "failed_section": next((s.id for s in secs if "converge" in s.title.lower() or "fail" in s.title.lower()), None),
    }


def scenario_page(folder: str | Path, scenario_file: str | Path | None = None, index: str | None = None) -> str:
    """The HTML page of one run folder; index: relative link back to the index, if any."""
    return _env().get_template("scenario.html.j2").render(**scenario_context(folder, scenario_file, index))


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_scenario_page(folder: str | Path, scenario_file: str | Path | None = None,
                        out: str | Path | None = None) -> Path:
    """Write a run folder's page (default: index.html beside its tables.md)."""
    path = Path(out) if out else Path(folder) / PAGE
    _write(path, scenario_page(folder, scenario_file))
    return path


# ----------------------------------------------------------------------------- index
def headline(trials: pd.DataFrame) -> tuple[str, str | None, str | None]:
    """(kind, metric column, metric label) of a run for the index: the first of its problem
    kind's headline metrics (registry.headlines) that the run has; arrays only the first
    (‖E13 err‖, which needs the truth); sweeps no single number."""
    kind = registry.run_kind(trials)
    if markdown._swept(trials):
        return ("sweep", None, None)
    heads = registry.headlines(kind)
    for col, label in heads[:1] if kind == "array" else heads:
        if col in trials and trials[col].notna().any():
            return (kind, col, label)
    return (kind, None, None)


def index_row(folder: Path, href: str) -> dict:
    """One scenario's row of the index: a cell per estimator and the best (paired test)."""
    t = _read_trials(folder)
    kind, col, label = headline(t)
    cells = {}
    best, best_note = None, ""
    estimators = list(dict.fromkeys(map(str, t.estimator))) if "estimator" in t else []
    for est in estimators:
        g = t[t.estimator.astype(str) == est]
        if col is None:
            cells[est] = {"text": "sweep" if kind == "sweep" else "—", "value": ""}
            continue
        ok = g[g.status != "failed"][col]
        v = ok.dropna().to_numpy(dtype=float)
        med, _, ci = markdown._med(ok).partition(" [")
        cells[est] = {"text": med, "ci": f"[{ci}" if ci else "", "value": f"{float(np.median(v)):.6g}" if v.size else "",
                      "failed": int((g.status == "failed").sum())}
    if col is not None:
        pairs = markdown.paired_rows(t, ((col, label),))
        if pairs and pairs[0]["significant"]:
            r = pairs[0]
            best = r["better"]
            best_note = f"lower than {r['worse']} (Wilcoxon p = {r['p']:.2g}, {r['n']} seeds)"
    prov = _provenance(folder)
    return {"name": folder.name, "href": href, "kind": kind, "metric": label or ("sweep" if kind == "sweep" else "—"),
            "seeds": int(t.seed.nunique()) if "seed" in t else 0, "cells": cells, "best": best,
            "best_note": best_note, "finished": (prov or {}).get("finished_utc"),
            "commit": ((prov or {}).get("magbench") or {}).get("commit")}


def write_report(results_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """`magbench report`: for a results tree, the index at `out` (default RESULTS_DIR/index.html)
    and each scenario's page at <out's folder>/<scenario>/index.html; for one run folder, its
    page at `out` (default beside its tables.md). Returns the files written, index first."""
    root = Path(results_dir)
    if not root.is_dir():
        raise MagbenchInputError(f"{root}: not a folder of results")
    if (root / "trials.csv").is_file():
        return [write_scenario_page(root, out=out)]
    folders = sorted(p.parent for p in root.glob("*/trials.csv"))
    if not folders:
        raise MagbenchInputError(f"{root}: no trials.csv, neither here nor in a <scenario>/ folder under it")
    index = Path(out) if out else root / "index.html"
    written, rows = [index], []
    for f in folders:
        page = index.parent / f.name / PAGE
        _write(page, scenario_page(f, index=f"../{index.name}"))
        written.append(page)
        try:
            rows.append(index_row(f, f"{f.name}/{PAGE}"))
        except (KeyError, ValueError, TypeError) as exc:  # a trials.csv without the runner's columns
            raise MagbenchInputError(f"{f / 'trials.csv'}: not a trials table of `magbench run` ({exc!r})") from None
    estimators = list(dict.fromkeys(e for r in rows for e in r["cells"]))
    uses = {e: markdown._uses(e) for e in estimators}  # what each used beyond the readings: beside the ranking
    text = _env().get_template("index.html.j2").render(rows=rows, estimators=estimators, uses=uses, root=str(root),
                                                       level=f"{markdown.stats.LEVEL:.0%}", alpha=markdown.stats.ALPHA)
    _write(index, text)
    return written
