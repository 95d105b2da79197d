"""A plug-in estimator: usable without editing magbench.

    magbench run scenarios/geomagnetic.yaml --estimators "vmf,examples.my_estimator:RobustVMF"

(run from the repository root, or put this module anywhere on PYTHONPATH). It follows the
contract of magbench.estimators.base: options as explicit keyword arguments with defaults,
each declared once (magbench.estimators.options.Option), metadata as class attributes,
fit(data) -> CalibrationResult. This one is VMF (eq. 15) with a robust loss, so that a few
spikes in the readings do not pull the fit.
"""

import time

import numpy as np
from scipy.optimize import least_squares

from magbench.estimators.base import CalibrationResult, Estimator
from magbench.estimators.options import Option
from magbench.estimators.vmf import pair_least_squares
from magbench.models.tensor import RelativeCalibration

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")  # scipy.optimize.least_squares


class RobustVMF(Estimator):
    """B_m1 ~ T13 B_m3 + E13 (and 2-4) with a robust loss, started from plain VMF."""

    name = "robust-vmf"
    kind = "array"
    n_unknowns = 12  # per pair; the two pairs are independent problems
    assumes_uniform_field = True
    model_summary = "uniform field: sensor 3 (4) reads what sensor 1 (2) reads (eq. 15)"
    algorithm = "robust nonlinear least squares (trust region reflective)"
    library = "SciPy least_squares"
    uses = ("uniform field (assumed)",)
    # One declaration per option, in the order of __init__: the base class checks the values
    # when the estimator is made and writes the docstring's Parameters section from them.
    options = (Option("loss", str, "soft_l1", "scipy's least_squares loss ('linear': plain VMF)", allowed=LOSSES),
               Option("f_scale_nT", float, 1.0, "residual size beyond which the loss stops growing quadratically",
                      unit="nT", gt=0))

    def __init__(self, loss: str = "soft_l1", f_scale_nT: float = 1.0):
        self.loss = loss
        self.f_scale_nT = f_scale_nT

    def _fit(self, data, d13, d24):
        t0 = time.perf_counter()
        m = data.measurements
        fits, nfev, ok = [], 0, True

        def resid(p, ref, other):
            return (ref - other @ p[:9].reshape(3, 3).T - p[9:]).ravel()

        for ref, other in ((m[:, 0], m[:, 2]), (m[:, 1], m[:, 3])):
            T0, E0, _ = pair_least_squares(ref, other)
            res = least_squares(resid, np.concatenate([T0.ravel(), E0]), args=(ref, other), loss=self.loss,
                                f_scale=self.f_scale_nT, x_scale="jac")
            fits.append((res.x[:9].reshape(3, 3), res.x[9:]))
            nfev += res.nfev
            ok = ok and res.status > 0
        (T13, E13), (T24, E24) = fits
        return CalibrationResult(
            estimator=self.name, params=RelativeCalibration(T13, E13, T24, E24), success=ok,
            status="converged" if ok else "not_converged", message=f"robust least squares ({self.loss})",
            iterations=nfev, nfev=nfev, fit_s=time.perf_counter() - t0,
        )
