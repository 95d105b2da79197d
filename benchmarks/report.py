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
import json
import platform
import statistics

BASELINE = "ti-scipy[jac=2-point]"
SCIPY_LM = ("ti-scipy", "ti-scipy[jac=2-point]")  # the references of the time-to-solution ratios
STOPPED = {"not_converged": "stopped at its limit, not converged", "failed": "failed"}


def status_text(status) -> str:
    return STOPPED.get(status, status)


def tts_seconds(tts: dict | None, label: str, tol: str | None = None) -> float | None:
    """Median over the seeds of a solver's time to solution (s), at the JSON's tolerance or at
    one of its looser ones (tol as the key, e.g. '1e-06'); None if never reached on a seed or
    not measured."""
    if not tts:
        return None
    per = [s["solvers"][label]["tts_s"] if tol is None else s["solvers"][label].get("tts_by_tol", {}).get(tol)
           for s in tts["seeds"] if label in s["solvers"]]
    if not per or any(t is None for t in per):
        return None
    return statistics.median(per)


def tts_ratio(tts: dict | None, ref: str, label: str):
    """(t_ref / t_label, tolerance key or None, t_label, t_ref) of the median times to solution:
    at the JSON's tolerance, else at the tightest looser one both reach on every seed (key says
    which); None if there is none."""
    if not tts:
        return None
    for key in [None] + [f"{x:g}" for x in tts.get("looser_tols", [])]:
        t, tr = tts_seconds(tts, label, key), tts_seconds(tts, ref, key)
        if t and tr:
            return tr / t, key, t, tr
    return None


def tts_section(tts: dict) -> None:
    """Per seed and solver: time to solution, time to stop, iterations, status, and the ratios
    against SciPy's LM (analytic and 2-point Jacobians)."""
    tol = tts.get("tol", 1e-9)
    print(f"\n## Time to solution (same objective, f <= f*(1+{tol:g}))\n")
    print("benchmarks/time_to_solution.py: each solver once per data set (dipole.yaml, N = 1080), with the "
          "estimator's defaults, to its own stop; f* is the lowest cost any solver reached on that data set, all "
          "on the same objective f = 0.5 sum_i ((I1_i - c)/RESIDUAL_SCALE)^2 (extra['cost']; every final point "
          "re-evaluated in the per-sample form to check the scale). Time to solution: the first wall time, from "
          "the start of the fit's timed interval, at which the best cost so far is <= f*(1+tol); total: the "
          "fit's time to its stop (traced, one run: noisier than the medians above). Iterations: n/a where SciPy "
          "does not count them (finite differences); evaluations: of the residuals or objective. Speed-up vs X: "
          "X's time to solution over the solver's; only against a reference that reached f*.\n")
    refs = SCIPY_LM
    print("| seed | solver | time to solution (ms) | total (ms) | iterations | evaluations | status | "
          "final gap (f - f*)/f* | " + " | ".join(f"speed-up vs {r}" for r in refs) + " |")
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(refs))
    stopped = []
    for s in tts["seeds"]:
        for label, r in s["solvers"].items():
            t = r["tts_s"]
            cells = []
            for ref in refs:
                tr = s["solvers"].get(ref, {}).get("tts_s")
                if ref not in s["solvers"]:
                    cells.append("— (not run)")
                elif tr is None:
                    # At the tightest looser gap that both reach, said as such.
                    both = [(k, s["solvers"][ref]["tts_by_tol"][k], r["tts_by_tol"][k])
                            for k in (f"{x:g}" for x in tts.get("looser_tols", []))
                            if s["solvers"][ref].get("tts_by_tol", {}).get(k) and r.get("tts_by_tol", {}).get(k)]
                    cells.append(f"{both[0][1] / both[0][2]:.3g}× at f*(1+{both[0][0]})" if both
                                 else f"— ({ref} never reached f*)")
                elif t is None:
                    cells.append("— (never reached f*)")
                else:
                    cells.append(f"{tr / t:.3g}×")
            if r["status"] != "converged":
                stopped.append((s["seed"], label, r))
            print(f"| {s['seed']} | {label} | {'never' if t is None else f'{t * 1e3:.4g}'} | "
                  f"{r['total_s'] * 1e3:.4g} | {r['iterations'] if r['iterations'] >= 0 else 'n/a'} | {r['nfev']} | "
                  f"{status_text(r['status'])} | "
                  f"{r['final_gap']:.1e} | " + " | ".join(cells) + " |")
    print()
    for s in tts["seeds"]:
        for label, r in s["solvers"].items():
            if r["status"] == "converged" and r["tts_s"] is None:
                print(f"- Seed {s['seed']}, {label}: converged by its own test ({r['message']}) at a gap of "
                      f"{r['final_gap']:.1e}, above {tol:g}: never within the tolerance.")
    for seed, label, r in stopped:
        reach = ("it had reached f* before its stop" if r["tts_s"] is not None
                 else f"it never reached f* (gap {r['final_gap']:.1e})")
        print(f"- Seed {seed}, {label}: {status_text(r['status'])} ({r['message']}; {r['nfev']} evaluations); {reach}.")
    labels = list(dict.fromkeys(lab for s in tts["seeds"] for lab in s["solvers"]))
    for ref in refs:
        tr = tts_seconds(tts, ref)
        key, test = None, f"f*(1+{tol:g})"
        if tr is None:
            # The reference stops short of f*(1+tol) (finite differences limit the accuracy LM can
            # reach): the ratios at the tightest looser gap it does reach, said as such.
            looser = [f"{x:g}" for x in tts.get("looser_tols", [])]
            key = next((k for k in looser if tts_seconds(tts, ref, k) is not None), None)
            worst = max((s["solvers"][ref]["final_gap"] for s in tts["seeds"] if ref in s["solvers"]), default=None)
            why = ("it was not run" if worst is None else
                   f"it did not reach f*(1+{tol:g}) on every seed (largest final gap {worst:.1e})")
            if key is None:
                print(f"- Ratios against {ref}: none, {why}.")
                continue
            tr, test = tts_seconds(tts, ref, key), f"f*(1+{key}), a looser test, since {ref}: {why}"
        parts = []
        for label in labels:
            t = tts_seconds(tts, label, key)
            if label != ref:
                parts.append(f"{label} {tr / t:.3g}×" if t else f"{label} — (never reached it on some seed)")
        print(f"- Median over the seeds of the time to reach {test}; speed-up vs {ref} ({tr * 1e3:.4g} ms): "
              + "; ".join(parts) + ".")
    over = [r.get("callback_overhead_s", r.get("wrapper_overhead_s")) / r["total_s"]
            for s in tts["seeds"] for r in s["solvers"].values() if r["total_s"]]
    scale = max(r["cost_rel_diff"] for s in tts["seeds"] for r in s["solvers"].values())
    print("- Tracing overhead (time inside the iteration callback, measured by it): at most "
          f"{max(over) * 100:.2g} % of a fit. Reported cost against the per-sample objective at the final point: "
          f"within {scale:.1e} relative.")
    if tts.get("date"):
        print(f"- Measured {tts['date'][:10]}, SciPy {tts.get('scipy')}, CasADi {tts.get('casadi')}; ti-scipy's "
              f"default max_nfev: {tts.get('defaults', {}).get('ti-scipy', {}).get('max_nfev')}.")


