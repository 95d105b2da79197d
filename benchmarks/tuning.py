"""Re-check the measured defaults on the tuning seeds, disjoint from the reported ones.

The committed scenarios report seeds 1..20 (``seed: 1``, ``trials: 20``; the gate's baseline
1..3). Defaults chosen by measurement must be chosen on other seeds: this script declares the
tuning range 1000-1199 and measures there, on dipole.yaml and dipole-random.yaml:

1. gauss_newton_steps of the moment-form Newton TI (``ti-newton``, or ``ti-casadi`` with
   solver=newton before the split): the fraction of seeds whose final cost is within REL of
   the lowest cost any TI solver found on that seed (IPOPT included), and the iterations.
2. ti-sym's Newton (exact Hessian from the start, newton.AVMAX = 0.75) against Gauss-Newton
   steps first, other AVMAX and ti-sym[solver=lm] with a cap that lets MINPACK converge.
3. ml-joint's damping and acceleration constants: the defaults against the plain lam/3 rule
   and acceleration=false (module constants patched for the run; restored afterwards).
4. ti-casadi IPOPT tol=1e-8 (against 1e-10): reaches the best cost? returns success?

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python -m benchmarks.tuning [--seeds 1000-1199]
        [--ml-seeds 1000-1099] [--parts gn,sym,ml,ipopt] [--out tuning.md] [--json raw.json]

Seed s is ``simulate(scenario, s)``, i.e. the runner's trial k = s - scenario.seed. The
Markdown summary goes to stdout (and --out); progress to stderr. One process, no workers.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import sys
import time
from pathlib import Path

import numpy as np

from magbench.estimators import REGISTRY, make_estimator, resolve
from magbench.io import scenario as scenario_mod
from magbench.sim.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("dipole", "dipole-random")
TUNING_SEEDS = "1000-1199"
REL = 1e-9  # "the same minimum": a cost within this fraction of the lowest one found on the seed
GN_STEPS = (0, 5, 10, 15, 20, 30)
IPOPT_TOLS = (1e-8, 1e-10)
AVMAX_ALT = (0.5, 1.0)
LM_NFEV = 100000  # enough for MINPACK to stop on its own tolerances
LM_COMMITTED_NFEV = 500  # ti-sym's max_nfev default as committed (SciPy's own for 'lm' here: 100 x 25)


def lm_default_nfev():
    """ti-sym's max_nfev default now (None: SciPy's, 100 n = 2500 for 'lm' with a Jacobian)."""
    default = inspect.signature(resolve("ti-sym").__init__).parameters["max_nfev"].default
    return 100 * 25 if default is None else int(default)
ML_SETTINGS = {
    "default": ({}, {}),
    "lam/3 rule": ({"LAM_DOWN": 3.0, "LAM_DOWN_POOR": 3.0}, {}),
    "acceleration=false": ({}, {"acceleration": False}),
}
PARTS = ("gn", "sym", "ml", "ipopt")


def parse_seeds(text: str) -> list[int]:
    """'1000-1199' or '1000,1003,1010-1020' -> the seeds."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def _accepts(name: str, key: str) -> bool:
    return key in inspect.signature(resolve(name).__init__).parameters


def newton_ti(gn_steps: int):
    """The moment-form Newton TI: 'ti-newton' once registered, else ti-casadi[solver=newton]."""
    if "ti-newton" in REGISTRY:
        return "ti-newton", make_estimator("ti-newton", {"gauss_newton_steps": gn_steps})
    return "ti-casadi[solver=newton]", make_estimator("ti-casadi", {"solver": "newton", "gauss_newton_steps": gn_steps})


def ipopt_ti(tol: float):
    opts = {"tol": tol}
    if _accepts("ti-casadi", "solver"):
        opts["solver"] = "ipopt"
    return make_estimator("ti-casadi", opts)


