"""Time to solution of the TI solvers on the same objective (benchopt's convention).

    python -m benchmarks.time_to_solution --seeds 1,2,3 --json /tmp/tts.json --figure results/time_to_solution.png
    python benchmarks/report.py /tmp/bench.json --tts /tmp/tts.json > results/performance.md

ti-scipy (SciPy least_squares, LM), ti-scipy[jac=2-point], ti-casadi (IPOPT through CasADi
nlpsol, and its variants) and ti-newton minimise the same TI objective
f = 0.5 sum_i ((I1_i - c)/RESIDUAL_SCALE)^2 over the same free coordinates from the same start
point. Each runs once per data set (dipole.yaml, one seed) to its own stop, with the
estimator's defaults (make_estimator), while a trace of (wall time since the fit started, f)
is recorded. f* is the lowest cost any solver reaches on that data set; a solver's time to
solution is the first time its best cost so far is <= f* (1 + 1e-9), or never.

The traces come from the estimators' iteration callback (magbench.solvers.callback, a
Recorder): nothing is patched. Each fit is est.prepare(data) (start point, moments, residual
functions, solver construction: build_s) then est.solve(recorder), whose wall time is the
trace's time zero and its end (total_s, the runner's fit_s). The callback is called at the
start point and at every accepted step (MINPACK: every residual evaluation that lowers the
cost, finite-difference probes included; IPOPT: every iteration; Newton: every step). Solver
construction is excluded: every solver first makes one untraced fit on the data set (warm-up,
and the reference for the callback's overhead) and one traced fit (ti-casadi builds its solver
with an iteration callback then) before the timed one. The plotted and judged cost is the best
cost so far (for these monotone solvers, the current iterate's cost).

The trace's scale is checked: each solver's final point is evaluated in the per-sample
objective (ti_model.sample_functions at the final z), against its reported cost and the trace's
last value.
"""

from __future__ import annotations

import argparse
import datetime
import inspect
import json
import math
import platform
import sys
import time

import numpy as np

TOL = 1e-9  # relative: solved when f <= f* (1 + TOL)
LOOSER = (1e-6, 1e-3)  # also recorded: the first times at these looser gaps (tts_by_tol)
DEFAULT_SOLVERS = ("ti-scipy,ti-scipy[jac=2-point],ti-casadi,ti-casadi[hessian=exact],"
                   "ti-casadi[formulation=samples],ti-newton")
STOPPED = {"not_converged": "stopped at its limit, not converged"}
FLOOR = 1e-16  # the plot's floor for the relative gap (the best solver's own gap is 0)


def ipopt_callback_cost(repeats: int = 60) -> float:
    """Seconds per IPOPT iteration that an iteration callback adds (CasADi's call included): a
    small NLP solved with and without ti_casadi's IterationCallback, interleaved, median of the
    paired differences over the iterations."""
    import casadi as ca

    from magbench.estimators.ti_casadi import IterationCallback
    from magbench.solvers.callback import Monitor, Recorder

    x, p = ca.MX.sym("x", 21), ca.MX.sym("p", 100)
    nlp = {"x": x, "p": p, "f": ca.sumsqr(x - 1) ** 2 + ca.sum1(p)}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    cb = IterationCallback("calibrate_iteration", 21)
    plain = ca.nlpsol("calibrate_plain", "ipopt", nlp, opts)
    traced = ca.nlpsol("calibrate_traced", "ipopt", nlp, {**opts, "iteration_callback": cb})
    P = np.zeros(100)
    diffs = []
    for _ in range(repeats):
        cb.monitor = Monitor(Recorder())
        t0 = time.perf_counter()
        plain(x0=0, p=P)
        t1 = time.perf_counter()
        traced(x0=0, p=P)
        diffs.append((time.perf_counter() - t1) - (t1 - t0))
    cb.monitor = None
    return max(float(np.median(diffs)), 0.0) / (traced.stats()["iter_count"] + 1)


TRACED = ("ti-scipy", "ti-newton", "ti-casadi")  # the estimators of the same TI objective


# --- one data set -----------------------------------------------------------------------------

def reference_cost(data, z: np.ndarray, d13: float, d24: float) -> float:
    """0.5 sum_i r_i^2 of the per-sample residuals at the internal vector z (ti_model)."""
    from magbench.models.ti_model import data_matrix, sample_functions

    f_r, _ = sample_functions()
    r = np.asarray(f_r.map(data.n_samples)(z, data_matrix(data.measurements), [1 / d13, 1 / d24])).ravel()
    return 0.5 * float(r @ r)


