"""Turn pytest-benchmark JSONs into results/performance.md.

    pytest benchmarks/ --benchmark-only --benchmark-json=/tmp/bench.json
    python benchmarks/peak_memory.py ti-casadi:1000000 ml-joint:100000 > /tmp/memory.json   # optional
    python -m benchmarks.time_to_solution --seeds 1,2,3 --json /tmp/tts.json   # optional
    python benchmarks/report.py /tmp/bench.json [more runs.json ...] [--memory /tmp/memory.json] \
        [--tts /tmp/tts.json] > results/performance.md

The tables are those of the last run. With several runs of the same code (this machine is
shared: one run's medians can be 1.5x another's), the dipole table gains a column with every
run's median, and the targets are judged on the median of those medians.

pytest-benchmark times a fit to its stop, converged or not. The speed-up targets are judged on
time to solution instead (benchopt's convention): with --tts, the section "Time to solution"
gives, per seed and solver, the first time the cost is within 1e-9 of the lowest any solver
reached on the same objective (benchmarks/time_to_solution.py), and the ratios against SciPy's
LM. Without it, the targets show the time-to-stop ratio and say it is not their basis.
"""

import argparse
import collections
import json
import math
import platform
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: the repository's benchmarks package

from benchmarks import reference  # noqa: E402
from benchmarks.tts_stats import fmt_interval, median, median_interval, per_seed_ratios, reach_fraction, reached  # noqa: E402,I001

BASELINE = "ti-scipy[jac=2-point]"
SCIPY_LM = ("ti-scipy", "ti-scipy[jac=2-point]")  # the references of the time-to-solution ratios
# pytest-benchmark groups of issue 30's tables, keyed by the group's text before its first comma
TABLES30 = ("vehicle.yaml", "magbench run dipole.yaml", "solve phase")
# pytest-benchmark groups with tables of their own (not dipole.yaml's rows)
OTHER_GROUPS = ("sensor-random", "data.csv", "HTML report") + TABLES30
STOPPED = {"not_converged": "stopped at its limit, not converged", "failed": "failed"}


def status_text(status) -> str:
    return STOPPED.get(status, status)


def _data_sets(tts: dict) -> list[dict]:
    from benchmarks.time_to_solution import data_sets

    return data_sets(tts)


def _key(tol) -> str:
    return f"{tol:g}"


def seed_times(d: dict, label: str, cold: bool = False, tol: str | None = None) -> list[float | None]:
    """Per seed of one data set: a solver's time to solution (s; None: never), warm or cold, at
    the JSON's tolerance or a looser one (tol as its key, e.g. '1e-06')."""
    field = "cold_tts_by_tol" if cold else "tts_by_tol"
    out = []
    for s in d["seeds"]:
        r = s["solvers"].get(label)
        if r is None:
            out.append(None)
        elif tol is None:
            out.append(r.get("cold_tts_s") if cold else r["tts_s"])
        else:
            out.append(r.get(field, {}).get(tol))
    return out


def speedup(d: dict, ref: str, label: str, cold: bool = False, tol: str | None = None):
    """(median, low, high, interval label, n, seeds left out) of the per-seed speed-ups
    t_ref / t_label on one data set (tts_stats)."""
    ratios, dropped = per_seed_ratios(seed_times(d, ref, cold, tol), seed_times(d, label, cold, tol))
    return (*median_interval(ratios), len(ratios), dropped)


def common_tol(d: dict, ref: str, tts: dict) -> str | None:
    """The tightest tolerance key at which ref reaches f*(1+tol) on every seed of d: None for the
    JSON's own, else a looser one's key; 'none' when it reaches none on every seed."""
    for key in [None] + [_key(x) for x in tts.get("looser_tols", [])]:
        if all(t is not None for t in seed_times(d, ref, False, key)):
            return key
    return "none"


def target_speedup(tts: dict | None, ref: str, label: str, data_set: str = "dipole"):
    """(median, low, high, interval label, n, tol key, data set) of label's per-seed warm speed-up
    over ref on the named data set, at the tightest tolerance ref reaches on every seed; None if
    not measured."""
    if not tts:
        return None
    d = next((x for x in _data_sets(tts) if x["name"] == data_set), None)
    if d is None or not any(ref in s["solvers"] and label in s["solvers"] for s in d["seeds"]):
        return None
    key = common_tol(d, ref, tts)
    if key == "none":
        return None
    med, lo, hi, kind, n, _ = speedup(d, ref, label, False, key)
    return med, lo, hi, kind, n, key, d


