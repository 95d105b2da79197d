"""Tables a researcher reads: the paper's Table 3 (C_T) and Table 4 (errors), timing, files.

Results are data first (trials.csv, estimates.json); this module only presents them. Accuracy
tables (tables.md) hold no timings, so that rerunning a scenario does not churn them; timings
go to timing.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

# The reference paper's own numbers for its section-3 simulation (paper.md), one random draw.
PAPER = {
    "ct": {"theory": (221.025, 0.719), "raw": (6850.800, 1701.194), "ti": (206.814, 0.383), "vmf": (17.875, 5.338)},
    "errors": {"ti": (0.0008, 32.374, 0.0009, 22.0445), "vmf": (15.535, 40993.94, 12.002, 31582.08)},
}


def _paper_key(estimator: str) -> str | None:
    base = estimator.split("[")[0]
    return "vmf" if base == "vmf" else ("ti" if base.startswith("ti") else None)


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    ax = abs(x)
    if ax != 0 and (ax < 1e-3 or ax >= 1e6):
        return f"{x:.{digits}e}"
    return f"{x:.{digits}f}" if ax < 100 else f"{x:.{max(digits - 2, 1)}f}"


def _med(values: pd.Series, digits: int = 3) -> str:
    """median [min – max] over seeds, or the single value."""
    v = values.dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "—"
    if v.size == 1:
        return _fmt(v[0], digits)
    return f"{_fmt(float(np.median(v)), digits)} [{_fmt(v.min(), digits)} – {_fmt(v.max(), digits)}]"


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def ct_table(trials: pd.DataFrame, paper: bool) -> str:
    one = trials.drop_duplicates("seed")
    header = ["C_T (nT/m)", "mean", "RMS about mean"] + (["paper mean", "paper RMS"] if paper else [])

    def row(name, mean, rms, key):
        r = [name, _med(mean), _med(rms)]
        if paper:
            r += [_fmt(PAPER["ct"][key][0]), _fmt(PAPER["ct"][key][1])] if key else ["", ""]
        return r

    rows = [row("theory (true fields)", one.ct_theory_mean, one.ct_theory_rms, "theory"),
            row("raw (uncalibrated)", one.ct_raw_mean, one.ct_raw_rms, "raw")]
    for est, g in trials.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        rows.append(row(est, ok.ct_mean, ok.ct_rms, _paper_key(est)))
    return _table(header, rows)


def error_table(trials: pd.DataFrame, paper: bool) -> str:
    header = ["estimator", "converged", "‖T13 err‖", "‖E13 err‖ nT", "‖T24 err‖", "‖E24 err‖ nT",
              "tensor RMSE nT/m"]
    rows = []
    for est, g in trials.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        rows.append([est, f"{(g.status == 'converged').sum()}/{len(g)}", _med(ok.err_T13, 4), _med(ok.err_E13),
                     _med(ok.err_T24, 4), _med(ok.err_E24), _med(ok.tensor_rmse)])
    one = trials.drop_duplicates("seed")
    rows.append(["true T/E (floor)", "", "0", "0", "0", "0", _med(one.tensor_rmse_true_params)])
    if paper:
        for key, vals in PAPER["errors"].items():
            rows.append([f"paper {key.upper()}", "", *(_fmt(v, 4) for v in vals), ""])
    return _table(header, rows)


def status_lines(trials: pd.DataFrame) -> list[str]:
    bad = trials[trials.status != "converged"]
    return [f"- {r.estimator}, seed {r.seed}: {r.status} — {r.message}" for r in bad.itertuples()]


def timing_table(trials: pd.DataFrame) -> str:
    header = ["estimator", "median fit_s (ms)", "median build_s (ms), first trial", "median iterations",
              "median nfev"]
    rows = []
    for est, g in trials.groupby("estimator", sort=False):
        rows.append([est, _fmt(1e3 * float(g.fit_s.median()), 2), _fmt(1e3 * float(g.build_s.iloc[0]), 1),
                     _fmt(float(g.iterations.median()), 0), _fmt(float(g.nfev.median()), 0)])
    return _table(header, rows)


def render(result, seeds: int) -> tuple[str, str]:
    """(tables.md text, timing.md text)."""
    scn = result.scenario
    paper = scn.raw.get("compare_with") == "paper"
    t = result.trials
    lines = [f"# {scn.name}: {seeds} seed(s), base seed {scn.seed}",
             "", "Median over seeds [min – max]. Errors are L2 (Frobenius) norms of estimate − truth; "
             "tensor RMSE is against the true point gradient at the array centre." +
             (" Paper columns: the reference paper's own values (one random draw)." if paper else ""),
             "", "## C_T (paper Table 3)", "", ct_table(t, paper),
             "", "## Parameter and tensor errors (paper Table 4)", "", error_table(t, paper)]
    notes = status_lines(t)
    if notes:
        lines += ["", "## Trials that did not converge", "", *notes]
    timing = "\n".join([f"# {scn.name}: timing (this machine; not gated, not reproducible)", "",
                        timing_table(t)])
    return "\n".join(lines) + "\n", timing + "\n"


def write(result, out_dir: str | Path, seeds: int) -> Path:
    """Write trials.csv, estimates.json, tables.md and timing.md under out_dir/<scenario>/."""
    d = Path(out_dir) / result.scenario.name
    d.mkdir(parents=True, exist_ok=True)
    tables, timing = render(result, seeds)
    files = {
        "trials.csv": result.trials.to_csv(index=False, float_format="%.10g"),
        "estimates.json": json.dumps(result.estimates, indent=1),
        "tables.md": tables,
        "timing.md": timing,
    }
    for name, text in files.items():
        tmp = d / (name + ".tmp")
        tmp.write_text(text)
        tmp.replace(d / name)  # atomic: a killed run leaves the previous complete file
    return d