def run_one(label: str, data, untraced: bool, callback_cost: float = 0.0) -> dict:
    from magbench.bench.trial import fit_timed
    from magbench.estimators import make_estimator
    from magbench.io.estimator_spec import parse_estimator_list
    from magbench.solvers.callback import Recorder

    (spec,) = parse_estimator_list(label)
    if spec.name not in TRACED:
        raise SystemExit(f"{label}: not an estimator of the TI objective (only {', '.join(TRACED)})")
    est = make_estimator(spec.name, spec.options)
    d13, d24 = est.check_data(data)
    plain = fit_timed(est, data) if untraced else None  # warm-up (caches built) and the untraced reference
    fit_timed(est, data, Recorder())  # warm-up of the traced path (ti-casadi: its solver with a callback)
    t0 = time.perf_counter()
    est.prepare(data)
    trace = Recorder()
    trace.start()  # time zero: the start of the solve phase
    res = est.solve(trace)
    res.fit_s, res.build_s = time.perf_counter() - trace.t0, trace.t0 - t0
    if not trace.cost:
        raise RuntimeError(f"{label}: the callback was never called")
    t, f = np.asarray(trace.t), np.asarray(trace.cost)
    reported = float(res.cost)
    ref = reference_cost(data, np.asarray(res.x, dtype=float), d13, d24) if res.x is not None else math.nan
    # The callback's own time: Recorder's bookkeeping; for IPOPT also CasADi's side of each call
    # (calibrated once per process, ipopt_callback_cost).
    overhead = max(trace.overhead_s, callback_cost * len(f)) if spec.name == "ti-casadi" else trace.overhead_s
    return {
        "label": label, "status": res.status, "message": res.message, "iterations": int(res.iterations),
        "nfev": int(res.nfev), "total_s": float(res.fit_s), "untraced_total_s": float(plain.fit_s) if plain else None,
        "untraced_status": plain.status if plain else None, "build_s": float(res.build_s), "cost": reported,
        "cost_ref": ref, "cost_rel_diff": abs(reported - ref) / ref if ref else math.nan,
        "trace_last_rel_diff": abs(f[-1] - reported) / reported if reported else math.nan,
        "n_evaluations": len(f), "callback_overhead_s": overhead,
        "f0": float(f[0]), "f_final_eval": float(f[-1]), "f_best": float(f.min()),
        "_t": t, "_f": f,
    }


def best_so_far_steps(t: np.ndarray, f: np.ndarray) -> tuple[list[float], list[float]]:
    """The points where the best cost so far drops, and the last point (a step function)."""
    best = np.minimum.accumulate(f)
    keep = np.ones(len(f), dtype=bool)
    keep[1:] = best[1:] < best[:-1]
    keep[-1] = True
    return t[keep].tolist(), best[keep].tolist()


def run_seed(scn, seed: int, labels: list[str], untraced: bool, callback_cost: float = 0.0) -> dict:
    from magbench.sim.simulate import simulate

    data = simulate(scn, seed)
    rows = []
    for label in labels:
        print(f"  seed {seed}: {label} ...", file=sys.stderr, flush=True)
        rows.append(run_one(label, data, untraced, callback_cost))
        r = rows[-1]
        print(f"    {r['status']}, {r['iterations']} iterations, {r['total_s'] * 1e3:.1f} ms, cost {r['cost']:.15g}",
              file=sys.stderr, flush=True)
    f_star = min(min(r["f_best"], r["cost"]) for r in rows)
    who = min(rows, key=lambda r: min(r["f_best"], r["cost"]))["label"]
    out = {}
    for r in rows:
        t, f = r.pop("_t"), r.pop("_f")
        best = np.minimum.accumulate(f)
        r["tts_by_tol"] = {}
        for tol in (TOL,) + LOOSER:
            hit = np.nonzero(best <= f_star * (1 + tol))[0]
            r["tts_by_tol"][f"{tol:g}"] = float(t[hit[0]]) if len(hit) else None
        r["tts_s"] = r["tts_by_tol"][f"{TOL:g}"]
        r["final_gap"] = (r["f_best"] - f_star) / f_star
        r["trace_t_s"], r["trace_best_f"] = best_so_far_steps(t, f)
        out[r["label"]] = r
    return {"seed": seed, "n_samples": data.n_samples, "f_star": f_star, "f_star_by": who, "solvers": out}


