"""Monte Carlo runner: scenario x estimators x seeds -> tidy rows (one per estimator and seed).

Trial k uses seed `scenario.seed + k`, and every estimator sees the same data in a trial. An
estimator that raises, returns non-finite numbers or stops early yields a row with its status
and message; the other estimators and seeds still run. The runner knows nothing about any
particular estimator: it goes through the registry and the common result type.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import signal
import threading
import time
import traceback
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from .errors import MagbenchInputError
from .estimators import make_estimator
from .metrics import difference_tensor_rmse, evaluate, reference_ct, stream_fields, truth_tensor_rmse
from .scenario import EstimatorSpec, Scenario
from .simulate import simulate

ACCURACY_COLUMNS = ["err_T13", "err_E13", "err_T24", "err_E24", "ct_mean", "ct_rms", "tensor_rmse",
                    "tensor_rmse_model"]
REFERENCE_COLUMNS = ["ct_theory_mean", "ct_theory_rms", "ct_raw_mean", "ct_raw_rms", "tensor_rmse_true_params",
                     "tensor_rmse_differences"]
# Root-trace Cramér-Rao bounds of the full measurement model (crlb.py), in the units of err_* and
# tensor_rmse; crlb_rank: rank of the reduced Fisher matrix (62 unknowns; the gauge with unknown
# attitudes: 3 directions in a gradient field, 5 in a uniform one).
CRLB_COLUMNS = ["crlb_T13", "crlb_E13", "crlb_T24", "crlb_E24", "crlb_tensor", "crlb_rank"]
SURVEY_COLUMNS = ["survey_peak_err_m", "survey_pbr", "survey_tensor_rmse"]
SURVEY_REFERENCE = [f"{c}_{w}" for w in ("raw", "theory", "truth") for c in ("survey_peak_err_m", "survey_pbr")]
# Per-sensor calibrations (one-sensor recordings, real or simulated), nT. _fit: on the samples
# the estimator saw; _holdout: on the held-out blocks of a recording; _raw: uncalibrated readings.
# Against a simulation's truth: err_offset nT, err_soft_iron %, err_gyro_bias rad/s, err_time_offset_ms.
# Estimated streams and world field (attitude-fit): time_offset_ms and its cluster-robust standard
# error (ms), the world gradient G_xx ... G_yz and the largest standard error of the five (nT/m).
SENSOR_COLUMNS = ["n_fit", "n_holdout", "mag_rms_fit", "mag_rms_holdout", "world_rms_fit", "world_rms_holdout",
                  "field_rmse", "err_offset", "err_soft_iron", "err_gyro_bias", "err_time_offset_ms",
                  "time_offset_ms", "time_offset_se_ms", "G_xx", "G_xy", "G_xz", "G_yy", "G_yz", "G_se_max"]
SENSOR_REFERENCE = ["mag_rms_raw_fit", "mag_rms_raw_holdout", "world_rms_raw_fit", "world_rms_raw_holdout",
                    "field_rmse_raw", "noise_floor", "dropped_rows", "crlb_offset_magnitude"]
COLUMNS = ["scenario", "estimator", "seed", "status", "message", "n_samples", "iterations", "nfev",
           "build_s", "fit_s", *ACCURACY_COLUMNS, "c", "jac_rank", "jac_cond", "n_free", *REFERENCE_COLUMNS,
           *CRLB_COLUMNS, *SURVEY_COLUMNS, *SURVEY_REFERENCE, *SENSOR_COLUMNS, *SENSOR_REFERENCE]


def swept_columns(trials: pd.DataFrame) -> list[str]:
    """The columns of a trials table that hold swept values: those that are not runner columns."""
    return [c for c in trials.columns if c not in COLUMNS]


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
    resumed: int = 0  # trials taken from the journal instead of being run
    sweep_keys: tuple[str, ...] = ()  # columns of trials that hold swept values
    truth_first_seed: object = None  # RelativeCalibration truth of the first seed, when known


def check_estimators(specs) -> None:
    """Instantiate every estimator once so that a bad name or option stops the run up front."""
    for spec in specs:
        make_estimator(spec.name, spec.options, spec.where or label(spec))


def is_sensor_scenario(scn: Scenario) -> bool:
    """True when the scenario's trials are per-sensor calibrations (a recording, or a simulated
    array other than the 4-sensor cross), run by sensor estimators; else array estimators."""
    return scn.recording is not None or scn.n_sensors != 4


def run_trial(scn: Scenario, specs: tuple[EstimatorSpec, ...], seed: int, keep_series: bool = False):
    """All estimators on one seed's data -> (rows, estimates, C_T series or None)."""
    from .tensor import array_tensor, c_t

    if is_sensor_scenario(scn):
        from .sensor_trial import run_sensor_trial

        return run_sensor_trial(scn, specs, seed, keep_series)
    data = simulate(scn, seed)
    ref = reference_ct(data)
    ref["tensor_rmse_true_params"] = truth_tensor_rmse(data)
    ref["tensor_rmse_differences"] = difference_tensor_rmse(data)
    ref.update(trial_crlb(scn, data))
    series = None
    if keep_series:
        series = {"raw": c_t(array_tensor(data.measurements, data.positions))}
        if data.truth is not None and data.truth.B_true is not None:
            series["theory"] = c_t(array_tensor(data.truth.B_true, data.positions))
    survey = None
    if scn.survey is not None and data.truth is not None:
        from .survey import evaluate_survey, profile_metrics, simulate_survey, target_coordinate

        sdata, s_line = simulate_survey(scn, data.truth, seed)
        survey = (sdata, s_line)
        raw_m, raw_ct = evaluate_survey(None, sdata, s_line, scn.survey)
        profiles = {"raw": raw_ct, "theory": c_t(array_tensor(sdata.truth.B_true, sdata.positions)),
                    "truth": c_t(sdata.truth.G_true)}
        for w in ("raw", "theory", "truth"):
            pm = profile_metrics(profiles[w], s_line, target_coordinate(scn.survey), scn.survey.background_beyond_m)
            ref[f"survey_peak_err_m_{w}"], ref[f"survey_pbr_{w}"] = pm["peak_err_m"], pm["pbr"]
        if keep_series:
            series.update({f"survey:{k}": v for k, v in profiles.items()})
            series["survey:s"] = s_line
    rows, estimates = [], []
    for spec in specs:
        name = label(spec)
        row = {"scenario": scn.name, "estimator": name, "seed": seed, "n_samples": data.n_samples, **ref}
        try:
            est = make_estimator(spec.name, spec.options, spec.where or name)
            if est.kind != "array":
                raise MagbenchInputError(f"{name}: calibrates each sensor on its own, not the array's T13/E13/T24/E24; "
                                         "run it on a one-sensor scenario or a recording")
            res = est.fit(data)
            fields = result_fields(res, f"{scn.name}, seed {seed}, {name}", warn_unidentifiable=True)
            finite, status = res.finite(), fields["status"]
            row.update(fields, c=math.nan if res.c is None else res.c)
            row.update(evaluate(res, data) if finite else {k: math.nan for k in ACCURACY_COLUMNS})
            row.update(stream_fields(res.extra, data.truth))
            estimates.append({"estimator": name, "seed": seed, "status": status, "params": res.params.as_dict(),
                              "c": res.c})
            if survey is not None and finite:
                sm, sct = evaluate_survey(res, survey[0], survey[1], scn.survey)
                row.update(sm)
                if keep_series:
                    series[f"survey:{name}"] = sct
            if keep_series and finite:
                series[name] = c_t(res.tensor(data))
        except Exception as exc:  # one failing estimator must not end the run
            row.update(failed_fields(exc, f"{scn.name}, seed {seed}, {name}"))
        rows.append(row)
    return rows, estimates, series


