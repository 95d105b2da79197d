"""Turn pytest-benchmark JSONs into results/performance.md.

    pytest benchmarks/ --benchmark-only --benchmark-json=/tmp/bench.json
    python benchmarks/peak_memory.py ti-casadi:1000000 ml-joint:100000 > /tmp/memory.json   # optional
    python benchmarks/report.py /tmp/bench.json [more runs.json ...] [--memory /tmp/memory.json] > results/performance.md

The tables are those of the last run. With several runs of the same code (this machine is
shared: one run's medians can be 1.5x another's), the dipole table gains a column with every
run's median, and the targets are judged on the median of those medians.
"""

import argparse
import json
import platform
import statistics

BASELINE = "ti-scipy[jac=2-point]"


def dipole_medians(path: str) -> dict[str, float]:
    """label -> median solve (s) of the dipole.yaml rows of one run."""
    doc = json.load(open(path))
    return {b["extra_info"]["label"]: b["stats"]["median"] for b in doc["benchmarks"]
            if "n" not in b["extra_info"] and not (b.get("group") or "").startswith("sensor-random")}


def main(paths: list[str], memory_path: str | None = None) -> None:
    doc = json.load(open(paths[-1]))
    runs = [dipole_medians(p) for p in paths]
    rows = {}
    scaling = []
    sensor = {}
    for b in doc["benchmarks"]:
        info, st = b["extra_info"], b["stats"]
        if (b.get("group") or "").startswith("sensor-random"):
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
    print(f"| estimator | median solve (ms) | min – max (ms) | rounds | status | iterations | speed-up vs {BASELINE} |"
          + extra)
    print("|---|---|---|---|---|---|---|" + ("---|" if many else ""))
    base = rows.get(BASELINE, (float("nan"),))[0]
    for label, (med, lo, hi, rounds, status, it) in rows.items():
        seen = " / ".join(f"{r[label] * 1e3:.4g}" if r[label] < 10 else f"{r[label] * 1e3:.0f}" for r in runs if label in r)
        print(f"| {label} | {med * 1e3:.2f} | {lo * 1e3:.2f} – {hi * 1e3:.2f} | {rounds} | {status} | {it} | "
              f"{base / med:.1f}× |" + (f" {seen} |" if many else ""))

    def typical(label: str) -> float:
        """The median over runs of the run medians (s)."""
        return statistics.median(r[label] for r in runs if label in r)

    if many:
        print(f"\nRuns: {len(runs)} of the same estimator code, one after another (the tables are the last "
              "run's); the targets below take the median of the runs' medians.")
    rows = {label: (typical(label),) + v[1:] for label, v in rows.items()}
    base = rows.get(BASELINE, (float("nan"),))[0]
    tc = rows.get("ti-casadi", (float("nan"),))[0]
    print("\n## Targets of the speed issue, as measured here\n")
    print(f"- ti-casadi ≥ 30× faster than {BASELINE} on dipole.yaml: **{base / tc:.0f}×** "
          f"({tc * 1e3:.1f} ms vs {base:.2f} s); note the baseline stops at its evaluation limit, not converged.")
    for label, limit in (("ti-casadi", 0.005), ("ti-sym", 0.005), ("ml-joint", 0.2)):
        if label in rows:
            med = rows[label][0]
            target = f"≤ {limit * 1e3:g} ms" if limit < 0.1 else f"≤ {limit:g} s"
            print(f"- {label} {target} on dipole.yaml: **{'met' if med <= limit else 'not met'}, {med * 1e3:.1f} ms** "
                  f"({base / med:.0f}× faster than {BASELINE}; {rows[label][5]} iterations).")
    big = [x for x in scaling if x[0] == "ti-casadi" and x[1] == 1_000_000]
    if big:
        print(f"- N = 10^6 in ≤ 5 s: **{'met' if big[0][2] <= 5 else 'not met'}, {big[0][2]:.2f} s** "
              "(ti-casadi, moment form; linear in N, see µs per sample).")
    for label in ("ti-casadi", "ml-joint"):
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
        if m["label"] == "ti-casadi" and m["n"] == 1_000_000:
            print(f"- N = 10^6, memory ≤ 2 GB: **{'met' if m['peak_rss_mb'] <= 2048 else 'not met'}, "
                  f"{m['peak_rss_mb']:.0f} MB** peak resident (process, with the simulated data).")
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
    if memory:
        print("\n## Memory (benchmarks/peak_memory.py: one process per row, random attitudes)\n")
        print("| estimator | N | status | resident before the fit (MB) | peak resident (MB) | fit's numpy peak (MB) |")
        print("|---|---|---|---|---|---|")
        for m in memory:
            print(f"| {m['label']} | {m['n']} | {m['status']} | {m['rss_before_fit_mb']:.0f} | {m['peak_rss_mb']:.0f} | "
                  f"{m['fit_traced_peak_mb']:.0f} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="pytest-benchmark JSON files of the same code; the last gives the tables")
    ap.add_argument("--memory", help="JSON written by benchmarks/peak_memory.py")
    args = ap.parse_args()
    main(args.runs, args.memory)
