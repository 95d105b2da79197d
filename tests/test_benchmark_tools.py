"""The pure functions behind the benchmarks' summaries (benchmarks/tts_stats.py, reference.py,
report.py's per-seed speed-ups) on hand-made numbers: no timing here."""

import math

import pytest

from benchmarks import reference
from benchmarks.report import common_tol, seed_times, speedup, why_not_judged
from benchmarks.time_to_solution import parse_seeds
from benchmarks.tts_stats import (
    median,
    median_interval,
    per_seed_ratios,
    reach_fraction,
    sign_test_rank,
)


def test_reach_fraction_counts_gaps_within_the_tolerance():
    # 0 and 1e-9 are within 1e-9; 2e-9, NaN (no final cost) and None are not.
    assert reach_fraction([0.0, 1e-9, 2e-9, math.nan, None], 1e-9) == (2, 5)


def test_per_seed_ratios_are_taken_seed_by_seed():
    # Seed-wise t_ref / t: 10/2, 4/4; only the solver never reached: 0; only the reference: inf;
    # neither: left out and counted.
    ratios, dropped = per_seed_ratios([10.0, 4.0, 3.0, None, None], [2.0, 4.0, None, 1.0, None])
    assert ratios == [5.0, 1.0, 0.0, math.inf]
    assert dropped == 1


def test_median_of_ratios_differs_from_ratio_of_medians():
    # Reference 1, 10, 100 s against solver 0.5, 20, 10 s: per seed 2, 0.5, 10 (median 2);
    # the ratio of medians would be 10 / 10 = 1.
    ratios, _ = per_seed_ratios([1.0, 10.0, 100.0], [0.5, 20.0, 10.0])
    assert median(ratios) == 2.0


def test_median_keeps_infinities_by_rank():
    assert median([1.0, 3.0]) == 2.0
    assert median([1.0, math.inf, math.inf]) == math.inf
    assert median([1.0, 2.0, math.inf, math.inf]) == math.inf  # larger middle value
    assert median([0.0, 1.0, 2.0, math.inf]) == 1.5


def test_sign_test_rank_matches_the_binomial_tail():
    # n = 20: P(B <= 5) = 0.0207 <= 0.025 < P(B <= 6) = 0.0577, so [x_(6), x_(15)].
    assert sign_test_rank(20) == 6
    # n = 6: P(B = 0) = 1/64 <= 0.025 < P(B <= 1) = 7/64: [min, max].
    assert sign_test_rank(6) == 1
    assert sign_test_rank(5) == 0  # 1/32 > 0.025: no 95 % interval


def test_median_interval_order_statistics_and_min_max_label():
    values = list(range(1, 21))  # 1..20
    med, lo, hi, label = median_interval(values[::-1])
    assert (med, lo, hi) == (10.5, 6.0, 15.0)
    assert label.startswith("95 %") and "95.9 %" in label  # coverage 1 - 2 * 0.0207
    med, lo, hi, label = median_interval([3.0, 1.0, math.inf, 2.0, 5.0])
    assert (med, lo, hi, label) == (3.0, 1.0, math.inf, "min–max")  # below 6 values


def test_reference_ratio_arithmetic():
    ref = {"matmul_500_s": 0.02, "sum_1e6_s": 0.0005}
    assert reference.ratio(0.5, ref) == pytest.approx(25.0)
    assert reference.ratio(0.001, ref, "sum_1e6_s") == pytest.approx(2.0)
    assert reference.ratio(None, ref) is None
    assert reference.ratio(1.0, None) is None
    assert reference.ratio(1.0, {"matmul_500_s": 0.0}) is None


def test_reference_combine_takes_the_median_over_every_repeat():
    a = {"matmul_times_s": [1.0, 2.0, 3.0], "sum_times_s": [0.1], "matmul_500_s": 2.0, "sum_1e6_s": 0.1,
         "blas_during_reference": {}}
    b = {"matmul_times_s": [10.0, 11.0], "sum_times_s": [0.3, 0.5], "matmul_500_s": 10.5, "sum_1e6_s": 0.4,
         "blas_during_reference": {}}
    c = reference.combine(a, b)
    assert c["matmul_500_s"] == 3.0 and c["sum_1e6_s"] == 0.3
    assert c["matmul_500_s_each"] == [2.0, 10.5]


def _row(tts, gap, cold_build=0.1, looser=None):
    by = {"1e-09": tts, "1e-06": looser if looser is not None else tts}
    return {"tts_s": tts, "cold_tts_s": None if tts is None else tts + cold_build, "final_gap": gap,
            "tts_by_tol": by, "cold_tts_by_tol": {k: None if v is None else v + cold_build for k, v in by.items()}}


def test_report_speedups_are_per_seed_warm_and_cold():
    # Two seeds: the reference takes 1.0 and 3.0 s, the solver 0.1 and 1.0 s; cold adds 0.1 s each.
    d = {"seeds": [{"solvers": {"ref": _row(1.0, 0.0), "x": _row(0.1, 0.0)}},
                   {"solvers": {"ref": _row(3.0, 0.0), "x": _row(1.0, 0.0)}}]}
    assert seed_times(d, "x") == [0.1, 1.0]
    med, lo, hi, label, n, dropped = speedup(d, "ref", "x")
    assert (med, lo, hi, label, n, dropped) == (pytest.approx(6.5), 3.0, 10.0, "min–max", 2, 0)
    med, *_ = speedup(d, "ref", "x", cold=True)
    assert med == pytest.approx((1.1 / 0.2 + 3.1 / 1.1) / 2)