def result_fields(res, where: str, warn_unidentifiable: bool = False) -> dict:
    """The row columns every estimator's result gives: status (failed when an estimate is not
    finite), message (with a NOT IDENTIFIABLE note when the Jacobian is rank deficient),
    iterations, nfev, build_s, fit_s, jac_rank, jac_cond, n_free."""
    finite = res.finite()
    status, message = (res.status, res.message) if finite else ("failed", "non-finite parameters")
    ident = {k: res.extra.get(k, math.nan) for k in ("jac_rank", "jac_cond", "n_free")}
    if ident["jac_rank"] < ident["n_free"]:
        message += (f"; NOT IDENTIFIABLE: Jacobian rank {ident['jac_rank']} of {ident['n_free']} "
                    "(the motion does not excite every parameter)")
        if warn_unidentifiable:
            warnings.warn(f"{where}: parameters not identifiable from this motion "
                          f"(Jacobian rank {ident['jac_rank']} of {ident['n_free']})", stacklevel=3)
    return {**ident, "status": status, "message": message, "iterations": res.iterations, "nfev": res.nfev,
            "build_s": res.build_s, "fit_s": res.fit_s}


def failed_fields(exc: Exception, where: str) -> dict:
    """The row columns of an estimator that raised: status failed, the exception's first line as
    the message, NaN elsewhere; bad input (MagbenchInputError) also warns, naming `where`."""
    if os.environ.get("MAGBENCH_DEBUG"):
        traceback.print_exc()
    if isinstance(exc, MagbenchInputError):
        warnings.warn(f"{where}: {exc}", stacklevel=3)
    return {"status": "failed", "message": f"{type(exc).__name__}: {exc}".splitlines()[0], "iterations": 0,
            "nfev": 0, "build_s": math.nan, "fit_s": math.nan, "c": math.nan, "jac_rank": math.nan,
            "jac_cond": math.nan, "n_free": math.nan, **{k: math.nan for k in ACCURACY_COLUMNS}}