def figure(doc: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = doc["seeds"]
    fig, axes = plt.subplots(1, len(seeds), figsize=(5.2 * len(seeds), 4.4), sharey=True, squeeze=False)
    labels = list(seeds[0]["solvers"])
    colours = {lab: f"C{i}" for i, lab in enumerate(labels)}
    for ax, s in zip(axes[0], seeds, strict=True):
        f_star = s["f_star"]
        for lab, r in s["solvers"].items():
            t = np.asarray(r["trace_t_s"])
            gap = np.maximum((np.asarray(r["trace_best_f"]) - f_star) / f_star, FLOOR)
            t = np.append(t, r["total_s"])  # the step function holds until the solver stops
            gap = np.append(gap, gap[-1])
            ax.step(t, gap, where="post", color=colours[lab], label=lab, lw=1.4)
            ax.plot(t[-1], gap[-1], "x", color=colours[lab], ms=7)
            if r["tts_s"] is not None:
                ax.plot(r["tts_s"], _gap_at(r, f_star), "o", color=colours[lab], ms=5)
        ax.axhline(TOL, color="0.4", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time since the fit started (s)")
        stopped = [lab for lab, r in s["solvers"].items() if r["status"] != "converged"]
        ax.set_title(f"seed {s['seed']} (N = {s['n_samples']})" + ("\nstopped at a limit/failed: " + ", ".join(stopped)
                                                                   if stopped else ""), fontsize=9)
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].set_ylabel(f"(best f so far - f*) / f*   (floored at {FLOOR:g})")
    handles, names = axes[0][0].get_legend_handles_labels()
    ncol = min(len(names), 2 if len(seeds) == 1 else 3 * len(seeds))
    fig.legend(handles, names, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(f"{doc['scenario'].rsplit('/', 1)[-1]}, same TI objective\n"
                 f"o: first time f <= f* (1 + {TOL:g}) (dashed line), x: the solver stops", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.035 * math.ceil(len(names) / ncol), 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _gap_at(r: dict, f_star: float) -> float:
    """The relative gap of the best cost at the time to solution (floored for the log axis)."""
    t, f = np.asarray(r["trace_t_s"]), np.asarray(r["trace_best_f"])
    i = int(np.searchsorted(t, r["tts_s"], side="right")) - 1
    return max((f[max(i, 0)] - f_star) / f_star, FLOOR)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=None, help="scenario YAML (default: scenarios/dipole.yaml)")
    ap.add_argument("--seeds", default="1", help="comma-separated seeds, e.g. 1,2,3")
    ap.add_argument("--solvers", default=DEFAULT_SOLVERS, help=f"estimator labels (default: {DEFAULT_SOLVERS})")
    ap.add_argument("--json", default="/tmp/tts.json", help="where to write the traces and results")
    ap.add_argument("--figure", default=None, help="where to save the figure (PNG); none if omitted")
    ap.add_argument("--warmup", choices=("each", "first"), default="each",
                    help="untraced warm-up fit on every data set (default; also the overhead reference) "
                         "or on the first only (solvers are cached per process)")
    ap.add_argument("--from-json", help="no runs: redraw the figure and the summary from this JSON")
    args = ap.parse_args(argv)
    if args.from_json:
        doc = json.load(open(args.from_json))
        if args.figure:
            figure(doc, args.figure)
        print(summary(doc))
        return

    import scipy

    from magbench.bench.testing import SCENARIOS
    from magbench.estimators import resolve
    from magbench.io import scenario
    from magbench.io.estimator_spec import parse_estimator_list

    path = args.scenario or str(SCENARIOS / "dipole.yaml")
    scn = scenario.load(path)
    parse_estimator_list(args.solvers)  # checks the syntax
    labels = _split_labels(args.solvers)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    defaults = {name: {k: (v.default if v.default is not inspect.Parameter.empty else None)
                       for k, v in inspect.signature(resolve(name).__init__).parameters.items() if k != "self"}
                for name in TRACED}
    import casadi

    doc = {
        "what": "time to solution on the same TI objective: first wall time with best f <= f*(1+tol)",
        "tol": TOL, "looser_tols": list(LOOSER), "scenario": path, "solvers": labels,
        "cost": "f = 0.5 sum_i ((I1_i - c)/RESIDUAL_SCALE)^2, the estimators' result.cost",
        "trace": "best cost so far (= the current iterate's cost for these monotone solvers), from the "
                 "iteration callback; time from the start of the solve phase (the runner's fit_s)",
        "date": datetime.datetime.now().isoformat(timespec="seconds"), "python": platform.python_version(),
        "machine": platform.processor() or platform.machine(), "scipy": scipy.__version__,
        "casadi": casadi.__version__, "defaults": defaults, "seeds": [],
    }
    cost = ipopt_callback_cost() if any(lab.startswith("ti-casadi") for lab in labels) else 0.0
    doc["ipopt_callback_cost_s"] = cost
    for i, seed in enumerate(seeds):
        doc["seeds"].append(run_seed(scn, seed, labels, untraced=args.warmup == "each" or i == 0, callback_cost=cost))
    with open(args.json, "w") as fh:
        json.dump(doc, fh, indent=1, default=float)
    if args.figure:
        figure(doc, args.figure)
    print(summary(doc))


def _split_labels(text: str) -> list[str]:
    """'a,b[x=1,y=2],c' -> ['a', 'b[x=1,y=2]', 'c'] (commas inside brackets kept)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text + ","):
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            if text[start:i].strip():
                parts.append(text[start:i].strip())
            start = i + 1
    return parts


def summary(doc: dict) -> str:
    lines = []
    for s in doc["seeds"]:
        lines.append(f"seed {s['seed']}: f* = {s['f_star']:.15g} ({s['f_star_by']})")
        for lab, r in s["solvers"].items():
            tts = f"{r['tts_s'] * 1e3:10.1f}" if r["tts_s"] is not None else "     never"
            lines.append(f"  {lab:34s} tts {tts} ms  total {r['total_s'] * 1e3:10.1f} ms  it {r['iterations']:5d}  "
                         f"{STOPPED.get(r['status'], r['status']):13s} gap {r['final_gap']:.1e}  "
                         f"overhead {r['callback_overhead_s'] * 1e3:.2f} ms "
                         f"({r['n_evaluations']} evals)  cost vs ref {r['cost_rel_diff']:.1e}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
