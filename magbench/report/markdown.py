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

from ..analysis import registry, stats
from ..bench.provenance import cite
from ..estimators import resolve
from ..io.estimator_spec import parse_estimator_list
from ..sim.survey import target_coordinate

# The reference paper's own numbers for its section-3 simulation (paper.md), one random draw.
PAPER = {
    "ct": {"theory": (221.025, 0.719), "raw": (6850.800, 1701.194), "ti": (206.814, 0.383), "vmf": (17.875, 5.338)},
    "errors": {"ti": {"err_T13": 0.0008, "err_E13": 32.374, "err_T24": 0.0009, "err_E24": 22.0445},
               "vmf": {"err_T13": 15.535, "err_E13": 40993.94, "err_T24": 12.002, "err_E24": 31582.08}},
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


MEDIAN_NOTE = (f"Median over seeds [{stats.LEVEL:.0%} bootstrap interval of the median, seeds resampled "
               f"{stats.BOOTSTRAP_RESAMPLES} times]")


def _med(values: pd.Series, digits: int = 3) -> str:
    """median [95 % bootstrap interval of the median] over seeds, or the single value."""
    v = values.dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "—"
    if v.size == 1 or v.min() == v.max():
        return _fmt(v[0], digits)
    med, lo, hi = stats.median_ci(v)
    return f"{_fmt(med, digits)} [{_fmt(lo, digits)} – {_fmt(hi, digits)}]"


def _shown(trials: pd.DataFrame, table: str, kind: str | None = None) -> list[registry.Column]:
    """The registry's columns of one report table that the trials have; an optional one only
    where some row has a value."""
    return [c for c in registry.columns(kind, table=table)
            if c.name in trials and (not c.optional or bool(trials[c.name].notna().any()))]


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def ct_table(trials: pd.DataFrame, paper: bool) -> str:
    one = trials.drop_duplicates("seed")
    header = [f"C_T ({registry.column('ct_mean').unit})", "mean", "RMS about mean"] + (
        ["paper mean", "paper RMS"] if paper else [])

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
    """The paper's Table 4: per estimator the median of each of the registry's 'errors' columns,
    then the floors, the CRLB and the paper's numbers as rows."""
    cols = _shown(trials, "errors", "array")
    names = [c.name for c in cols]
    header = ["estimator", "converged", *(registry.heading(n) for n in names)]
    rows = []
    for est, g in trials.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        rows.append([est, f"{(g.status == 'converged').sum()}/{len(g)}", *(_med(ok[c.name], c.digits) for c in cols)])
    one = trials.drop_duplicates("seed")

    def row(text, cells):
        rows.append([text, "", *(cells.get(n, "") for n in names)])

    # the true parameters: no parameter error, and the tensor RMSE their differences leave
    row("true T/E (floor of T/E calibrations)", {**{f"err_{k}": "0" for k in ("T13", "E13", "T24", "E24")},
                                                 "tensor_rmse": _med(one.tensor_rmse_true_params)})
    if "tensor_rmse_differences" in one and one.tensor_rmse_differences.notna().any():
        row("true fields, no errors (floor of differences)", {"tensor_rmse": _med(one.tensor_rmse_differences)})
    if "crlb_E13" in one and one.crlb_E13.notna().any():
        cells = {c.name: _fmt(_rms(one[c.bound]), c.digits) for c in cols if c.bound and c.bound in one}
        if "tensor_rmse_model" not in names:  # the model tensor's bound, under the tensor RMSE
            cells["tensor_rmse"] = _fmt(_rms(one.crlb_tensor))
        row("CRLB (full model, root mean square over seeds)", cells)
    if paper:
        for key, vals in PAPER["errors"].items():
            row(f"paper {key.upper()}", {k: _fmt(v, 4) for k, v in vals.items()})
    return _table(header, rows)


def _rms(values: pd.Series) -> float:
    v = values.dropna().to_numpy(dtype=float)
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def efficiency_table(trials: pd.DataFrame) -> str:
    """efficiency = mean(CRLB^2) / mean(error^2) over seeds ± its standard error (delta method,
    stats.efficiency), per estimator and quantity (1: the estimator reaches the bound; above 1
    only for a biased estimator or one that knows more than the model, e.g. VMF's uniform
    field). The tensor bound is that of the model tensor, so only estimators that have one get
    a tensor efficiency."""
    pairs = list(registry.efficiencies("array").values())
    header = ["estimator", *(registry.column(bound).label for _, bound in pairs), "seeds"]
    rows = []
    for est, g in trials.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        cells = []
        n = 0
        for err, bound in pairs:
            eta, se, n_pair = stats.efficiency(ok[err], ok[bound]) if err in ok and bound in ok else (math.nan, math.nan, 0)
            n = max(n, n_pair)
            cells.append("—" if not n_pair else f"{eta:.3g} ± {se:.2g}" if math.isfinite(se) else f"{eta:.3g}")
        rows.append([est, *cells, str(n)])
    return _table(header, rows)


def headline_raw(kind: str) -> dict[str, str]:
    """{headline metric: the column of the raw readings' score of it} (registry.headlines)."""
    return {col: registry.column(col).raw for col, _ in registry.headlines(kind) if registry.column(col).raw}


def paired_rows(trials: pd.DataFrame, headlines, raw: dict | None = None) -> list[dict]:
    """Wilcoxon signed-rank tests over seeds between estimators adjacent in the order of their
    medians, per headline metric: is each step of the ranking more than seed noise?

    raw: {metric: column} of the uncalibrated readings' score, compared like an estimator
    ('raw (uncalibrated)'). Seeds where either side failed are left out of that pair.
    """
    out = []
    for col, label in headlines:
        if col not in trials or not trials[col].notna().any():
            continue
        series = {}
        for est, g in trials.groupby("estimator", sort=False):
            ok = g[g.status != "failed"].set_index("seed")[col]
            if ok.notna().any():
                series[est] = ok
        if raw and raw.get(col) in trials:
            series["raw (uncalibrated)"] = trials.drop_duplicates("seed").set_index("seed")[raw[col]]
        order = sorted(series, key=lambda k: float(np.nanmedian(series[k].to_numpy(dtype=float))))
        for a, b in zip(order, order[1:]):
            out.append({"metric": label, "better": a, "worse": b, **paired_difference(series[a], series[b])})
    return out


def paired_difference(x: pd.Series, y: pd.Series) -> dict:
    """The paired test of the tables between per-seed values x (the lower median) and y, matched
    on their index (seed, or sweep point and seed): {diff: median of x - y, n, p (Wilcoxon),
    material: |diff| >= stats.MATERIAL of x's median, significant: p < stats.ALPHA and material}."""
    x, y = x.align(y, join="inner")
    p, n, dmed = stats.paired_test(x.to_numpy(dtype=float), y.to_numpy(dtype=float))
    material = abs(dmed) >= stats.MATERIAL * abs(float(np.nanmedian(x.to_numpy(dtype=float)))) if n else False
    return {"diff": dmed, "n": n, "p": p, "material": material,
            "significant": bool(math.isfinite(p) and p < stats.ALPHA and material)}


def paired_table(rows: list[dict]) -> str:
    header = ["metric", "lower median", "next", "median paired difference", "seeds", "p (Wilcoxon)", "verdict"]
    body = []
    for r in rows:
        verdict = ("lower" if r["significant"] else
                   "no verdict (< 6 seeds or no difference)" if not math.isfinite(r["p"]) else
                   f"same within {stats.MATERIAL:.0%}" if not r["material"] else "not distinguishable")
        body.append([r["metric"], r["better"], r["worse"], _fmt(r["diff"]), str(r["n"]),
                     "—" if not math.isfinite(r["p"]) else f"{r['p']:.2g}", verdict])
    return _table(header, body)


def paired_section(trials: pd.DataFrame, headlines, raw: dict | None = None) -> list[str]:
    rows = paired_rows(trials, headlines, raw)
    if not rows:
        return []
    claims = [f"- {r['better']} better than {r['worse']} on {r['metric']} (p = {r['p']:.2g}, {r['n']} seeds)"
              for r in rows if r["significant"]]
    return ["", "## Paired comparisons", "",
            "Estimators in the order of their medians, each against the next one, per headline metric: "
            f"two-sided Wilcoxon signed-rank test over the seeds both ran (a seed where either failed is left out). "
            f"'lower' only where p < {stats.ALPHA:g} and the median paired difference is at least "
            f"{stats.MATERIAL:.0%} of the lower median (solvers of one objective differ by their stopping "
            "tolerances only); a claim 'A better than B' below is made only then.", "",
            paired_table(rows), "", *(claims or ["- No difference between adjacent estimators is significant."])]


def _estimator_class(label: str):
    """The class behind a trials label ('ti-scipy[jac=2-point]' -> TIScipy), or None when it
    cannot be imported here (a plug-in run elsewhere)."""
    try:
        return resolve(str(label).split("[")[0])
    except Exception:
        return None


def _options(label: str) -> dict:
    """The options of a trials label ('attitude-fit[gradient=none]' -> {'gradient': 'none'})."""
    try:
        return parse_estimator_list(str(label))[0].options
    except Exception:
        return {}


def uses_section(trials: pd.DataFrame) -> list[str]:
    """What each estimator of the run used beyond the readings (from its class metadata)."""
    rows = []
    for est in dict.fromkeys(trials.estimator):
        cls = _estimator_class(est)
        rows.append([f"`{est}`", "—", "—", "not declared"] if cls is None else
                    [f"`{est}`", cls.algorithm, cls.library, cls.uses_text(_options(est))])
    return ["", "## Estimators and the information they use", "",
            "A ranking is fair only beside this column: an estimator that starts from attitudes or knows "
            "‖B0‖ has information the others lack.", "",
            _table(["estimator", "algorithm", "solved by", "uses beyond the readings"], rows)]


def estimates_table(result) -> str:
    """The paper's Table 4 layout for the first seed: each estimator's T13, E13, T24, E24 and
    the truth of that draw (truth differs per seed, so no median of estimates is shown)."""
    first = min(e["seed"] for e in result.estimates) if result.estimates else None
    if first is None:
        return ""
    truth = result.truth_first_seed
    rows = []

    def mat(m):
        return "[" + "; ".join(" ".join(f"{v:+.4f}" for v in r) for r in np.atleast_2d(m)) + "]"

    def vec(v):
        return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"

    if truth is not None:
        rows.append(["truth", mat(truth.T13), vec(truth.E13), mat(truth.T24), vec(truth.E24)])
    for e in result.estimates:
        if e["seed"] == first:
            p = e["params"]
            rows.append([e["estimator"], mat(p["T13"]), vec(p["E13"]), mat(p["T24"]), vec(p["E24"])])
    return f"Seed {first}:\n\n" + _table(["", "T13", "E13 (nT)", "T24", "E24 (nT)"], rows)


def survey_table(trials: pd.DataFrame) -> str:
    """Per C_T profile without a calibration (truth, theory, raw) and per estimator: the median
    of each of the registry's 'survey' columns ('—' where a profile has no such column)."""
    cols = _shown(trials, "survey", "array")
    header = ["C_T profile", *(registry.heading(c.name, units="brackets") for c in cols)]
    one = trials.drop_duplicates("seed")
    rows = [[w, *(_med(one[f"{c.name}_{w}"]) if f"{c.name}_{w}" in one else "—" for c in cols)]
            for w in ("truth", "theory", "raw")]
    for est, g in trials.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        rows.append([est, *(_med(ok[c.name], c.digits) for c in cols)])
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


def _sensor_truth_columns(trials: pd.DataFrame) -> list[registry.Column]:
    """The registry's 'sensor_truth' columns that have values, where the data are simulated."""
    if not bool(trials.field_rmse_raw.notna().any()):
        return []
    return [c for c in _shown(trials, "sensor_truth", "sensor") if bool(trials[c.name].notna().any())]


def sensor_table(trials: pd.DataFrame, keys: tuple[str, ...] = ()) -> str:
    """Truth-free scores (nT) of each per-sensor calibration, raw readings first; fit and
    hold-out side by side. Truth columns where the data are simulated."""
    scores = _shown(trials, "sensor", "sensor")
    truth_cols = _sensor_truth_columns(trials)
    cols = scores + truth_cols
    header = [*keys, "", "converged", "samples fit / hold-out",
              *(registry.heading(c.name, omit=("nT",)) for c in cols)]  # the text states nT
    rows = []
    groups = trials.groupby(list(keys), sort=False) if keys else [((), trials)]
    for vals, g in groups:
        vals = vals if isinstance(vals, tuple) else (vals,)
        one = g.drop_duplicates("seed")
        n = f"{int(one.n_fit.median())} / {int(one.n_holdout.median())}"
        rows.append([*map(str, vals), "raw (uncalibrated)", "", n,
                     *(_med(one[c.raw], c.digits) if c.raw and c.raw in one else "" for c in cols)])
        for est, e in g.groupby("estimator", sort=False):
            ok = e[e.status != "failed"]
            rows.append([*map(str, vals), est, f"{(e.status == 'converged').sum()}/{len(e)}", n,
                         *(_med(ok[c.name], c.digits) for c in cols)])
    return _table(header, rows)


def streams_section(trials: pd.DataFrame, keys: tuple[str, ...] = (), sensor: bool = True) -> list[str]:
    """The time offset tau (ms) and world gradient G (nT/m) of the estimators that fit them:
    medians over trials with their intervals, and the median standard error beside each.
    sensor: a per-sensor run (whose scores use each estimator's own world model)."""
    cols = ["time_offset_ms", "G_xx"]
    if not any(c in trials and bool(trials[c].notna().any()) for c in cols):
        return []
    shown = _shown(trials, "streams")
    header = [*keys, "estimator", *(registry.heading(c.name, omit=("nT/m",)) for c in shown)]  # the text states nT/m
    rows = []
    groups = trials.groupby(list(keys), sort=False) if keys else [((), trials)]
    for vals, g in groups:
        vals = vals if isinstance(vals, tuple) else (vals,)
        for est, e in g.groupby("estimator", sort=False):
            ok = e[e.status != "failed"]
            if not any(bool(ok[c].notna().any()) for c in cols):
                continue
            rows.append([*map(str, vals), est, *(_med(ok[c.name], c.digits) for c in shown)])
    return ["", "## Stream time offset and field gradient", "",
            "τ: the offset between the attitude stream and the readings, fitted with the calibration (the reading "
            "at t goes with the attitude at t + τ; τ < 0: the readings lag). G: the world field's gradient, "
            "symmetric and traceless, nT/m, world axes (ENU), from the recorded positions. Standard errors are "
            "cluster-robust over 1 s blocks; a G entry several SE from zero is pinned down by the data. Where an "
            "estimator fits τ and G, its world RMS and ‖B‖ RMS are scored in its own world (attitudes at t + τ, "
            "b_w = b0 + G (p − p̄))." if sensor else
            "τ: the offset between the recorded attitude stream and the attitudes the estimator fitted "
            "(kinematics.stream_offset: the reading at t goes with the recorded attitude at t + τ). ml-joint's "
            "attitudes are unknowns, so τ does not enter its calibration; it is what the fit says of the recorder. "
            "Standard errors are cluster-robust over 1 s blocks.", "", _table(header, rows)]


def _magnitude_bound_text(t: pd.DataFrame) -> str:
    """The magnitude model's hard-iron CRLB and each magnitude fit's RMS error against it."""
    if "crlb_offset_magnitude" not in t or not bool(t.crlb_offset_magnitude.notna().any()):
        return ""
    parts = []
    for est, e in t.groupby("estimator", sort=False):
        cls = _estimator_class(est)
        if cls is None or getattr(cls, "determines_rotation", True) or not e.err_offset.notna().any():
            continue
        ratio = float(np.sqrt(np.nanmean((e.err_offset / e.crlb_offset_magnitude) ** 2)))
        parts.append(f"{est} {_fmt(ratio)}")
    text = (f" Hard-iron CRLB of the magnitude model (|B_cal| = F, F known: sphere-fit's): "
            f"{_med(t.drop_duplicates('seed').crlb_offset_magnitude)} nT")
    return text + (f"; RMS over trials of ‖o err‖ / CRLB: {', '.join(parts)}." if parts else ".")


def sensor_render(result, seeds: int, figures: list[str] = (), provenance: dict | None = None) -> tuple[str, str]:
    scn, t = result.scenario, result.trials
    rec = scn.recording
    recorded = rec is not None or getattr(scn.motion, "protocol", None) == "recorded"
    what = (f"recording {rec.format} `{rec.file}`" if rec and not result.sweep_keys else
            "recordings" if rec else "simulated single-sensor data")
    folds = (f"Trial k fits on the recording without its hold-out blocks ({rec.holdout_block_s:g} s blocks, "
             f"every {rec.holdout_every}th held out, starting at block k) and scores both parts."
             if rec and rec.holdout_every else "All samples are fitted; no hold-out.")
    # Rows dropped for a missing attitude, per recording (NaN for simulated data).
    per = t.groupby(list(result.sweep_keys), sort=False) if result.sweep_keys else [("", t)]
    counts = [(k[0] if isinstance(k, tuple) else k, int(g.dropped_rows.fillna(0).max())) for k, g in per]
    dropped = sum(c for _, c in counts)
    dropped_text = ", ".join(f"{c} ({k})" if k else str(c) for k, c in counts)
    lines = [f"# {scn.name}: per-sensor calibration, {what}, {seeds} trial(s)", "",
             f"{MEDIAN_NOTE.replace('seeds', 'trials')}, all in nT. ‖B‖ RMS: RMS of |B_cal| − reference (the scalar "
             "magnetometer where there is one, else the magnitude the estimator fixed, else the mean |B_cal| "
             "of the fitted samples). World RMS: RMS over samples and axes of R·B_cal − b_w, the calibrated "
             "field turned into the world frame by the recorded attitudes against the estimator's world field "
             "(its b_w, or its b0 + G (p − p̄) with the attitudes read at t + τ where it fits them; else one constant "
             "vector, the mean over the fitted samples; calibrations blind to rotation, such as the magnitude fits, "
             "after the constant rotation that best fits their fitted samples). " + folds +
             (f" Samples without a valid attitude dropped: {dropped_text}." if dropped > 0 else "") +
             (" Noise floor: the readings' white noise per axis from first differences, "
              f"{_med(t.drop_duplicates('seed').noise_floor)} nT (an upper bound where the field changes between "
              "samples); no calibration scores below it." if recorded else
              f" Noise: {_med(t.drop_duplicates('seed').noise_floor)} nT per axis (the scenario's, simulated)."
              + _magnitude_bound_text(t)),
             "", sensor_table(t, result.sweep_keys), *streams_section(t, result.sweep_keys), *uses_section(t)]
    if not result.sweep_keys:
        lines += paired_section(t, registry.headlines("sensor"), raw=headline_raw("sensor"))
    notes = status_lines(t)
    if notes:
        lines += ["", "## Trials that did not converge", "", *notes]
    if figures:
        lines += ["", "## Figures", "", *(f"![{f}]({f})" for f in figures)]
    timing = "\n".join([f"# {scn.name}: timing (this machine; not gated, not reproducible)", "", timing_table(t)])
    return "\n".join(lines) + "\n", timing + "\n"


def render(result, seeds: int, figures: list[str] = (), provenance: dict | None = None) -> tuple[str, str]:
    """(tables.md text, timing.md text); provenance: the run.json document, cited in one line."""
    tables, timing = _render(result, seeds, figures)
    if provenance is not None:
        head, _, rest = tables.partition("\n\n")
        tables = f"{head}\n\n{cite(provenance)}\n\n{rest}"
    return tables, timing


def _render(result, seeds: int, figures: list[str] = ()) -> tuple[str, str]:
    if registry.run_kind(result.trials) == "sensor":
        return sensor_render(result, seeds, figures)
    scn = result.scenario
    paper = scn.raw.get("compare_with") == "paper" and not result.sweep_keys
    t = result.trials
    if result.sweep_keys:
        lines = [f"# {scn.name}: sweep of {', '.join(result.sweep_keys)}, {seeds} seed(s) per point", "",
                 f"{MEDIAN_NOTE}. No paired tests across sweep points.", "", sweep_table(t, result.sweep_keys),
                 *uses_section(t)]
        notes = status_lines(t)
        if notes:
            lines += ["", "## Trials that did not converge", "", *notes]
        lines += ["", *(f"![{f}]({f})" for f in figures)]
        timing = f"# {scn.name}: timing (this machine; not gated)\n\n{timing_table(t)}\n"
        return "\n".join(lines) + "\n", timing
    lines = [f"# {scn.name}: {seeds} seed(s), base seed {scn.seed}",
             "", f"{MEDIAN_NOTE}. Errors are L2 (Frobenius) norms of estimate − truth; "
             "tensor RMSE is against the true point gradient at the array centre." +
             (" Paper columns: the reference paper's own values (one random draw)." if paper else ""),
             "", "## C_T (paper Table 3)", "", ct_table(t, paper),
             "", "## Parameter and tensor errors (paper Table 4)", "", error_table(t, paper),
             "", "## Estimates (paper Table 4 layout)", "", estimates_table(result),
             *streams_section(t, sensor=False), *uses_section(t),
             *paired_section(t, registry.headlines("array"), raw=headline_raw("array"))]
    if "crlb_E13" in t and t.crlb_E13.notna().any():
        lines += ["", "## Efficiency against the Cramér–Rao bound", "",
                  "mean(CRLB²) / mean(error²) over the seeds ± its standard error (delta method). The bound is that of the full measurement model "
                  "(every sensor's A and o, the field at the array to third order, the attitudes unknown, |B0| "
                  "known; `magbench/analysis/crlb.py`): 1 means no unbiased estimator could do better with these data. "
                  "The tensor bound is the model tensor's: only estimators with a model tensor have that column.", "",
                  efficiency_table(t)]
    if scn.survey is not None:
        lines += ["", "## Survey line (paper Fig. 11)", "",
                  "Each calibration applied to a survey with the same sensors. Peak position error: distance "
                  "along the line from the highest C_T (above the background median) to the target. "
                  "Peak-to-background: (C_T peak near the target − background median) / robust σ of the "
                  f"background (samples more than {scn.survey.background_beyond_m:g} m from the target).", "",
                  survey_table(t)]
    notes = status_lines(t)
    if notes:
        lines += ["", "## Trials that did not converge", "", *notes]
    if figures:
        lines += ["", "## Figures", "", *(f"![{f}]({f})" for f in figures)]
    timing = "\n".join([f"# {scn.name}: timing (this machine; not gated, not reproducible)", "",
                        timing_table(t)])
    return "\n".join(lines) + "\n", timing + "\n"


def write(result, out_dir: str | Path, seeds: int, plots: bool = False, provenance: dict | None = None) -> Path:
    """Write trials.csv, estimates.json, tables.md, timing.md and run.json (the provenance
    document, when given), and PNGs with plots=True, under out_dir/<scenario>/."""
    d = Path(out_dir) / result.scenario.name
    d.mkdir(parents=True, exist_ok=True)
    tables, timing = render(result, seeds, figures(result, d) if plots else (), provenance)
    files = {
        "trials.csv": result.trials.to_csv(index=False, float_format="%.10g"),
        "estimates.json": json.dumps(result.estimates, indent=1),
        "tables.md": tables,
        "timing.md": timing,
    }
    if provenance is not None:
        files["run.json"] = json.dumps(provenance, indent=1) + "\n"
    for name, text in files.items():
        tmp = d / (name + ".tmp")
        tmp.write_text(text)
        tmp.replace(d / name)  # atomic: a killed run leaves the previous complete file
    return d


# ----------------------------------------------------------------------------- sweeps and figures
def sweep_table(trials: pd.DataFrame, keys: tuple[str, ...]) -> str:
    header = [*keys, registry.heading("ct_theory_mean", "brackets"), "estimator", "converged", "median iterations",
              *(registry.heading(c, "brackets") for c in ("ct_rms", "tensor_rmse", "err_E13"))]
    rows = []
    for vals, g in trials.groupby(list(keys) + ["estimator"], sort=False):
        ok = g[g.status != "failed"]
        rows.append([*(str(v) for v in vals[:-1]), _med(g.drop_duplicates("seed").ct_theory_mean), str(vals[-1]),
                     f"{(g.status == 'converged').sum()}/{len(g)}", _fmt(float(ok.iterations.median()), 0),
                     _med(ok.ct_rms), _med(ok.tensor_rmse), _med(ok.err_E13)])
    return _table(header, rows)


def figures(result, out_dir: Path) -> list[str]:
    """Write PNG figures; returns their file names (for tables.md)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, written = result.trials, []
    s = result.ct_series
    if registry.run_kind(result.trials) == "sensor":
        return _sensor_figures(result, out_dir, plt)
    if s:
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        top.plot(s["raw"], color="0.4", label="raw (uncalibrated)")
        top.set_ylabel("C_T (nT/m)")
        top.legend(loc="upper right")
        if "theory" in s:
            bottom.plot(s["theory"], "k--", lw=1.5, label="theory (true fields)")
        for name, ct in s.items():
            if name not in ("raw", "theory") and not name.startswith("survey:"):
                bottom.plot(ct, lw=1, label=name)
        bottom.set_xlabel("sample (360 per turn for the paper's protocol)")
        bottom.set_ylabel("C_T (nT/m)")
        bottom.legend(loc="best", fontsize=8)
        fig.suptitle(f"{result.scenario.name}: C_T along the motion, first seed (paper Figs 5-6)")
        fig.tight_layout()
        fig.savefig(out_dir / "ct_along_motion.png", dpi=110)
        plt.close(fig)
        written.append("ct_along_motion.png")
    metrics = [(c, registry.heading(c, "brackets")) for c in ("err_T13", "err_E13", "tensor_rmse")]
    ok = t[t.status != "failed"]
    names = list(dict.fromkeys(ok.estimator))
    if names:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 4))
        for ax, (col, lab) in zip(axes, metrics):
            data = [ok[ok.estimator == n][col].dropna().to_numpy() for n in names]
            ax.boxplot(data, tick_labels=names)
            ax.set_yscale("log")
            ax.set_ylabel(lab)
            ax.set_xlabel("estimator")
            ax.tick_params(axis="x", rotation=30)
        from matplotlib.lines import Line2D

        axes[0].legend([Line2D([], [], color="tab:orange"), Line2D([], [], color="k")],
                       ["median over seeds", "box: quartiles, whiskers: 1.5 IQR"], fontsize=7, loc="best")
        per = " per sweep point" if result.sweep_keys else ""
        fig.suptitle(f"{result.scenario.name}: errors over {t.seed.nunique()} seed(s){per}")
        fig.tight_layout()
        fig.savefig(out_dir / "error_distributions.png", dpi=110)
        plt.close(fig)
        written.append("error_distributions.png")
    if s and "survey:s" in s:
        x = s["survey:s"]
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        top.plot(x, s["survey:raw"], color="0.4", label="raw (uncalibrated)")
        top.set_ylabel("C_T (nT/m)")
        top.legend(loc="upper right")
        bottom.plot(x, s["survey:truth"], "k-", lw=2, alpha=0.5, label="truth (point gradient)")
        bottom.plot(x, s["survey:theory"], "k--", lw=1.2, label="theory (true fields, differences)")
        for name, ct in s.items():
            if name.startswith("survey:") and name[7:] not in ("s", "raw", "theory", "truth"):
                bottom.plot(x, ct, lw=1, label=name[7:])

        for ax in (top, bottom):
            ax.axvline(target_coordinate(result.scenario.survey), color="tab:red", ls=":", label="target")
        bottom.set_xlabel("distance along the survey line (m)")
        bottom.set_ylabel("C_T (nT/m)")
        bottom.legend(loc="best", fontsize=8)
        fig.suptitle(f"{result.scenario.name}: C_T along the survey line, first seed (paper Fig. 11)")
        fig.tight_layout()
        fig.savefig(out_dir / "survey.png", dpi=110)
        plt.close(fig)
        written.append("survey.png")
    if result.sweep_keys:
        key = result.sweep_keys[0]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
        for n in names:
            g = ok[ok.estimator == n].groupby(key)
            x = g.ct_theory_mean.median()
            it = g.iterations.median()
            a1.plot(x, it, "o-", label=n)
            a2.plot(g[key].first(), g.tensor_rmse.median(), "o-", label=n)
        a1.set_xlabel("background C_T, theory (nT/m)")
        a1.set_ylabel("iterations (median over seeds)")
        a1.axhline(100, color="0.6", ls=":", label="paper: < 100")
        a1.legend(fontsize=8)
        a2.set_xlabel(key)
        a2.set_ylabel("tensor RMSE (nT/m, median)")
        a2.set_yscale("log")
        a2.legend(fontsize=8)
        fig.suptitle(f"{result.scenario.name}: iterations and tensor error across the sweep (paper Fig. 7)")
        fig.tight_layout()
        fig.savefig(out_dir / "sweep.png", dpi=110)
        plt.close(fig)
        written.append("sweep.png")
    return written


def _sensor_figures(result, out_dir: Path, plt) -> list[str]:
    """|B| along the first trial's recording: raw, reference and each calibration."""
    s = result.ct_series
    if not s or "t" not in s:
        return []
    fig, ax = plt.subplots(figsize=(9, 4))
    t = np.asarray(s["t"])
    ax.plot(t, s["raw"], color="0.5", lw=0.8, label="raw (uncalibrated)")
    for name, v in s.items():
        if name not in ("t", "raw", "holdout"):
            ax.plot(t, v, lw=0.8, ls="--" if name in ("theory", "scalar reference") else "-", label=name)
    held = np.asarray(s.get("holdout", np.zeros_like(t))) > 0
    if held.any():
        lo, hi = ax.get_ylim()
        ax.fill_between(t, lo, hi, where=held, color="0.9", step="mid", label="held-out samples", zorder=0)
        ax.set_ylim(lo, hi)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|B| (nT)")
    ax.legend(loc="best", fontsize=8)
    first = f" ({result.trials.iloc[0][result.sweep_keys[0]]})" if result.sweep_keys else ""
    ax.set_title(f"{result.scenario.name}: field magnitude, first trial{first}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_dir / "magnitude_along_recording.png", dpi=110)
    plt.close(fig)
    return ["magnitude_along_recording.png"]


# ----------------------------------------------------------------------------- results/README.md
SUMMARY_BEGIN = "<!-- summary: generated by `magbench summarize RESULTS_DIR`; do not edit by hand -->"
SUMMARY_END = "<!-- /summary -->"


def _swept(trials: pd.DataFrame) -> list[str]:
    return registry.swept_columns(trials)


def summary(results_dir: str | Path) -> str:
    """The headline numbers of every run under results_dir (one folder per scenario with a
    trials.csv), from the same formatting and tests as tables.md: results/README.md holds this
    block, so that its numbers come from the committed results (a test regenerates it)."""
    root = Path(results_dir)
    parts = [SUMMARY_BEGIN, ""]
    for csv in sorted(root.glob("*/trials.csv")):
        t = pd.read_csv(csv)
        name, swept = csv.parent.name, _swept(t)
        parts += [f"### `{name}/`", ""]
        if registry.run_kind(t) == "sensor":
            parts.append(_sensor_summary(t, swept))
        elif swept:
            parts.append(_sweep_summary(t, swept))
        else:
            parts.append(_array_summary(t))
            claims = [r for r in paired_rows(t, registry.headlines("array"), headline_raw("array")) if r["significant"]]
            if claims:
                parts += ["", *(f"- {r['better']} better than {r['worse']} on {r['metric']} "
                                f"(Wilcoxon p = {r['p']:.2g}, {r['n']} seeds)" for r in claims)]
        parts.append("")
    parts.append(SUMMARY_END)
    return "\n".join(parts)


def _array_summary(t: pd.DataFrame) -> str:
    header = ["estimator", "uses", "converged", *(registry.heading(c) for c in ("err_E13", "err_E24", "tensor_rmse",
                                                                             "ct_rms")),
              f"{registry.column('crlb_E13').label} efficiency"]
    rows = []
    for est, g in t.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        eta, se, n = stats.efficiency(ok.err_E13, ok.crlb_E13)
        model = ok.tensor_rmse_model.notna().any()
        rows.append([est, _uses(est), f"{(g.status == 'converged').sum()}/{len(g)}", _med(ok.err_E13),
                     _med(ok.err_E24), _med(ok.tensor_rmse) + (f" (model {_med(ok.tensor_rmse_model)})" if model else ""),
                     _med(ok.ct_rms), f"{eta:.3g} ± {se:.2g}" if n > 1 else "—"])
    one = t.drop_duplicates("seed")
    if one.crlb_E13.notna().any():
        rows.append(["CRLB (RMS over seeds)", "", "", _fmt(_rms(one.crlb_E13)), _fmt(_rms(one.crlb_E24)),
                     f"(model {_fmt(_rms(one.crlb_tensor))})", "", "1"])
    rows.append(["true T/E (floor)", "", "", "0", "0", _med(one.tensor_rmse_true_params), _med(one.ct_theory_rms),
                 ""])
    return _table(header, rows)


def _sweep_summary(t: pd.DataFrame, swept: list[str]) -> str:
    key = swept[0]
    values = list(dict.fromkeys(t[key]))
    header = [f"{registry.heading('tensor_rmse')}, median", *(f"{key} = {v}" for v in values)]
    rows = []
    for est, g in t.groupby("estimator", sort=False):
        ok = g[g.status != "failed"]
        cells = []
        for v in values:
            p = g[g[key] == v]
            cells.append(f"{_med(ok[ok[key] == v].tensor_rmse)} ({(p.status == 'converged').sum()}/{len(p)})")
        rows.append([est, *cells])
    return _table(header, rows) + "\n\n(converged / trials in brackets after each interval)"


def _sensor_summary(t: pd.DataFrame, swept: list[str]) -> str:
    """The sensor kind's headline metrics (in column order), raw readings first."""
    heads = {col for col, _ in registry.headlines("sensor")}
    cols = [c for c in registry.columns("sensor", "metric") if c.name in heads and c.name in t]
    header = [*swept, "", "uses", "converged", *(registry.heading(c.name) for c in cols)]
    rows = []
    groups = t.groupby(swept, sort=False) if swept else [((), t)]
    for vals, g in groups:
        vals = vals if isinstance(vals, tuple) else (vals,)
        one = g.drop_duplicates("seed")
        rows.append([*map(str, vals), "raw (uncalibrated)", "", "",
                     *(_med(one[c.raw], c.digits) if c.raw and c.raw in one else "" for c in cols)])
        for est, e in g.groupby("estimator", sort=False):
            ok = e[e.status != "failed"]
            rows.append([*map(str, vals), est, _uses(est), f"{(e.status == 'converged').sum()}/{len(e)}",
                         *(_med(ok[c.name], c.digits) for c in cols)])
    return _table(header, rows)


def _uses(label: str) -> str:
    cls = _estimator_class(label)
    return "not declared" if cls is None else cls.uses_text(_options(label))


def replace_summary(readme: str, block: str) -> str:
    """readme with its generated block (between SUMMARY_BEGIN and SUMMARY_END) replaced."""
    if SUMMARY_BEGIN not in readme or SUMMARY_END not in readme:
        raise ValueError("no generated summary block (its BEGIN/END markers) in the README")
    head, rest = readme.split(SUMMARY_BEGIN, 1)
    return head + block + rest.split(SUMMARY_END, 1)[1]