def why_not_judged(tts: dict, ref: str, label: str, data_set: str = "dipole") -> str:
    """Why target_speedup gave None: a solver not run on the data set, or ref reaching f*(1+tol)
    on every seed at none of the tested tolerances (then how many seeds it reaches at the loosest)."""
    d = next((x for x in _data_sets(tts) if x["name"] == data_set), None)
    if d is None or not any(ref in s["solvers"] and label in s["solvers"] for s in d["seeds"]):
        return f"{label} or {ref} was not run on {data_set}"
    loosest = _key(max([tts.get("tol", 1e-9)] + list(tts.get("looser_tols", []))))
    reached = sum(t is not None for t in seed_times(d, ref, False, loosest))
    return (f"{ref} reaches f*(1+tol) on every seed at none of the tested tolerances (at the loosest, "
            f"{loosest}, on {reached} of {len(d['seeds'])} seeds: on the others it stops above that gap)")


def ref_units(d: dict, label: str, run_reference: dict | None, cold: bool = False) -> float | None:
    """Median over seeds of a solver's time to solution in reference units: each seed's time over
    the reference measured before that seed (reference_matmul_s), else the run's; never = inf."""
    out = []
    for s, t in zip(d["seeds"], seed_times(d, label, cold), strict=True):
        r = reference.ratio(1.0, {"matmul_500_s": s["reference_matmul_s"]} if s.get("reference_matmul_s")
                            else run_reference)
        if r is None:
            return None
        out.append(math.inf if t is None else t * r)
    return median(out) if out else None


def _ms(x: float) -> str:
    return "never" if math.isinf(x) else "—" if math.isnan(x) else f"{x * 1e3:.4g}"


