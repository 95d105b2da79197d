"""What the trials of every problem kind share: the estimator's label, its fit timed by the
runner's clock, and the row fields of a result or of an estimator that raised (array_trial.py,
sensor_trial.py)."""

from __future__ import annotations

import math
import time
import traceback
import warnings

from ..errors import MagbenchInputError
from ..estimators import make_estimator
from ..io.estimator_spec import EstimatorSpec
from .options import RunOptions


def label(spec: EstimatorSpec) -> str:
    """'ti-scipy[jac=2-point]': the estimator's name with its options, as on the CLI."""
    if not spec.options:
        return spec.name
    return f"{spec.name}[{','.join(f'{k}={v}' for k, v in sorted(spec.options.items()))}]"


def fit_timed(est, data, callback=None):
    """est.prepare(data) then est.solve(callback), each timed by the same clock for every
    estimator: the result with build_s (prepare: data checks, caches, solver construction,
    start point) and fit_s (solve: the iterations and the result) in s."""
    t0 = time.perf_counter()
    est.prepare(data)
    t1 = time.perf_counter()
    res = est.solve(callback)
    res.build_s, res.fit_s = t1 - t0, time.perf_counter() - t1
    return res


def make_and_fit(spec: EstimatorSpec, data, where: str, options: RunOptions):
    """The estimator of spec and its timed fit on data -> (estimator, result, None), or (None,
    None, failed_fields) when making or fitting it raised: the estimator's failure, recorded in
    its row (the run goes on). Only this is caught: what the trial does with the result (the
    metrics) raises. where: the trial, for messages; options: the plug-in path and --debug."""
    try:
        est = make_estimator(spec.name, spec.options, spec.where or label(spec), options.plugin_path)
        return est, fit_timed(est, data), None
    except Exception as exc:  # one failing estimator must not end the run; recorded with its type  # noqa: BLE001
        return None, None, failed_fields(exc, where, options.debug)


def result_fields(res, where: str, warn_unidentifiable: bool = False) -> dict:
    """The row columns every estimator's result gives: status (failed when an estimate is not
    finite), message (with a NOT IDENTIFIABLE note when the Jacobian is rank deficient),
    iterations, nfev, build_s, fit_s, jac_rank, jac_cond, n_free."""
    finite = res.finite()
    status, message = (res.status, res.message) if finite else ("failed", "non-finite parameters")
    i = res.identifiability
    ident = ({"jac_rank": i.jac_rank, "jac_cond": i.jac_cond, "n_free": i.n_free} if i is not None else
             {"jac_rank": math.nan, "jac_cond": math.nan, "n_free": math.nan})
    if ident["jac_rank"] < ident["n_free"]:
        message += (f"; NOT IDENTIFIABLE: Jacobian rank {ident['jac_rank']} of {ident['n_free']} "
                    "(the motion does not excite every parameter)")
        if warn_unidentifiable:
            warnings.warn(f"{where}: parameters not identifiable from this motion "
                          f"(Jacobian rank {ident['jac_rank']} of {ident['n_free']})", stacklevel=3)
    return {**ident, "status": status, "message": message, "iterations": res.iterations, "nfev": res.nfev,
            "build_s": res.build_s, "fit_s": res.fit_s}


def failed_fields(exc: Exception, where: str, debug: bool = False) -> dict:
    """The row columns of an estimator that raised: status failed, the exception's first line as
    the message, NaN elsewhere; bad input (MagbenchInputError) also warns, naming `where`;
    debug (RunOptions.debug, --debug): the traceback too, on stderr."""
    if debug:
        traceback.print_exception(exc)
    if isinstance(exc, MagbenchInputError):
        warnings.warn(f"{where}: {exc}", stacklevel=3)
    return {"status": "failed", "message": f"{type(exc).__name__}: {exc}".splitlines()[0], "iterations": 0,
            "nfev": 0, "build_s": math.nan, "fit_s": math.nan, "c": math.nan, "jac_rank": math.nan,
            "jac_cond": math.nan, "n_free": math.nan}