def test_common_tol_is_the_tightest_the_reference_reaches_on_every_seed():
    tts = {"looser_tols": [1e-6, 1e-3]}
    d = {"seeds": [{"solvers": {"ref": _row(None, 1e-7, looser=2.0)}},
                   {"solvers": {"ref": _row(1.0, 0.0)}}]}
    assert common_tol(d, "ref", tts) == "1e-06"
    d["seeds"][0]["solvers"]["ref"] = _row(None, 1e-7)
    assert common_tol(d, "ref", tts) == "none"


def test_a_target_not_judged_says_why():
    tts = {"tol": 1e-9, "looser_tols": [1e-6], "data_sets": [
        {"name": "dipole", "seeds": [{"solvers": {"ref": _row(None, 1e-7, looser=2.0), "x": _row(0.1, 0.0)}},
                                     {"solvers": {"ref": _row(None, 2e-2), "x": _row(0.1, 0.0)}}]}]}
    assert "at the loosest, 1e-06, on 1 of 2 seeds" in why_not_judged(tts, "ref", "x")
    assert why_not_judged(tts, "ref", "y") == "y or ref was not run on dipole"


def test_parse_seeds():
    assert parse_seeds("1-3,7") == [1, 2, 3, 7]
    assert parse_seeds("5") == [5]


def test_issue30_rows_get_their_own_tables_and_verdicts(tmp_path, capsys):
    """A pytest-benchmark JSON with a dipole row, the vehicle fits and the whole-run row: the
    vehicle rows stay out of dipole.yaml's table (they once landed there), and issue 30's
    targets are judged on the rows' medians (sphere-fit 25 ms > 20 ms: not met; gyro-fit 0.1 s:
    met; the run 14 s <= 15 s: met)."""
    import json

    from benchmarks.report import main

    def row(group, label, median, **info):
        return {"group": group, "stats": {"median": median, "min": median, "max": median, "rounds": 3},
                "extra_info": {"label": label, "reference_matmul_s": 0.005, **info}}

    doc = {"machine_info": {"cpu": {"count": 2}}, "datetime": "2026-12-24",
           "benchmarks": [row("dipole.yaml, N = 1080", "ti-newton", 0.0018, status="converged", iterations=17),
                          row("vehicle.yaml, one sensor, N = 6000", "sphere-fit", 0.025, status="converged",
                              iterations=1),
                          row("vehicle.yaml, one sensor, N = 6000", "gyro-fit", 0.1, status="converged",
                              iterations=2),
                          row("magbench run dipole.yaml", "magbench run dipole.yaml (issue 30's 8 estimators)", 14.0,
                              jobs=2, cpu_s=21.0)]}
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(doc))
    main([str(path)])
    out = capsys.readouterr().out
    dipole_table = out.split("## dipole.yaml")[1].split("##")[0]
    assert "| ti-newton |" in dipole_table and "sphere-fit" not in dipole_table
    assert "sphere-fit on vehicle.yaml (N = 6000) ≤ 20 ms: **not met, 25.0 ms**" in out
    assert "gyro-fit on vehicle.yaml (N = 6000) ≤ 200 ms: **met, 100.0 ms**" in out
    assert "8 estimators ≤ 15 s on 2 cores: **met, 14.0 s**" in out
    assert "whole fit ≤ 2 ms: **met, 1.80 ms**" in out


def test_issue30_scaling_verdict_shows_every_runs_spread(tmp_path, capsys):
    """Two runs whose ml-joint µs per sample grows ×2.0 and ×1.2 from N = 10^3 to 10^6: the
    verdict is the last run's (met, ×1.20), and the line shows both runs' growth. A run whose
    cost per sample falls ×3 with N meets the bound (a bound on growth) and says it falls."""
    import json

    from benchmarks.report import main

    def doc(t1000, t1e6):
        rows = [{"group": "scaling, ml-joint", "stats": {"median": t, "min": t, "max": t, "rounds": 1},
                 "extra_info": {"label": "ml-joint", "n": n, "status": "converged", "iterations": 7,
                                "reference_matmul_s": 0.005}} for n, t in ((1_000, t1000), (1_000_000, t1e6))]
        return {"machine_info": {"cpu": {"count": 2}}, "datetime": "2026-12-24", "benchmarks": rows}

    paths = []
    for i, (a, b) in enumerate(((0.05, 100.0), (0.05, 60.0))):
        paths.append(tmp_path / f"bench{i}.json")
        paths[-1].write_text(json.dumps(doc(a, b)))
    main([str(p) for p in paths])
    out = capsys.readouterr().out
    assert "from N = 1000 to 1e+06: **met, ×1.20**" in out
    assert "in the 2 runs ×2.00, ×1.20, judged on the last" in out
    paths[-1].write_text(json.dumps(doc(0.075, 25.0)))  # 75 µs a sample at 10^3, 25 at 10^6
    main([str(paths[-1])])
    out = capsys.readouterr().out
    assert "from N = 1000 to 1e+06: **met, ×0.33**" in out
    assert "it falls with N (coarse levels from 5000 samples): max / min over N ×3.00" in out


def test_iterations_print_their_coarse_levels():
    """ml-joint's count on all samples with the levels it started from; a plain count as before,
    and arithmetic on it is the count's."""
    from benchmarks.report import iterations_of

    it = iterations_of({"iterations": 3, "coarse_levels": [[1_000, 7], [10_000, 3], [2_000, 5]]})
    assert f"{it} iterations" == "3 (after 7 at 10^3, 3 at 10^4, 5 at 2000) iterations"
    assert it + 1 == 4
    assert f"{iterations_of({'iterations': 7, 'coarse_levels': []})}" == "7"
    assert iterations_of({}) is None