def tts_section(tts: dict) -> None:
    """Per data set and solver: the fraction of seeds reaching f*(1+tol), warm and cold medians
    of the time to solution (also in reference units), and the medians of the per-seed speed-ups
    against the reference solver with their intervals."""
    tol = tts.get("tol", 1e-9)
    ref = tts.get("reference_solver", SCIPY_LM[0])
    refc = tts.get("reference")
    sets = _data_sets(tts)
    print(f"\n## Time to solution (same objective, f <= f*(1+{tol:g})), warm and cold\n")
    print("benchmarks/time_to_solution.py: each solver once per data set and seed, with the estimator's defaults, "
          "to its own stop, all on the same objective f = 0.5 sum_i ((I1_i - c)/RESIDUAL_SCALE)^2 (every final "
          "point re-evaluated in the per-sample form to check the scale); f* is the lowest cost any solver reached "
          "on that data set. **Warm**: the first wall time, from the start of the solve phase (solver built), at "
          "which the best cost so far is <= f*(1+tol). **Cold**: the prepare phase of a fresh estimator after "
          "magbench's caches were cleared (the nlpsol build of ti-casadi included; CasADi keeps no cache of built "
          "solvers; the IPOPT plug-in stays loaded: see the fresh-process table) plus the warm time to solution of "
          "the same seed. A solver that never reaches f*(1+tol) on a seed has an infinite time there. Speed-up vs "
          f"{ref}: the median over seeds of the per-seed t({ref}) / t(solver) (never a ratio of medians), with "
          "its sign-test 95 % interval (order statistics; min–max below 6 seeds); 0 where only the solver never "
          "reached f*, ∞ where only the reference never did. × ref: the median time in units of the reference "
          "computation.\n")
    if tts.get("cold_mode") == "fit":
        print("This run timed the whole cold fit (--cold fit): cold to stop is its prepare plus its own untraced "
              "solve.\n")
    elif tts.get("cold_mode"):
        print("This run timed the cold prepare phase alone (the default): cold to stop is it plus the warm solve.\n")
    print(reference.describe(refc) + "\n")
    if tts.get("skipped"):
        print("Skipped (the option does not exist in this code): "
              + "; ".join(f"{k} ({v})" for k, v in tts["skipped"].items()) + ".\n")
    for d in sets:
        seeds = [s["seed"] for s in d["seeds"]]
        ns = sorted({s["n_samples"] for s in d["seeds"]})
        print(f"### {d['name']} (N = {', '.join(map(str, ns))}; {len(seeds)} seeds: {_seed_text(seeds)})\n")
        print(f"| solver | reached f*(1+{tol:g}) | warm median (ms) | × ref | cold median (ms) | × ref | cold to stop "
              f"(ms) | warm speed-up vs {ref} [95 %] | cold speed-up vs {ref} [95 %] | status |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        labels = list(dict.fromkeys(lab for s in d["seeds"] for lab in s["solvers"]))
        for label in labels:
            rows = [s["solvers"][label] for s in d["seeds"] if label in s["solvers"]]
            k, n = reach_fraction([r["final_gap"] for r in rows], tol)
            warm = median([math.inf if t is None else t for t in seed_times(d, label)])
            cold = median([math.inf if t is None else t for t in seed_times(d, label, cold=True)])
            stop = median([r.get("cold_stop_s", math.nan) for r in rows])
            cells = []
            for c in (False, True):
                if label == ref:
                    cells.append("1 (reference)")
                    continue
                med, lo, hi, kind, m, dropped = speedup(d, ref, label, c)
                cells.append(fmt_interval(med, lo, hi, kind) + (f" ({dropped} seeds: neither reached)" if dropped
                                                                  else ""))
            statuses = {}
            for r in rows:
                statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            wr, cr = ref_units(d, label, refc), ref_units(d, label, refc, cold=True)
            print(f"| {label} | {k}/{n} | {_ms(warm)} | {_fmt_ref(wr)} | {_ms(cold)} | {_fmt_ref(cr)} | {_ms(stop)} | "
                  + " | ".join(cells) + " | " + ", ".join(f"{status_text(st)} {c}/{n}" for st, c in statuses.items())
                  + " |")
        print()
        for label in labels:
            miss = [(s["seed"], s["solvers"][label]) for s in d["seeds"]
                    if label in s["solvers"] and not reached(s["solvers"][label]["final_gap"], tol)]
            if miss:
                print(f"- {label}: not within f*(1+{tol:g}) on seed" + ("s " if len(miss) > 1 else " ")
                      + ", ".join(f"{seed} (gap {r['final_gap']:.1e}, {status_text(r['status'])})" for seed, r in miss)
                      + ".")
        print()
    fresh = tts.get("fresh", [])
    if fresh:
        first = sets[0]
        print(f"### A truly cold fit: one new process per solver and seed ({first['name']})\n")
        print("Imports are done before the clock starts; the prepare phase then builds everything (the IPOPT plug-in "
              "loaded at the first nlpsol). Cold in process: the main run's, same seed.\n")
        print("| solver | seed | fresh prepare (ms) | fresh solve to stop (ms) | cold prepare in process (ms) | "
              "warm solve to stop (ms) |")
        print("|---|---|---|---|---|---|")
        by_seed = {s["seed"]: s for s in first["seeds"]}
        for r in fresh:
            main_row = by_seed.get(r["seed"], {}).get("solvers", {}).get(r["label"], {})
            print(f"| {r['label']} | {r['seed']} | {r['fresh_build_s'] * 1e3:.4g} | {r['fresh_fit_s'] * 1e3:.4g} | "
                  f"{_ms(main_row.get('cold_build_s', math.nan))} | {_ms(main_row.get('total_s', math.nan))} |")
        print()
    over = [r.get("callback_overhead_s", r.get("wrapper_overhead_s")) / r["total_s"]
            for d in sets for s in d["seeds"] for r in s["solvers"].values() if r["total_s"]]
    scale = max(r["cost_rel_diff"] for d in sets for s in d["seeds"] for r in s["solvers"].values())
    print("- Tracing overhead (time inside the iteration callback, measured by it): at most "
          f"{max(over) * 100:.2g} % of a fit. Reported cost against the per-sample objective at the final point: "
          f"within {scale:.1e} relative.")
    if tts.get("date"):
        run = f"; the run took {tts['run_s'] / 60:.1f} min" if tts.get("run_s") else ""
        print(f"- Measured {tts['date'][:10]}, SciPy {tts.get('scipy')}, CasADi {tts.get('casadi')}; ti-scipy's "
              f"default max_nfev: {tts.get('defaults', {}).get('ti-scipy', {}).get('max_nfev')}{run}.")


def _seed_text(seeds: list[int]) -> str:
    """'1–20' for a run of consecutive seeds, else the list."""
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _fmt_ref(x: float | None) -> str:
    """A time in reference units."""
    return "—" if x is None or math.isnan(x) else "∞" if math.isinf(x) else f"{x:.3g}"


EQUAL_FORM = (("ti-casadi", "ti-scipy[formulation=moments]"), ("ti-casadi", "ti-scipy"), ("ti-newton", "ti-casadi"))


def equal_formulation(tts: dict) -> None:
    """The solver race at equal formulation (issue 25 item 4): per data set, the per-seed speed-ups
    of the moment-form solvers over ti-scipy's LM on the same pseudo-residuals (and on the
    per-sample residuals), warm and cold, at f*(1+tol)."""
    tol = tts.get("tol", 1e-9)
    for fast, slow in EQUAL_FORM:
        parts = []
        for d in _data_sets(tts):
            if not any(fast in s["solvers"] and slow in s["solvers"] for s in d["seeds"]):
                continue
            warm, cold = speedup(d, slow, fast), speedup(d, slow, fast, True)
            left = f"; {warm[5]} with neither reaching f*" if warm[5] else ""
            parts.append(f"{d['name']} {fmt_interval(*warm[:4])} warm, {fmt_interval(*cold[:4])} cold "
                         f"({warm[4]} seeds{left})")
        if parts:
            print(f"- {fast} vs {slow}, per-seed speed-up in time to f*(1+{tol:g}) (median [95 % sign-test interval; "
                  "min–max below 6 seeds]): " + "; ".join(parts) + ".")
        elif slow in tts.get("skipped", {}):
            print(f"- {fast} vs {slow}: not measured ({slow} was skipped: {tts['skipped'][slow]}).")


def dipole_medians(path: str) -> dict[str, float]:
    """label -> median solve (s) of the dipole.yaml rows of one run."""
    doc = json.load(open(path))
    return {b["extra_info"]["label"]: b["stats"]["median"] for b in doc["benchmarks"]
            if "n" not in b["extra_info"]
            and not (b.get("group") or "").startswith(OTHER_GROUPS)}


class Iterations(int):
    """An iteration count that prints the coarse levels a fit started from (ml-joint from
    5000 samples: extra_info['coarse_levels'], (samples, iterations) each): '3 (after 7 at
    10^3, 3 at 10^4)'. The count itself is the fit's on all samples."""

    def __new__(cls, n, coarse=()):
        out = super().__new__(cls, n)
        out.coarse = tuple(tuple(level) for level in coarse or ())
        return out

    def __str__(self):
        if not self.coarse:
            return str(int(self))
        return f"{int(self)} (after " + ", ".join(f"{it} at {_samples(n)}" for n, it in self.coarse) + ")"

    def __format__(self, spec):  # in f-strings as str()
        return format(str(self), spec)


def _samples(n: int) -> str:
    """10^k for a power of ten, else the number."""
    k = round(math.log10(n)) if n > 0 else 0
    return f"10^{k}" if n == 10**k else str(n)


def iterations_of(info: dict):
    """The row's iteration count (None when not recorded), with its coarse levels."""
    it = info.get("iterations")
    return None if it is None else Iterations(it, info.get("coarse_levels"))


def _growth(per: dict) -> float:
    """Time per sample at the largest N over that at the smallest, per = {N: time per sample}
    (issue 30's 'within ×1.5 from 10^3 to 10^6': a bound on growth; its own targets, 1080
    samples in 50 ms and 10^6 in 25 s, are 46 and 25 µs a sample, ×0.54)."""
    return per[max(per)] / per[min(per)]


def ml_joint_growth(path: str) -> float | None:
    """_growth of ml-joint's median µs per sample in the scaling rows of one run."""
    doc = json.load(open(path))
    per = {b["extra_info"]["n"]: b["stats"]["median"] / b["extra_info"]["n"] for b in doc["benchmarks"]
           if b["extra_info"].get("label") == "ml-joint" and "n" in b["extra_info"]}
    return _growth(per) if len(per) > 1 else None


def _verdict(ok: bool) -> str:
    return "met" if ok else "not met"


def issue30_targets(rows, scaling, extra, memory, units_row, growths=(), kernels=None) -> None:
    """Issue 30's 'done when', each as measured in this run (the time and its × ref), or 'not
    measured' with the command that measures it; growths: the µs-per-sample growth of every
    run given (the verdict is the last run's, as the scaling table); kernels: how many ml-joint
    rows ran with each kernel ({'c' or 'numpy': count})."""
    print("\n## Issue 30's targets (speed at the arithmetic limit), as measured here\n")
    if kernels:
        names = {"c": "the compiled kernel (full_model.c)", "numpy": "the numpy code"}
        print("ml-joint ran with " + ", ".join(f"{names.get(k, k)} in {n} row(s)" for k, n in sorted(kernels.items()))
              + " (extra_info 'kernel').\n")
    ml = {n: (med, status, it) for label, n, med, status, it in scaling if label == "ml-joint"}
    for n, limit, env in ((100_000, 2.0, "MAGBENCH_BENCH_1E6"), (1_000_000, 25.0, "MAGBENCH_BENCH_ML_1E6")):
        power = f"10^{round(math.log10(n))}"
        if n in ml:
            med, status, it = ml[n]
            print(f"- ml-joint N = {power} ≤ {limit:g} s on one core: **{_verdict(med <= limit)}, {med:.2f} s** "
                  f"({units_row(med, 'scaling', 'ml-joint', n)} × ref; {status}, {it} iterations).")
        else:
            print(f"- ml-joint N = {power} ≤ {limit:g} s: **not measured** ({env}=1 adds it).")
    mem = [m for m in memory if m["label"] == "ml-joint" and m["n"] == 100_000]
    if mem:
        print(f"- ml-joint N = 10^5, peak resident ≤ 400 MB: **{_verdict(mem[0]['peak_rss_mb'] <= 400)}, "
              f"{mem[0]['peak_rss_mb']:.0f} MB** (benchmarks/peak_memory.py; process, with the simulated data).")
    if "ml-joint" in rows:
        med = rows["ml-joint"][0]
        print(f"- ml-joint N = 1080 (dipole.yaml) ≤ 50 ms: **{_verdict(med <= 0.05)}, {med * 1e3:.1f} ms** "
              f"({units_row(med, 'dipole', 'ml-joint')} × ref).")
    if len(ml) > 1:
        per = {n: med / n for n, (med, _, _) in ml.items()}
        growth, spread = _growth(per), max(per.values()) / min(per.values())
        short = "" if max(per) >= 1_000_000 else " (the target's range is to 10^6: judged on part of it)"
        falls = (f"; it falls with N (coarse levels from 5000 samples): max / min over N ×{spread:.2f}"
                 if growth < 1 else "")
        print(f"- ml-joint µs per sample within ×1.5 from N = {min(per):g} to {max(per):g}{short}: "
              f"**{_verdict(growth <= 1.5)}, ×{growth:.2f}** (" +
              ", ".join(f"{p * 1e6:.1f} µs at {n:g}" for n, p in sorted(per.items())) + falls + ")" +
              (f"; in the {len(growths)} runs ×" + ", ×".join(f"{x:.2f}" for x in growths) + ", judged on the last"
               if len(growths) > 1 else "") + ".")
    for table, limit, what in ((rows, 0.002, "whole fit"), (extra["solve phase"], 0.001, "solve phase")):
        if "ti-newton" in table:
            med = table["ti-newton"][0]
            ratio = (units_row(med, "dipole", "ti-newton") if table is rows else
                     units_row(med, "extra", table["ti-newton"][4]["group"], "ti-newton"))
            print(f"- ti-newton N = 1080, {what} ≤ {limit * 1e3:g} ms: **{_verdict(med <= limit)}, "
                  f"{med * 1e3:.2f} ms** ({ratio} × ref).")
    for label, (med, _, _, _, info) in extra["magbench run dipole.yaml"].items():
        if "8 estimators" in label:
            print(f"- `magbench run scenarios/dipole.yaml` with the issue's 8 estimators ≤ 15 s on 2 cores: "
                  f"**{_verdict(med <= 15)}, {med:.1f} s** wall ({units_row(med, 'extra', info['group'], label)} "
                  f"× ref; workers' CPU {info['cpu_s']:.1f} s).")
    for label, limit in (("sphere-fit", 0.02), ("gyro-fit", 0.2)):
        if label in extra["vehicle.yaml"]:
            med, _, _, _, info = extra["vehicle.yaml"][label]
            print(f"- {label} on vehicle.yaml (N = 6000) ≤ {limit * 1e3:g} ms: **{_verdict(med <= limit)}, "
                  f"{med * 1e3:.1f} ms** ({units_row(med, 'extra', info['group'], label)} × ref).")


def main(paths: list[str], memory_path: str | None = None, tts_path: str | None = None) -> None:
    tts = json.load(open(tts_path)) if tts_path else None
    if not paths:  # the time-to-solution section alone
        print("# Performance (measured; indicative for this machine only)")
        if tts:
            tts_section(tts)
        return
    doc = json.load(open(paths[-1]))
    runs = [dipole_medians(p) for p in paths]
    rows = {}
    scaling = []
    sensor = {}
    io = {}
    own = {}  # the reference measured just before each row (conftest), by table and row
    tables30 = {group: {} for group in TABLES30}
    for b in doc["benchmarks"]:
        info, st = b["extra_info"], b["stats"]
        if (b.get("group") or "").startswith("HTML report"):
            continue  # benchmarks/test_report_html.py: its numbers are in the JSON (browser_load_ms)
        if (b.get("group") or "").startswith("data.csv"):
            io[info["label"]] = st["median"]
            own[("io", info["label"])] = info.get("reference_matmul_s")
        elif (b.get("group") or "").startswith(TABLES30):
            tables30[b["group"].split(",")[0]][info["label"]] = (st["median"], st["min"], st["max"], st["rounds"],
                                                                 dict(info, group=b["group"]))
            own[("extra", b["group"], info["label"])] = info.get("reference_matmul_s")
        elif (b.get("group") or "").startswith("sensor-random"):
            sensor[info["label"]] = (st["median"], st["min"], st["max"], st["rounds"], info.get("status"),
                                     info.get("iterations"))
            own[("sensor", info["label"])] = info.get("reference_matmul_s")
        elif "n" in info:
            scaling.append((info["label"], info["n"], st["median"], info.get("status"), iterations_of(info)))
            own[("scaling", info["label"], info["n"])] = info.get("reference_matmul_s")
        else:
            rows[info["label"]] = (st["median"], st["min"], st["max"], st["rounds"], info.get("status"),
                                   info.get("iterations"))
            own[("dipole", info["label"])] = info.get("reference_matmul_s")
    m = doc["machine_info"]
    print("# Performance (measured; indicative for this machine only)\n")
    print(f"Machine: {m.get('cpu', {}).get('brand_raw', platform.processor())}, "
          f"{m.get('cpu', {}).get('count', '?')} cores, Python {m.get('python_version')}, "
          f"{doc.get('datetime', '')[:10]}. All rows in one process, one after the other; solvers "
          "built before timing (a second trial of the same size builds nothing).\n")
    commit = doc.get("commit_info") or {}
    if commit.get("id"):
        state = "**dirty**: files changed" if commit.get("dirty") else "clean tree"
        print(f"Code: commit {commit['id'][:10]} ({state}), as pytest-benchmark recorded it.\n")
    ref = m.get("reference")
    print(reference.describe(ref) + "\n")

    def units(seconds: float, *row) -> str:
        """seconds in units of the reference measured just before the row, else of the run's."""
        mine = own.get(row)
        return _fmt_ref(reference.ratio(seconds, {"matmul_500_s": mine} if mine else ref))

    print("## dipole.yaml, seed 1, N = 1080 (the paper's three turns)\n")
    many = len(runs) > 1
    extra = f" medians of {len(runs)} runs (ms) |" if many else ""
    print("| estimator | median solve (ms) | × ref | min – max (ms) | rounds | status | iterations | "
          f"time-to-stop ratio vs {BASELINE} |"
          + extra)
    print("|---|---|---|---|---|---|---|---|" + ("---|" if many else ""))
    base = rows.get(BASELINE, (float("nan"),))[0]
    for label, (med, lo, hi, rounds, status, it) in rows.items():
        seen = " / ".join(f"{r[label] * 1e3:.4g}" if r[label] < 10 else f"{r[label] * 1e3:.0f}"
                          for r in runs if label in r)
        print(f"| {label} | {med * 1e3:.2f} | {units(med, 'dipole', label)} | {lo * 1e3:.2f} – {hi * 1e3:.2f} | "
              f"{rounds} | {status_text(status)} | "
              f"{it} | "
              f"{base / med:.1f}× |" + (f" {seen} |" if many else ""))
    early = [label for label, v in rows.items() if v[4] != "converged"]
    if early:
        print(f"\nStopped early (status not converged): {', '.join(early)}; their time is to their limit, not to a "
              "solution, so the ratio column compares times to stop, not to a solution.")

    def typical(label: str) -> float:
        """The median over runs of the run medians (s)."""
        return statistics.median(r[label] for r in runs if label in r)

    if many:
        print(f"\nRuns: {len(runs)} of the same estimator code, one after another (the tables are the last "
              "run's); the targets below take the median of the runs' medians.")
    rows = {label: (typical(label),) + v[1:] for label, v in rows.items()}
    base = rows.get(BASELINE, (float("nan"),))[0]
    base_status = rows.get(BASELINE, (None,) * 5)[4]
    print("\n## Earlier speed targets (the solver race), as measured here\n")
    # Speed-ups are judged on time to solution (same objective, f <= f*(1+1e-9)): a solver
    # stopped at its limit has not solved anything, so its time to stop is no basis.
    for label in ("ti-newton", "ti-casadi"):
        what = "magbench's Newton, moment form" if label == "ti-newton" else "IPOPT through CasADi, moment form"
        head = f"- {label} ({what}) ≥ 30× faster than {BASELINE} on dipole.yaml, in time to solution: "
        got = target_speedup(tts, BASELINE, label)
        if got:
            med, lo, hi, kind, n, key, d = got
            where = ("" if key is None else
                     f"; at f*(1+{key}), the tightest gap {BASELINE} reaches on every seed: it stops short of "
                     f"f*(1+{tts['tol']:g}), so at that tolerance it never solves")
            cold = speedup(d, BASELINE, label, True, key)
            print(head + f"**{'met' if med >= 30 else 'not met'}, {fmt_interval(med, lo, hi, kind)}** warm "
                  f"(median of {n} per-seed ratios, interval {kind}{'; all of it ≥ 30×' if lo >= 30 else ''}); "
                  f"cold (build included) {fmt_interval(*cold[:4])}{where}.")
        elif tts:
            print(head + f"**not judged**: {why_not_judged(tts, BASELINE, label)} (see Time to solution).")
        elif label in rows:
            note = ("" if base_status == "converged" else
                    f"; the baseline {status_text(base_status)}, so this is not a time-to-solution ratio")
            print(head + f"**not measured** (pass --tts). Time to stop: {base / rows[label][0]:.0f}× "
                  f"({rows[label][0] * 1e3:.1f} ms vs {base:.2f} s{note}).")
    for label, limit in (("ti-newton", 0.005), ("ti-sym", 0.005), ("ml-joint", 0.2)):
        if label in rows:
            med = rows[label][0]
            target = f"≤ {limit * 1e3:g} ms" if limit < 0.1 else f"≤ {limit:g} s"
            got = target_speedup(tts, BASELINE, label)
            vs = (f"{fmt_interval(*got[:4])} faster than {BASELINE} in time to solution, per-seed median"
                  + ("" if got[5] is None else f" at f*(1+{got[5]})") if got else
                  f"{base / med:.0f}× {BASELINE}'s time to stop" + ("" if base_status == "converged" else
                                                                   f", which {status_text(base_status)}"))
            print(f"- {label} {target} on dipole.yaml: **{'met' if med <= limit else 'not met'}, {med * 1e3:.1f} ms** "
                  f"median time to stop ({units(med, 'dipole', label)} × ref), {status_text(rows[label][4])} ({vs}; "
                  f"{rows[label][5]} iterations).")
    if tts:
        equal_formulation(tts)
    for label in ("ti-newton", "ti-casadi"):
        big = [x for x in scaling if x[0] == label and x[1] == 1_000_000]
        if big:
            print(f"- N = 10^6 in ≤ 5 s: **{'met' if big[0][2] <= 5 else 'not met'}, {big[0][2]:.2f} s** "
                  f"({label}, moment form, {status_text(big[0][3])}; linear in N, see µs per sample).")
    for label in ("ti-newton", "ti-casadi", "ml-joint"):
        per = {n: (med / n, its) for lab, n, med, _, its in scaling if lab == label}
        if len(per) > 1:
            lo, hi = min(per), max(per)
            (a, ia), (b, ib) = per[lo], per[hi]
            # The iteration count follows the data, not N: per iteration shows the cost's growth alone
            # (not with coarse levels, whose work the count on all samples leaves out).
            coarse = any(getattr(x, "coarse", ()) for x in (ia, ib))
            each = ("" if not (ia and ib) else f"; {ia} and {ib} iterations" if coarse else
                    f"; per iteration ×{(b / ib) / (a / ia):.2f}, {ia} and {ib} iterations")
            print(f"- {label}, time per sample from N = {lo:g} to {hi:g}: ×{b / a:.2f} "
                  f"({a * 1e6:.1f} → {b * 1e6:.1f} µs{each}; 1 would be exactly linear).")
    memory = json.load(open(memory_path)) if memory_path else []
    for m in memory:
        if m["label"] in ("ti-newton", "ti-casadi") and m["n"] == 1_000_000:
            print(f"- N = 10^6, memory ≤ 2 GB: **{'met' if m['peak_rss_mb'] <= 2048 else 'not met'}, "
                  f"{m['peak_rss_mb']:.0f} MB** peak resident ({m['label']}; process, with the simulated data).")
    kernels = collections.Counter(b["extra_info"]["kernel"] for b in doc["benchmarks"]
                                  if b["extra_info"].get("label") == "ml-joint" and "kernel" in b["extra_info"])
    issue30_targets(rows, scaling, tables30, memory, units, [x for x in map(ml_joint_growth, paths) if x], kernels)
    print("\n## Scaling with N (random attitudes)\n")
    print("| estimator | N | median solve (s) | × ref | µs per sample | status | iterations |")
    print("|---|---|---|---|---|---|---|")
    for label, n, med, status, it in sorted(scaling):
        print(f"| {label} | {n} | {med:.4f} | {units(med, 'scaling', label, n)} | {med / n * 1e6:.2f} | {status} | "
              f"{it} |")
    if sensor:
        print("\n## One sensor, sensor-random.yaml, N = 1080 (per-sensor estimators)\n")
        print("| estimator | median solve (ms) | × ref | min – max (ms) | rounds | status | iterations |")
        print("|---|---|---|---|---|---|---|")
        for label, (med, lo, hi, rounds, status, it) in sensor.items():
            print(f"| {label} | {med * 1e3:.2f} | {units(med, 'sensor', label)} | {lo * 1e3:.2f} – {hi * 1e3:.2f} | "
                  f"{rounds} | {status} | {it} |")
    for title, (group, unit) in {"Solve phase alone, dipole.yaml, N = 1080 (moments built outside the timing)":
                                 ("solve phase", 1e-3),
                                 "One sensor, vehicle.yaml, N = 6000 (issue 30's single-sensor targets)":
                                 ("vehicle.yaml", 1e-3),
                                 "The whole default job (benchmarks/test_run_speed.py, a fresh process)":
                                 ("magbench run dipole.yaml", 1.0)}.items():
        if tables30[group]:
            name = "ms" if unit < 1 else "s"
            print(f"\n## {title}\n")
            print(f"| row | median ({name}) | × ref | min – max ({name}) | rounds | status / CPU |")
            print("|---|---|---|---|---|---|")
            for label, (med, lo, hi, rounds, info) in tables30[group].items():
                what = (f"{info.get('status')}, {info.get('iterations')} iterations" if "status" in info else
                        f"workers' CPU {info['cpu_s']:.1f} s, --jobs {info.get('jobs')}")
                print(f"| {label} | {med / unit:.3g} | {units(med, 'extra', info['group'], label)} | {lo / unit:.3g} – "
                      f"{hi / unit:.3g} | {rounds} | {what} |")
    if io:
        print("\n## Reading a 10^6-row data.csv (benchmarks/test_io.py)\n")
        base = io.get("pandas.read_csv", float("nan"))
        print("| reader | median (s) | × ref | ratio to pandas.read_csv |")
        print("|---|---|---|---|")
        for label, med in io.items():
            print(f"| {label} | {med:.2f} | {units(med, 'io', label)} | {med / base:.2f} |")
    if tts:
        tts_section(tts)
    if memory:
        print("\n## Memory (benchmarks/peak_memory.py: one process per row, random attitudes)\n")
        print("| estimator | N | status | resident before the fit (MB) | peak resident (MB) | fit's numpy peak (MB) |")
        print("|---|---|---|---|---|---|")
        for m in memory:
            print(f"| {m['label']} | {m['n']} | {m['status']} | {m['rss_before_fit_mb']:.0f} | "
                  f"{m['peak_rss_mb']:.0f} | {m['fit_traced_peak_mb']:.0f} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="pytest-benchmark JSON files of the same code; the last gives the tables "
                    "(none: the time-to-solution section alone)")
    ap.add_argument("--memory", help="JSON written by benchmarks/peak_memory.py")
    ap.add_argument("--tts", help="JSON written by benchmarks/time_to_solution.py: adds the time-to-solution section "
                    "and judges the speed-up targets on it")
    args = ap.parse_args()
    if not args.runs and not args.tts:
        ap.error("give pytest-benchmark JSON files, --tts, or both")
    main(args.runs, args.memory, args.tts)
