"""TI with SciPy's Levenberg-Marquardt (MINPACK), the paper's solver (eq. 19-20)."""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from ..metrics import identifiability
from .base import CalibrationResult, Estimator
from .ti_model import GAUGES, N_UNKNOWNS, NumpyResidual, start_point, to_physical

JAC_CHOICES = ("analytic", "2-point", "3-point")


class TIScipy(Estimator):
    """Tensor-invariant calibration: min sum_i (I1_i - c)^2 over T13, E13, T24, E24, c.

    jac: 'analytic' (CasADi's exact Jacobian of the shared residual) or '2-point'/'3-point'
    finite differences; init: start point, 'vmf' or 'identity'; gauge: which directions TI
    cannot identify are held at the start point, 'bxy-split' or 'exact' (see ti_model); xtol, ftol, gtol: MINPACK's
    relative tolerances; max_nfev: residual evaluations before giving up (status not_converged).
    """

    name = "ti-scipy"
    n_unknowns = N_UNKNOWNS

    def __init__(self, jac: str = "analytic", init: str = "vmf", gauge: str = "bxy-split",
                 xtol: float = 1e-12, ftol: float = 1e-12, gtol: float = 1e-12, max_nfev: int = 1000):
        if jac not in JAC_CHOICES:
            raise ValueError(f"jac must be one of {', '.join(JAC_CHOICES)}, got {jac!r}")
        if init not in ("vmf", "identity"):
            raise ValueError(f"init must be 'vmf' or 'identity', got {init!r}")
        if gauge not in GAUGES:
            raise ValueError(f"gauge must be one of {', '.join(GAUGES)}, got {gauge!r}")
        self.jac = jac
        self.init = init
        self.gauge = gauge
        self.xtol = xtol
        self.ftol = ftol
        self.gtol = gtol
        self.max_nfev = max_nfev

    def _fit(self, data, d13, d24):
        t0 = time.perf_counter()
        z0 = start_point(data, self.init, d13, d24)
        model = NumpyResidual(data, d13, d24, z0, self.gauge)
        build_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = least_squares(
            model.residual, np.zeros(model.B.shape[1]), jac=model.jacobian if self.jac == "analytic" else self.jac,
            method="lm", x_scale="jac", xtol=self.xtol, ftol=self.ftol, gtol=self.gtol,
            max_nfev=self.max_nfev,
        )
        fit_s = time.perf_counter() - t1
        z = model.z(res.x)
        cal, c = to_physical(z)
        finite = bool(np.all(np.isfinite(z)))
        status = "converged" if res.status > 0 and finite else ("not_converged" if res.status == 0 else "failed")
        return CalibrationResult(
            estimator=self.name, params=cal, c=c, success=status == "converged", status=status,
            # MINPACK evaluates the Jacobian once per outer iteration; with finite differences
            # scipy does not report that count, and nfev includes the difference evaluations.
            message=res.message, iterations=int(res.njev) if res.njev is not None else -1,
            nfev=model.nfev, fit_s=fit_s,
            build_s=build_s, x=z,
            extra={"cost": float(res.cost), "njev": model.njev, **identifiability(model.jacobian(res.x))},
        )
