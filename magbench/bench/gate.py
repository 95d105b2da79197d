"""Accuracy regression gate: compare a run's accuracy with a committed baseline.

The baseline file (JSON) holds, per scenario and estimator, the median over seeds of each
accuracy metric, the success rate, each CRLB efficiency, and the bound itself; per metric its
tolerance. A metric regresses when it is worse than the baseline by more than
max(abs, rel * |baseline|): larger for lower-is-better metrics, smaller for higher-is-better
ones, and different in either direction for the bound (a changed bound is changed physics).
Timing is never gated: it depends on the machine.

Which metrics are gated, their direction, tolerance and absolute floor come from
magbench.analysis.registry (rel 5 % for errors and scores, 10 % for efficiencies and the success rate,
1 % either way for the bounds; no gated metric may allow more than 10 %: a 10 % regression
must fail). The floors are round-off levels only (a value at ~0, where a relative test is
meaningless).
"""

from __future__ import annotations

import json
import math
import os
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..analysis import registry
from ..analysis.stats import efficiency
from ..errors import MagbenchInputError
from ..io.digest import scenario_digest
from ..io.results import BASELINE_FORMAT, check_format

REL_MAX = 0.10  # no gated metric may allow more than this relative worsening
BOUND_ROW = "CRLB (full model)"  # the pseudo-estimator under which the bounds are stored


def direction(metric: str) -> str:
    """'lower', 'higher' (is better) or 'both' (any change beyond the tolerance fails), from
    the registry; a metric it does not know (a baseline from another magbench) is lower-is-better."""
    return registry.direction(metric) or "lower"


def _groups(trials: pd.DataFrame):
    """(label, rows) per estimator, and per sweep point where the run was a sweep: the columns
    that are not registered columns are swept values."""
    swept = registry.swept_columns(trials)
    for keys, g in trials.groupby(swept + ["estimator"], sort=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        where = ", ".join(f"{c}={v}" for c, v in zip(swept, keys[:-1], strict=True))
        yield (f"{keys[-1]} @ {where}" if where else str(keys[-1])), g


def summarize(trials: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Per estimator (and sweep point): median over seeds of each accuracy metric, the success
    rate and each CRLB efficiency; under BOUND_ROW (per sweep point) the bounds' RMS over seeds.
    The metrics are the registry's gated ones of the trials' problem kind."""
    kind = registry.run_kind(trials)
    gated, bounds = [c.name for c in registry.gated(kind)], [c.name for c in registry.bounds(kind)]
    effs = registry.efficiencies(kind)
    out = {}
    for est, g in _groups(trials):
        ok = g[g.status != "failed"]
        m = {k: float(np.median(ok[k].dropna())) for k in gated if k in ok and ok[k].notna().any()}
        m["success_rate"] = float((g.status == "converged").mean())
        for name, (err, bound) in effs.items():
            if err in ok and bound in ok:
                eta = efficiency(ok[err], ok[bound])[0]
                if math.isfinite(eta):
                    m[name] = float(eta)
        out[str(est)] = m
        where = str(est).partition(" @ ")[2]
        row = f"{BOUND_ROW} @ {where}" if where else BOUND_ROW
        one = g.drop_duplicates("seed")
        bounds = {k: float(np.sqrt(np.mean(one[k].dropna() ** 2))) for k in bounds if k in one and one[k].notna().any()}
        if bounds and row not in out:
            out[row] = bounds
    return out


def make_baseline(entries: list[tuple[Path, object, pd.DataFrame, int]], out: Path) -> dict:
    """entries: (scenario file, Scenario, trials, seeds) -> the baseline document (also written)."""
    doc = {"format": BASELINE_FORMAT, "tolerances": registry.tolerances(), "scenarios": {}}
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


def _remake_command(path: Path, doc) -> str:
    """`magbench baseline` with the scenario files (and seeds) a baseline document names."""
    entries = [sc for sc in (doc.get("scenarios") or {}).values() if isinstance(sc, dict) and "file" in sc] \
        if isinstance(doc, dict) and isinstance(doc.get("scenarios"), dict) else []
    if not entries:
        return f"magbench baseline SCENARIO.yaml ... --out {path}"
    files = [os.path.normpath(Path(path).parent / sc["file"]) for sc in entries]
    seeds = {sc.get("seeds") for sc in entries}
    return shlex.join(["magbench", "baseline", *files, *(["--seeds", str(seeds.pop())] if len(seeds) == 1 else []),
                       "--out", str(path)])


def load_baseline(path: Path) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise MagbenchInputError(f"{path}: cannot read the baseline ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise MagbenchInputError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    check_format(path, doc.get("format") if isinstance(doc, dict) else None, BASELINE_FORMAT,
                 _remake_command(path, doc))
    for name, sc in doc.get("scenarios", {}).items():
        for key in ("file", "seeds", "estimators", "metrics"):
            if key not in sc:
                raise MagbenchInputError(f"{path}: scenarios.{name}.{key}: missing value")
    for metric, tol in doc.get("tolerances", {}).items():
        if not isinstance(tol, dict) or not {"rel", "abs"} <= set(tol):
            raise MagbenchInputError(f"{path}: tolerances.{metric}: needs rel and abs")
        if not 0 <= tol["rel"] <= REL_MAX:
            raise MagbenchInputError(f"{path}: tolerances.{metric}.rel: must be within 0 and {REL_MAX:g} "
                                     f"(a larger slack lets a {REL_MAX:.0%} regression through), got {tol['rel']}")
        if tol["abs"] > registry.floor(metric):
            raise MagbenchInputError(f"{path}: tolerances.{metric}.abs: {tol['abs']:g} is above the round-off "
                                     f"floor {registry.floor(metric):g} of magbench.analysis.registry")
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
    tols = {**registry.tolerances(), **doc.get("tolerances", {})}
    now = summarize(trials)
    out = []
    for est, metrics in base.items():
        cur = now.get(est, {})
        for metric, b in metrics.items():
            tol = tols.get(metric, {"rel": registry.REL, "abs": 0.0})
            c = cur.get(metric, math.nan)
            margin = max(tol["abs"], tol["rel"] * abs(b))
            side = direction(metric)
            if side == "higher":
                allowed, bad = b - margin, not (c >= b - margin)
            elif side == "lower":
                allowed, bad = b + margin, not (c <= b + margin)
            else:
                allowed, bad = margin, not (abs(c - b) <= margin)
            out.append(Comparison(name, est, metric, b, c, allowed, bad))
    return out


def table(rows: list[Comparison], only_regressions: bool) -> str:
    shown = [r for r in rows if r.regressed] if only_regressions else rows
    lines = ["| scenario | estimator | metric | baseline | now | allowed | change | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for r in shown:
        change = (r.current - r.baseline) / abs(r.baseline) * 100 if r.baseline else math.nan
        verdict = ("CHANGED" if direction(r.metric) == "both" else "REGRESSED") if r.regressed else "ok"
        bound = {"higher": "≥", "lower": "≤", "both": "± "}[direction(r.metric)]
        lines.append(f"| {r.scenario} | {r.estimator} | {r.metric} | {r.baseline:.6g} | {r.current:.6g} | "
                     f"{bound}{r.allowed:.6g} | {change:+.2f} % | {verdict} |")
    return "\n".join(lines)