@contextlib.contextmanager
def patched(module, **values):
    """Module constants set for the duration (restored even on error)."""
    old = {k: getattr(module, k) for k in values}
    for k, v in values.items():
        if not hasattr(module, k):
            raise AttributeError(f"{module.__name__} has no {k}")
        setattr(module, k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(module, k, v)


@contextlib.contextmanager
def newton_gn_first(steps: int):
    """newton.minimize with gauss_newton_steps=steps for callers that do not pass it (ti-sym)."""
    from magbench.solvers import newton

    orig = newton.minimize

    def minimize(objective, w0, **kw):
        kw.setdefault("gauss_newton_steps", steps)
        return orig(objective, w0, **kw)

    newton.minimize = minimize
    try:
        yield
    finally:
        newton.minimize = orig


def fit(est, data) -> dict:
    t0 = time.perf_counter()
    try:
        r = est.fit(data)
    except Exception as exc:  # noqa: BLE001 -- one failing fit must not end the run; recorded in its row
        return {"status": "error", "message": f"{type(exc).__name__}: {exc}", "iterations": 0, "nfev": 0,
                "cost": float("nan"), "rms": float("nan"), "wall_s": time.perf_counter() - t0}
    return {"status": r.status, "message": r.message, "iterations": int(r.iterations), "nfev": int(r.nfev),
            "cost": float(r.cost if r.cost is not None else np.nan),
            "rms": float(r.extra.get("residual_rms_nT", np.nan)), "wall_s": time.perf_counter() - t0}


def run_seed(scn, seed: int, parts: set, ml: bool, labels: dict) -> list[dict]:
    from magbench.solvers import block_lm, newton

    data = simulate(scn, seed)
    rows = []

    def add(part, variant, res):
        rows.append({"scenario": scn.name, "seed": seed, "part": part, "variant": variant, **res})

    if "gn" in parts or "ipopt" in parts:
        for k in GN_STEPS:
            labels["newton"], est = newton_ti(k)
            add("ti", f"gn={k}", fit(est, data))
        for tol in IPOPT_TOLS:
            add("ti", f"ipopt tol={tol:g}", fit(ipopt_ti(tol), data))
    if "sym" in parts:
        add("sym", "newton (default)", fit(make_estimator("ti-sym", {"solver": "newton"}), data))
        with newton_gn_first(15):
            add("sym", "newton, 15 GN steps first", fit(make_estimator("ti-sym", {"solver": "newton"}), data))
        for a in AVMAX_ALT:
            with patched(newton, AVMAX=a):
                add("sym", f"newton, AVMAX={a:g}", fit(make_estimator("ti-sym", {"solver": "newton"}), data))
        lm = fit(make_estimator("ti-sym", {"solver": "lm", "max_nfev": LM_NFEV}), data)
        add("sym", f"lm (max_nfev={LM_NFEV})", lm)
        # A cap gives the same run as the big one whenever MINPACK stops well before it.
        for cap in sorted({LM_COMMITTED_NFEV, lm_default_nfev()}):
            if lm["nfev"] > cap // 2 or lm["status"] != "converged":
                capped = make_estimator("ti-sym", {"solver": "lm", "max_nfev": cap})
                add("sym", f"lm (max_nfev={cap})", fit(capped, data))
            else:
                add("sym", f"lm (max_nfev={cap})", {**lm, "wall_s": float("nan")})
    if ml:
        for variant, (consts, opts) in ML_SETTINGS.items():
            with patched(block_lm, **consts):
                add("ml", variant, fit(make_estimator("ml-joint", opts), data))
    return rows


# ----------------------------------------------------------------------------- summary
def _q(x, q):
    return float(np.quantile(x, q)) if len(x) else float("nan")


def _table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _by(rows, part, scn):
    """{variant: {seed: row}} of one part and scenario, variants in first-seen order."""
    out = {}
    for r in rows:
        if r["part"] == part and r["scenario"] == scn:
            out.setdefault(r["variant"], {})[r["seed"]] = r
    return out


def _best(by, key="cost", exclude=()):
    seeds = sorted(set().union(*(v.keys() for v in by.values()))) if by else []
    best = {}
    for s in seeds:
        vals = [v[s][key] for name, v in by.items() if s in v and name not in exclude and np.isfinite(v[s][key])]
        best[s] = min(vals) if vals else float("nan")
    return best


def _excess(row, best, key="cost"):
    """Relative excess of a cost over the seed's best (rms^2 for ml-joint)."""
    f, b = row[key], best[row["seed"]]
    if key == "rms":
        f, b = f * f, b * b
    return (f - b) / abs(b) if np.isfinite(f) and b else float("inf")


def _status_counts(rs):
    counts = {}
    for r in rs:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def _variant_rows(by, best, key="cost"):
    out = []
    for name, per in by.items():
        rs = [per[s] for s in sorted(per)]
        ex = np.array([_excess(r, best, key) for r in rs])
        it = np.array([r["iterations"] for r in rs])
        walls = [r["wall_s"] for r in rs if np.isfinite(r["wall_s"])]
        high = ex > REL
        worst = float(np.max(ex)) if len(ex) else float("nan")
        out.append([name, f"{int((~high).sum())}/{len(rs)}",
                    ", ".join(str(r["seed"]) for r, h in zip(rs, high, strict=True) if h)[:120] or "-",
                    f"{worst:.2g}", f"{np.median(it):g}", f"{_q(it, 0.9):g}", f"{it.max()}",
                    _status_counts(rs), f"{1e3 * np.median(walls):.0f}" if walls else "-"])
    return out


VARIANT_HEADER = ["variant", "at best (within 1e-9)", "seeds above best", "max excess (rel.)", "iter. median",
                  "p90", "max", "status", "fit ms (median)"]


def summary(rows, args, runtime_s, labels) -> str:
    scns = [s for s in SCENARIOS if any(r["scenario"] == s for r in rows)]
    seeds = sorted({r["seed"] for r in rows})
    out = ["# Tuning seeds: measured defaults re-checked", "",
           f"Seeds {args.seeds} ({len(seeds)} seeds reached; ml-joint on {args.ml_seeds}) of "
           f"{', '.join(s + '.yaml' for s in scns)}; one process; total {runtime_s:.0f} s. 'At best': the final "
           f"cost within {REL:g} relative of the lowest cost any variant in the table found on that seed.", ""]
    for scn in scns:
        ti = _by(rows, "ti", scn)
        if ti:
            best = _best(ti)
            name = labels.get("newton", "ti-newton")
            out += [f"## {scn}: moment-form Newton TI ({name}) gauss_newton_steps, and IPOPT tol", "",
                    "Best: over gn=0..30 and IPOPT (tol 1e-8, 1e-10).", ""]
            out += _table(VARIANT_HEADER, _variant_rows(ti, best)) + [""]
            ip = ti.get("ipopt tol=1e-08", {})
            if ip:
                newton_best = _best(ti, exclude=[v for v in ti if v.startswith("ipopt")])
                ex = np.array([(ip[s]["cost"] - newton_best[s]) / newton_best[s] for s in sorted(ip)])
                out += [f"IPOPT tol=1e-8 against the lowest Newton cost: within 1e-9 on {(ex <= REL).sum()}/{len(ex)}, "
                        f"relative difference median {np.median(ex):.2g}, min {ex.min():.2g}, max {ex.max():.2g}.", ""]
        sym = _by(rows, "sym", scn)
        if sym:
            best = _best(sym)
            out += [f"## {scn}: ti-sym", "", "Best: over every row of this table.", ""]
            out += _table(VARIANT_HEADER, _variant_rows(sym, best)) + [""]
            lm = sym.get(f"lm (max_nfev={LM_NFEV})", {})
            lines = []
            for name, per in sym.items():
                if not name.startswith("newton") or not lm:
                    continue
                rel = np.array([(per[s]["cost"] - lm[s]["cost"]) / lm[s]["cost"] for s in sorted(per) if s in lm])
                above = [s for s in sorted(per) if s in lm and (per[s]["cost"] - lm[s]["cost"]) / lm[s]["cost"] > REL]
                below = int((rel < -REL).sum())
                lines.append([name, f"{len(above)}/{len(rel)}", ", ".join(map(str, above))[:120] or "-", below,
                              f"{rel.max():.2g}", f"{rel.min():.2g}"])
            if lines:
                out += [f"Against lm (max_nfev={LM_NFEV}):", ""]
                out += _table(["newton variant", "above lm (>1e-9)", "seeds", "below lm (<-1e-9)", "max rel.",
                               "min rel."], lines) + [""]
            if lm:
                nf = np.array([lm[s]["nfev"] for s in sorted(lm)])
                n_big = sum(1 for s in lm if lm[s]["status"] != "converged")
                caps = []
                for cap in sorted({LM_COMMITTED_NFEV, lm_default_nfev()}):
                    capped = sym.get(f"lm (max_nfev={cap})", {})
                    n_cap = sum(1 for s in capped if capped[s]["status"] != "converged")
                    caps.append(f"at max_nfev={cap}: {n_cap}/{len(capped)} not converged "
                                f"({(nf > cap).sum()} seeds need more evaluations)")
                out += [f"lm residual evaluations (max_nfev={LM_NFEV}): median {np.median(nf):g}, p90 "
                        f"{_q(nf, 0.9):g}, max {nf.max()}; not converged at {LM_NFEV}: {n_big}/{len(lm)}; "
                        + "; ".join(caps) + f". (max_nfev committed: {LM_COMMITTED_NFEV}; current default: "
                        f"{lm_default_nfev()}.)", ""]
        ml = _by(rows, "ml", scn)
        if ml:
            best = _best(ml, key="rms")
            out += [f"## {scn}: ml-joint damping and acceleration", "",
                    "Cost compared as residual_rms_nT^2 (the cost up to a constant); best over the rows.", ""]
            out += _table(VARIANT_HEADER, _variant_rows(ml, best, key="rms")) + [""]
            d = ml.get("default", {})
            for name, per in ml.items():
                if name == "default":
                    continue
                diff = np.array([abs(per[s]["rms"] - d[s]["rms"]) for s in sorted(per) if s in d])
                nf = np.array([per[s]["nfev"] for s in sorted(per)])
                out.append(f"- {name}: |rms - rms(default)| max {diff.max():.2g} nT; nfev median {np.median(nf):g}, "
                           f"max {nf.max()}.")
            nf = np.array([d[s]["nfev"] for s in sorted(d)])
            out += [f"- default: nfev median {np.median(nf):g}, max {nf.max()}.", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.tuning", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default=TUNING_SEEDS, help="tuning seeds, e.g. 1000-1199 (default)")
    p.add_argument("--ml-seeds", default="1000-1099", help="the seeds ml-joint runs on (~0.8 s a fit; default "
                                                           "1000-1099); 'none' skips it")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--parts", default=",".join(PARTS), help=f"any of {','.join(PARTS)}")
    p.add_argument("--out", help="also write the Markdown summary here")
    p.add_argument("--json", help="write the raw rows (one per fit) here")
    args = p.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    ml_seeds = set() if args.ml_seeds == "none" else set(parse_seeds(args.ml_seeds))
    parts = set(args.parts.split(","))
    if parts - set(PARTS):
        p.error(f"--parts: unknown {', '.join(sorted(parts - set(PARTS)))}")
    reported = set(range(1, 21))
    if reported & (set(seeds) | ml_seeds):
        print(f"warning: tuning seeds overlap the reported seeds 1-20: {sorted(reported & set(seeds))}",
              file=sys.stderr)
    t0 = time.perf_counter()
    rows, labels = [], {}
    for name in args.scenarios.split(","):
        scn = scenario_mod.load(ROOT / "scenarios" / f"{name}.yaml")
        for i, seed in enumerate(seeds):
            rows += run_seed(scn, seed, parts, "ml" in parts and seed in ml_seeds, labels)
            if (i + 1) % 10 == 0 or i + 1 == len(seeds):
                print(f"{name}: {i + 1}/{len(seeds)} seeds, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    runtime = time.perf_counter() - t0
    text = summary(rows, args, runtime, labels)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=0, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
