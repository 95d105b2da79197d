"""Monte Carlo runner: scenario x estimators x seeds -> tidy rows (one per estimator and seed).

Trial k uses seed `scenario.seed + k`, and every estimator sees the same data in a trial. An
estimator that raises, returns non-finite numbers or stops early yields a row with its status
and message; the other estimators and seeds still run. The runner knows nothing about any
particular estimator: it goes through the registry and the common result type.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .estimators import make_estimator
from .metrics import evaluate, reference_ct, truth_tensor_rmse
from .scenario import EstimatorSpec, Scenario
from .simulate import simulate

ACCURACY_COLUMNS = ["err_T13", "err_E13", "err_T24", "err_E24", "ct_mean", "ct_rms", "tensor_rmse"]
REFERENCE_COLUMNS = ["ct_theory_mean", "ct_theory_rms", "ct_raw_mean", "ct_raw_rms", "tensor_rmse_true_params"]
COLUMNS = ["scenario", "estimator", "seed", "status", "message", "n_samples", "iterations", "nfev",
           "build_s", "fit_s", *ACCURACY_COLUMNS, "c", *REFERENCE_COLUMNS]


def label(spec: EstimatorSpec) -> str:
    """'ti-scipy[jac=2-point]': the estimator's name with its options, as on the CLI."""
    if not spec.options:
        return spec.name
    return f"{spec.name}[{','.join(f'{k}={v}' for k, v in sorted(spec.options.items()))}]"


@dataclass
class RunResult:
    scenario: Scenario
    trials: pd.DataFrame  # COLUMNS, one row per (estimator, seed)
    estimates: list[dict]  # {estimator, seed, params: {...}, c}
    ct_series: dict  # first seed: {'theory': (N,), 'raw': (N,), label: (N,)} in nT/m, for figures


def check_estimators(specs) -> None:
    """Instantiate every estimator once so that a bad name or option stops the run up front."""
    for spec in specs:
        make_estimator(spec.name, spec.options, spec.where or label(spec))


def run_trial(scn: Scenario, specs: tuple[EstimatorSpec, ...], seed: int, keep_series: bool = False):
    """All estimators on one seed's data -> (rows, estimates, C_T series or None)."""
    from .tensor import array_tensor, c_t

    data = simulate(scn, seed)
    ref = reference_ct(data)
    ref["tensor_rmse_true_params"] = truth_tensor_rmse(data)
    series = None
    if keep_series:
        series = {"raw": c_t(array_tensor(data.measurements, data.positions))}
        if data.truth is not None and data.truth.B_true is not None:
            series["theory"] = c_t(array_tensor(data.truth.B_true, data.positions))
    rows, estimates = [], []
    for spec in specs:
        name = label(spec)
        row = {"scenario": scn.name, "estimator": name, "seed": seed, "n_samples": data.n_samples, **ref}
        try:
            est = make_estimator(spec.name, spec.options, spec.where or name)
            res = est.fit(data)
            finite = np.all(np.isfinite(res.params.as_vector()))
            status, message = (res.status, res.message) if finite else ("failed", "non-finite parameters")
            row.update(status=status, message=message, iterations=res.iterations, nfev=res.nfev,
                       build_s=res.build_s, fit_s=res.fit_s, c=math.nan if res.c is None else res.c)
            row.update(evaluate(res, data) if finite else {k: math.nan for k in ACCURACY_COLUMNS})
            estimates.append({"estimator": name, "seed": seed, "status": status, "params": res.params.as_dict(),
                              "c": res.c})
            if keep_series and finite:
                series[name] = c_t(res.tensor(data))
        except Exception as exc:  # one failing estimator must not end the run
            msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
            if os.environ.get("MAGBENCH_DEBUG"):
                traceback.print_exc()
            row.update(status="failed", message=msg, iterations=0, nfev=0, build_s=math.nan, fit_s=math.nan,
                       c=math.nan, **{k: math.nan for k in ACCURACY_COLUMNS})
        rows.append(row)
    return rows, estimates, series


def _trial_worker(args):
    scn, specs, seed, keep = args
    return run_trial(scn, specs, seed, keep)


def run(scn: Scenario, *, seeds: int | None = None, estimators: tuple[EstimatorSpec, ...] | None = None,
        jobs: int = 1, progress=None) -> RunResult:
    """Run `seeds` trials (default: the scenario's `trials`) of every estimator.

    jobs > 1 runs trials in that many worker processes; each builds its own solvers.
    progress: optional callable(done, total, elapsed_s).
    """
    specs = tuple(estimators if estimators is not None else scn.estimators)
    check_estimators(specs)
    n = seeds if seeds is not None else scn.trials
    work = [(scn, specs, scn.seed + k, k == 0) for k in range(n)]
    rows, estimates, series = [], [], {}
    t0 = time.perf_counter()
    if jobs > 1 and n > 1:
        # Spawned workers (not forked) read the one-thread BLAS setting when they import numpy.
        ctx = multiprocessing.get_context("spawn")
        saved = {v: os.environ.get(v) for v in _BLAS_VARS}
        os.environ.update({v: "1" for v in _BLAS_VARS})
        try:
            pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old
        with pool:
            outputs = pool.map(_trial_worker, work)
            for done, out in enumerate(outputs, 1):
                _collect(out, rows, estimates, series)
                if progress:
                    progress(done, n, time.perf_counter() - t0)
    else:
        for done, w in enumerate(work, 1):
            _collect(_trial_worker(w), rows, estimates, series)
            if progress:
                progress(done, n, time.perf_counter() - t0)
    trials = pd.DataFrame(rows, columns=COLUMNS)
    return RunResult(scn, trials, estimates, series)


def _collect(out, rows, estimates, series):
    r, e, s = out
    rows.extend(r)
    estimates.extend(e)
    if s is not None:
        series.update(s)


# Worker processes share the cores: one BLAS thread each avoids oversubscription.
_BLAS_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
