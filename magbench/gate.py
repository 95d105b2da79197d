"""Accuracy regression gate: compare a run's accuracy with a committed baseline.

The baseline file (JSON) holds, per scenario and estimator, the median over seeds of each
accuracy metric and the success rate, and per metric its tolerance. A metric regresses when it
is worse than the baseline by more than max(abs, rel * |baseline|). Timing is never gated: it
depends on the machine, and gates on it flap on shared CI runners.

Why these default tolerances: for given seeds the accuracy columns are bit-identical on one
platform (tests enforce it), but another BLAS or CPU changes round-off, and on ill-conditioned
problems (TI under the paper's three turns) a solver that stops at its iteration limit moves:
we measured a 3e-5 relative change of a median E error from a change of evaluation order alone.
5 % relative is far above that and far below the differences between methods we report.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import MagbenchInputError

FORMAT = "magbench-baseline-1"
LOWER_IS_BETTER = ("err_T13", "err_E13", "err_T24", "err_E24", "ct_rms", "tensor_rmse",
                   # per-sensor runs (recordings: no truth; scored on held-out blocks)
                   "mag_rms_fit", "mag_rms_holdout", "world_rms_fit", "world_rms_holdout", "field_rmse")
DEFAULT_TOLERANCES = {
    "err_T13": {"rel": 0.05, "abs": 1e-6},
    "err_T24": {"rel": 0.05, "abs": 1e-6},
    "err_E13": {"rel": 0.05, "abs": 0.01},  # nT
    "err_E24": {"rel": 0.05, "abs": 0.01},  # nT
    "ct_rms": {"rel": 0.05, "abs": 0.01},  # nT/m
    "tensor_rmse": {"rel": 0.05, "abs": 0.01},  # nT/m
    # Per-sensor scores, nT. On real recordings (|B| 43 000 nT, noise floor 70-480 nT) 1 nT is
    # far below any difference between methods; field_rmse is against the truth (0.1 nT noise).
    "mag_rms_fit": {"rel": 0.05, "abs": 1.0},
    "mag_rms_holdout": {"rel": 0.05, "abs": 1.0},
    "world_rms_fit": {"rel": 0.05, "abs": 1.0},
    "world_rms_holdout": {"rel": 0.05, "abs": 1.0},
    "field_rmse": {"rel": 0.05, "abs": 0.01},
    # Fraction of seeds converged; may drop by at most one seed in ten.
    "success_rate": {"rel": 0.0, "abs": 0.1},
}


def scenario_digest(raw: dict) -> str:
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _groups(trials: pd.DataFrame):
    """(label, rows) per estimator, and per sweep point where the run was a sweep: the columns
    that are not runner columns are swept values."""
    from .runner import COLUMNS

    swept = [c for c in trials.columns if c not in COLUMNS]
    for keys, g in trials.groupby(swept + ["estimator"], sort=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        where = ", ".join(f"{c}={v}" for c, v in zip(swept, keys[:-1]))
        yield (f"{keys[-1]} @ {where}" if where else str(keys[-1])), g


def summarize(trials: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Per estimator (and sweep point): median over seeds of each accuracy metric, and the
    success rate."""
    out = {}
    for est, g in _groups(trials):
        ok = g[g.status != "failed"]
        m = {k: float(np.median(ok[k].dropna())) for k in LOWER_IS_BETTER if k in ok and ok[k].notna().any()}
        m["success_rate"] = float((g.status == "converged").mean())
        out[str(est)] = m
    return out


def make_baseline(entries: list[tuple[Path, object, pd.DataFrame, int]], out: Path) -> dict:
    """entries: (scenario file, Scenario, trials, seeds) -> the baseline document (also written)."""
    doc = {"format": FORMAT, "tolerances": DEFAULT_TOLERANCES, "scenarios": {}}
    from . import __version__

    doc["magbench_version"] = __version__
    for path, scn, trials, seeds in entries:
        doc["scenarios"][scn.name] = {
            "file": os.path.relpath(Path(path).resolve(), Path(out).resolve().parent),
            "digest": scenario_digest(scn.raw),
            "seeds": seeds,
            "estimators": list(dict.fromkeys(trials.estimator)),
            "metrics": summarize(trials),
        }
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(str(out) + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(out)
    return doc


def load_baseline(path: Path) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise MagbenchInputError(f"{path}: cannot read the baseline ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise MagbenchInputError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise MagbenchInputError(f"{path}: format: expected '{FORMAT}'")
    for name, sc in doc.get("scenarios", {}).items():
        for key in ("file", "seeds", "estimators", "metrics"):
            if key not in sc:
                raise MagbenchInputError(f"{path}: scenarios.{name}.{key}: missing value")
    for metric, tol in doc.get("tolerances", {}).items():
        if not isinstance(tol, dict) or not {"rel", "abs"} <= set(tol):
            raise MagbenchInputError(f"{path}: tolerances.{metric}: needs rel and abs")
    return doc


@dataclass
class Comparison:
    scenario: str
    estimator: str
    metric: str
    baseline: float
    current: float
    allowed: float  # the worst value that still passes
    regressed: bool


def compare(doc: dict, name: str, trials: pd.DataFrame) -> list[Comparison]:
    """Compare one scenario's trials with its baseline entry."""
    base = doc["scenarios"][name]["metrics"]
    tols = {**DEFAULT_TOLERANCES, **doc.get("tolerances", {})}
    now = summarize(trials)
    out = []
    for est, metrics in base.items():
        cur = now.get(est, {})
        for metric, b in metrics.items():
            tol = tols.get(metric, {"rel": 0.05, "abs": 0.0})
            c = cur.get(metric, math.nan)
            margin = max(tol["abs"], tol["rel"] * abs(b))
            if metric == "success_rate":
                allowed, bad = b - margin, not (c >= b - margin)
            else:
                allowed, bad = b + margin, not (c <= b + margin)
            out.append(Comparison(name, est, metric, b, c, allowed, bad))
    return out


def table(rows: list[Comparison], only_regressions: bool) -> str:
    shown = [r for r in rows if r.regressed] if only_regressions else rows
    lines = ["| scenario | estimator | metric | baseline | now | allowed | change | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for r in shown:
        change = (r.current - r.baseline) / abs(r.baseline) * 100 if r.baseline else math.nan
        verdict = "REGRESSED" if r.regressed else "ok"
        lines.append(f"| {r.scenario} | {r.estimator} | {r.metric} | {r.baseline:.6g} | {r.current:.6g} | "
                     f"{'≥' if r.metric == 'success_rate' else '≤'} {r.allowed:.6g} | {change:+.2f} % | {verdict} |")
    return "\n".join(lines)