def trial_crlb(scn: Scenario, data) -> dict:
    """The CRLB columns for one simulated trial (NaN where there is no bound: a recording, no
    noise, or a model the bound does not cover)."""
    nan = {c: math.nan for c in CRLB_COLUMNS}
    if data.truth is None or data.truth.B_true is None or data.attitudes is None or not scn.sensor_errors.noise_rms_nT > 0:
        return nan
    from .crlb import scenario_crlb

    try:
        b = scenario_crlb(scn, data)
    except (ValueError, np.linalg.LinAlgError) as exc:
        warnings.warn(f"{scn.name}: no CRLB for this trial: {exc}", stacklevel=2)
        return nan
    return {**b.as_row(), "crlb_rank": b.rank}


_STOP = threading.Event()


def request_stop(*_args) -> None:
    """Ask a running `run` to stop after the trial in progress (a SIGINT handler).

    Raising KeyboardInterrupt inside a solve would not do: IPOPT catches it and returns a failed
    solve, which would be recorded as a failed trial.
    """
    _STOP.set()


def _worker_init(parent: int):
    """Pool workers: ignore SIGINT (the parent decides when to stop) and exit when the parent
    (pid `parent`, passed in: it may be dead before this runs) is gone. A killed parent
    (SIGKILL) leaves its workers blocked on the task queue for ever (they hold both ends of its
    pipe), so a daemon thread checks the parent every 0.5 s."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="magbench-parent-watch", daemon=True).start()


class Journal:
    """Finished trials, one JSON line each, appended and fsynced as they complete.

    A killed run leaves every finished trial here (a half-written last line is ignored), and the
    next run with the same out folder skips them. A trial's key covers the scenario's content,
    the estimators with their options, the seed and magbench's version, so a changed scenario
    or estimator list recomputes.
    """

    def __init__(self, path: Path | None):
        self.path = path
        self.done: dict[str, dict] = {}
        if path is not None and path.exists():
            for line in path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                    self.done[rec["key"]] = rec
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue  # the line a kill cut short

    @staticmethod
    def key(scn: Scenario, specs, seed: int) -> str:
        from . import __version__

        doc = {"scenario": scn.raw, "estimators": [label(s) for s in specs], "seed": seed, "version": __version__}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:24]

    def add(self, key: str, rows, estimates, series=None) -> None:
        if self.path is None:
            return
        rec = {"key": key, "rows": rows, "estimates": estimates}
        if series:
            rec["series"] = series  # the first seed's C_T curves, for the figures
        line = json.dumps(rec, default=_json_default, allow_nan=True) + "\n"
        with open(self.path, "a") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def _batch_worker(args):
    """One unit of work for a pool or a Dask worker: several trials, so that millisecond trials
    do not drown in scheduling. Solvers are built (and cached) inside the worker process."""
    scn, specs, items = args
    # Warnings travel back with the results: the parent shows them in its own format (a worker
    # process would print them raw, with a source line, on the shared stderr).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        outs = [(k, run_trial(scn, specs, seed, keep)) for k, seed, keep in items]
    return outs, [(str(w.message), w.category) for w in caught]


def available_cores() -> int:
    """Cores this process may run on (the affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def _batches(items: list, workers: int) -> list[list]:
    size = max(1, math.ceil(len(items) / (4 * workers)))  # ~4 batches per worker balance the load
    return [items[i:i + size] for i in range(0, len(items), size)]


class _OneThreadBLAS:
    """Environment for spawned workers: one BLAS thread each (2 cores, no oversubscription)."""

    def __enter__(self):
        self.saved = {v: os.environ.get(v) for v in _BLAS_VARS}
        os.environ.update({v: "1" for v in _BLAS_VARS})

    def __exit__(self, *exc):
        for v, old in self.saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def run(scn: Scenario, *, seeds: int | None = None, estimators: tuple[EstimatorSpec, ...] | None = None,
        jobs: int = 1, dask: str | None = None, progress=None, journal: str | Path | None = None) -> RunResult:
    """Run `seeds` trials (default: the scenario's `trials`) of every estimator.

    Executors: serial (jobs=1), local processes (jobs > 1; jobs=0: one per available core), or
    Dask (dask='local' for a LocalCluster of `jobs` single-threaded worker processes, or a
    scheduler address). Same seeds give the same numbers on every executor. progress: optional
    callable(done, total, elapsed_s). journal: a JSONL file of finished trials; those in it are
    not run again (resume). Warnings raised in workers are re-raised here, once per trial.
    """
    specs = tuple(estimators if estimators is not None else scn.estimators)
    check_estimators(specs)
    n = seeds if seeds is not None else scn.trials
    jr = Journal(Path(journal) if journal is not None else None)
    keys = [Journal.key(scn, specs, scn.seed + k) for k in range(n)]
    results: dict[int, tuple] = {}
    for k, key in enumerate(keys):
        if key in jr.done:
            series = jr.done[key].get("series")
            results[k] = (jr.done[key]["rows"], jr.done[key]["estimates"],
                          {name: np.array(v) for name, v in series.items()} if series else None)
    todo = [(k, scn.seed + k, k == 0) for k in range(n) if k not in results]
    t0 = time.perf_counter()
    _STOP.clear()
    count = 0

    def finished(batch):
        nonlocal count
        batch_out, caught = batch
        for message, category in caught:
            warnings.warn(message, category, stacklevel=2)
        for k, out in batch_out:
            results[k] = out
            jr.add(keys[k], out[0], out[1], out[2])
            count += 1
            if progress:
                progress(count, len(todo), time.perf_counter() - t0)
        if _STOP.is_set():
            raise KeyboardInterrupt

    if jobs < 0:
        raise MagbenchInputError(f"jobs: must be >= 0 (0: one per available core), got {jobs}")
    workers = jobs if jobs >= 1 else available_cores()
    if dask is not None and todo:
        _run_dask(dask, workers, [(scn, specs, b) for b in _batches(todo, workers)], finished)
    elif workers > 1 and len(todo) > 1:
        # The pool starts its workers lazily, at submit: the one-thread environment has to be in
        # place until then (it was not, and two 2-thread BLAS pools made ml-joint 5x slower).
        with _OneThreadBLAS(), ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                                   initializer=_worker_init, initargs=(os.getpid(),)) as pool:
            futures = [pool.submit(_batch_worker, (scn, specs, b)) for b in _batches(todo, workers)]
            try:
                for fut in as_completed(futures):
                    finished(fut.result())
            except KeyboardInterrupt:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    else:
        # One BLAS thread, as in the workers: OpenBLAS's sums depend on its thread count (the CRLB
        # and the TI fits differed in the last bits between serial and pool runs).
        with threadpool_limits(limits=1):
            for item in todo:
                finished(_batch_worker((scn, specs, [item])))
    rows, estimates, series = [], [], {}
    for k in range(n):  # seed order, whatever order the trials finished in
        _collect(results[k], rows, estimates, series)
    trials = pd.DataFrame(rows, columns=COLUMNS)
    truth = None
    try:  # the first seed's truth, for the report (cheap to recompute; not journalled)
        with warnings.catch_warnings():  # its warnings came with the trial already
            warnings.simplefilter("ignore")
            first = simulate(scn, scn.seed)
        truth = first.truth.relative() if first.truth is not None and first.n_sensors == 4 else None
    except Exception:
        truth = None
    return RunResult(scn, trials, estimates, series, resumed=n - len(todo), truth_first_seed=truth)


