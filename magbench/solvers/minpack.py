"""SciPy's least_squares(method='lm') (MINPACK lmder/lmdif) with the iteration callback.

MINPACK's loop runs in Fortran and scipy passes no callback to it, so the callback is called
from the residual: at the first evaluation (the start) and at every evaluation that lowers the
cost 0.5 |r|^2 below the best so far. A stop raises inside the residual, which unwinds MINPACK;
the best point so far is returned with status -2 (scipy's code for a callback stop). Without a
callback, least_squares runs untouched.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from .callback import STOPPED, Monitor


class _Stop(Exception):
    """Raised in the residual when the callback asks to stop."""


def lm(fun, x0, jac, monitor: Monitor | None = None, **kwargs) -> OptimizeResult:
    """least_squares(fun, x0, jac=jac, method='lm', **kwargs), the monitor called as above.

    A stopped solve returns x (the best point), cost, fun, status -2, message STOPPED, nfev
    (residual evaluations) and njev None."""
    if not monitor:
        return least_squares(fun, x0, jac=jac, method="lm", **kwargs)
    best = {"cost": np.inf, "x": None, "fun": None, "nfev": 0}

    def watched(x):
        r = fun(x)
        best["nfev"] += 1
        cost = 0.5 * float(np.dot(r, r))
        if cost < best["cost"]:
            best.update(cost=cost, x=np.array(x, dtype=float), fun=np.array(r))
            if monitor(x, cost):
                raise _Stop
        return r

    try:
        return least_squares(watched, x0, jac=jac, method="lm", **kwargs)
    except _Stop:
        return OptimizeResult(x=best["x"], cost=best["cost"], fun=best["fun"], status=-2, message=STOPPED,
                              nfev=best["nfev"], njev=None, success=False)


def status_of(res: OptimizeResult, finite: bool) -> str:
    """The result status of a least_squares solve: converged (a tolerance met, the estimate
    finite), not_converged (evaluation limit, or stopped by the callback) or failed."""
    if res.status > 0 and finite:
        return "converged"
    return "not_converged" if res.status in (0, -2) else "failed"