def dipole_medians(path: str) -> dict[str, float]:
    """label -> median solve (s) of the dipole.yaml rows of one run."""
    doc = json.load(open(path))
    return {b["extra_info"]["label"]: b["stats"]["median"] for b in doc["benchmarks"]
            if "n" not in b["extra_info"]
            and not (b.get("group") or "").startswith(("sensor-random", "data.csv", "HTML report"))}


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
    for b in doc["benchmarks"]:
        info, st = b["extra_info"], b["stats"]
        if (b.get("group") or "").startswith("HTML report"):
            continue  # benchmarks/test_report_html.py: its numbers are in the JSON (browser_load_ms)
        if (b.get("group") or "").startswith("data.csv"):
            io[info["label"]] = st["median"]
        elif (b.get("group") or "").startswith("sensor-random"):
            sensor[info["label"]] = (st["median"], st["min"], st["max"], st["rounds"], info.get("status"),
                                     info.get("iterations"))
        elif "n" in info:
            scaling.append((info["label"], info["n"], st["median"], info.get("status"), info.get("iterations")))
        else:
            rows[info["label"]] = (st["median"], st["min"], st["max"], st["rounds"], info.get("status"),
                                   info.get("iterations"))
    m = doc["machine_info"]
    print("# Performance (measured; indicative for this machine only)\n")
    print(f"Machine: {m.get('cpu', {}).get('brand_raw', platform.processor())}, "
          f"{m.get('cpu', {}).get('count', '?')} cores, Python {m.get('python_version')}, "
          f"{doc.get('datetime', '')[:10]}. All rows in one process, one after the other; solvers "
          "built before timing (a second trial of the same size builds nothing).\n")
    print("## dipole.yaml, seed 1, N = 1080 (the paper's three turns)\n")
    many = len(runs) > 1
    extra = f" medians of {len(runs)} runs (ms) |" if many else ""
    print("| estimator | median solve (ms) | min – max (ms) | rounds | status | iterations | "
          f"time-to-stop ratio vs {BASELINE} |"
          + extra)
    print("|---|---|---|---|---|---|---|" + ("---|" if many else ""))
    base = rows.get(BASELINE, (float("nan"),))[0]
    for label, (med, lo, hi, rounds, status, it) in rows.items():
        seen = " / ".join(f"{r[label] * 1e3:.4g}" if r[label] < 10 else f"{r[label] * 1e3:.0f}"
                          for r in runs if label in r)
        print(f"| {label} | {med * 1e3:.2f} | {lo * 1e3:.2f} – {hi * 1e3:.2f} | {rounds} | {status_text(status)} | "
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
    print("\n## Targets of the speed issue, as measured here\n")
    # Speed-ups are judged on time to solution (same objective, f <= f*(1+1e-9)): a solver
    # stopped at its limit has not solved anything, so its time to stop is no basis.
    seeds = ", ".join(str(x["seed"]) for x in tts["seeds"]) if tts else ""
    for label in ("ti-newton", "ti-casadi"):
        what = "magbench's Newton, moment form" if label == "ti-newton" else "IPOPT through CasADi, moment form"
        head = f"- {label} ({what}) ≥ 30× faster than {BASELINE} on dipole.yaml, in time to solution: "
        got = tts_ratio(tts, BASELINE, label)
        if got:
            ratio, key, t, tr = got
            where = ("" if key is None else
                     f"; at f*(1+{key}), the tightest gap {BASELINE} reaches on every seed: it stops short of "
                     f"f*(1+{tts['tol']:g}), so at that tolerance it never solves")
            print(head + f"**{'met' if ratio >= 30 else 'not met'}, {ratio:.0f}×** ({t * 1e3:.1f} ms vs {tr:.2f} s, "
                  f"medians over seeds {seeds}{where}).")
        elif tts:
            print(head + f"**not judged**: {label} or {BASELINE} reached none of the tested gaps on every seed "
                  "(see Time to solution).")
        elif label in rows:
            note = ("" if base_status == "converged" else
                    f"; the baseline {status_text(base_status)}, so this is not a time-to-solution ratio")
            print(head + f"**not measured** (pass --tts). Time to stop: {base / rows[label][0]:.0f}× "
                  f"({rows[label][0] * 1e3:.1f} ms vs {base:.2f} s{note}).")
    for label, limit in (("ti-newton", 0.005), ("ti-sym", 0.005), ("ml-joint", 0.2)):
        if label in rows:
            med = rows[label][0]
            target = f"≤ {limit * 1e3:g} ms" if limit < 0.1 else f"≤ {limit:g} s"
            got = tts_ratio(tts, BASELINE, label)
            vs = (f"{got[0]:.0f}× faster than {BASELINE} in time to solution"
                  + ("" if got[1] is None else f" at f*(1+{got[1]})") if got else
                  f"{base / med:.0f}× {BASELINE}'s time to stop" + ("" if base_status == "converged" else
                                                                   f", which {status_text(base_status)}"))
            print(f"- {label} {target} on dipole.yaml: **{'met' if med <= limit else 'not met'}, {med * 1e3:.1f} ms** "
                  f"median time to stop, {status_text(rows[label][4])} ({vs}; {rows[label][5]} iterations).")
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
            # The iteration count follows the data, not N: per iteration shows the cost's growth alone.
            each = f"; per iteration ×{(b / ib) / (a / ia):.2f}, {ia} and {ib} iterations" if ia and ib else ""
            print(f"- {label}, time per sample from N = {lo:g} to {hi:g}: ×{b / a:.2f} "
                  f"({a * 1e6:.1f} → {b * 1e6:.1f} µs{each}; 1 would be exactly linear).")
    memory = json.load(open(memory_path)) if memory_path else []
    for m in memory:
        if m["label"] in ("ti-newton", "ti-casadi") and m["n"] == 1_000_000:
            print(f"- N = 10^6, memory ≤ 2 GB: **{'met' if m['peak_rss_mb'] <= 2048 else 'not met'}, "
                  f"{m['peak_rss_mb']:.0f} MB** peak resident ({m['label']}; process, with the simulated data).")
    print("\n## Scaling with N (random attitudes)\n")
    print("| estimator | N | median solve (s) | µs per sample | status | iterations |")
    print("|---|---|---|---|---|---|")
    for label, n, med, status, it in sorted(scaling):
        print(f"| {label} | {n} | {med:.4f} | {med / n * 1e6:.2f} | {status} | {it} |")
    if sensor:
        print("\n## One sensor, sensor-random.yaml, N = 1080 (per-sensor estimators)\n")
        print("| estimator | median solve (ms) | min – max (ms) | rounds | status | iterations |")
        print("|---|---|---|---|---|---|")
        for label, (med, lo, hi, rounds, status, it) in sensor.items():
            print(f"| {label} | {med * 1e3:.2f} | {lo * 1e3:.2f} – {hi * 1e3:.2f} | {rounds} | {status} | {it} |")
    if io:
        print("\n## Reading a 10^6-row data.csv (benchmarks/test_io.py)\n")
        base = io.get("pandas.read_csv", float("nan"))
        print("| reader | median (s) | ratio to pandas.read_csv |")
        print("|---|---|---|")
        for label, med in io.items():
            print(f"| {label} | {med:.2f} | {med / base:.2f} |")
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