def _run_dask(address: str, workers: int, batches: list, finished) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError:
        raise MagbenchInputError('--dask: needs the optional extra: pip install "magbench[dask]"') from None
    cluster = None
    with _OneThreadBLAS():
        if address == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1")
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="10s")
            except Exception as exc:
                raise MagbenchInputError(f"--dask: cannot reach the scheduler at {address}: {exc}") from None
    try:
        futures = client.map(_batch_worker, batches, pure=False)
        for fut in dask_completed(futures):
            finished(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(scn: Scenario, **kw) -> RunResult:
    """`run` at every point of the scenario's sweep (or once without one); the swept values
    become columns of the tidy trials table, right after 'seed'."""
    from .scenario import sweep_points

    parts, estimates, series, resumed, truth = [], [], {}, 0, None
    for values, point in sweep_points(scn):
        r = run(point, **kw)
        truth = truth or r.truth_first_seed
        for i, (key, v) in enumerate(values.items()):
            r.trials.insert(3 + i, key, v)
        parts.append(r.trials)
        estimates += [{**e, **values} for e in r.estimates]
        series = series or r.ct_series
        resumed += r.resumed
    return RunResult(scn, pd.concat(parts, ignore_index=True), estimates, series, resumed,
                     tuple(path for path, _ in scn.sweep), truth)


def _collect(out, rows, estimates, series):
    r, e, s = out
    rows.extend(r)
    estimates.extend(e)
    if s is not None:
        series.update(s)


# Worker processes share the cores: one BLAS thread each avoids oversubscription.
_BLAS_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
