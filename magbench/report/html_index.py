"""The index of a results tree (`magbench report RESULTS_DIR`): each scenario's headline metric
per estimator, from trials.csv, with the cells of the tables (report.cells.med: the same median
and bootstrap interval) and the best of a scenario from their paired test (report.paired)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis import registry, stats
from ..errors import MagbenchInputError
from .cells import med, uses
from .html_pages import (
    PAGE,
    _env,
    _provenance,
    _read_trials,
    _write,
    scenario_page,
    write_scenario_page,
)
from .paired import paired_rows


def headline(trials: pd.DataFrame) -> tuple[str, str | None, str | None]:
    """(kind, metric column, metric label) of a run for the index: the first of its problem
    kind's headline metrics (registry.headlines) that the run has; arrays only the first
    (‖E13 err‖, which needs the truth); sweeps no single number."""
    kind = registry.run_kind(trials)
    if registry.swept_columns(trials):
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
        median, _, ci = med(ok).partition(" [")
        cells[est] = {"text": median, "ci": f"[{ci}" if ci else "", "value": f"{float(np.median(v)):.6g}" if v.size else "",
                      "failed": int((g.status == "failed").sum())}
    if col is not None:
        pairs = paired_rows(t, ((col, label),))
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
    used = {e: uses(e) for e in estimators}  # what each used beyond the readings: beside the ranking
    text = _env().get_template("index.html.j2").render(rows=rows, estimators=estimators, uses=used, root=str(root),
                                                       level=f"{stats.LEVEL:.0%}", alpha=stats.ALPHA)
    _write(index, text)
    return written
