"""VMF: the uniform-field relative calibration of eq. (15) (Pang et al. 2014).

In a uniform field every sensor sees the same B, so B_m1 = T13 B_m3 + E13 and
B_m2 = T24 B_m4 + E24 exactly; both are linear least squares in the 12 + 12 unknowns. In a
non-uniform field the gradient leaks into T and E and the method fails (the paper's point).
"""

from __future__ import annotations

import time

import numpy as np

from ..models.identifiability import identifiability
from ..models.tensor import RelativeCalibration
from .base import CalibrationResult, Estimator


def pair_least_squares(ref: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Least squares for ref ~ T other + E; ref, other: (N, 3) nT. Returns T, E (nT), rank."""
    X = np.hstack([other, np.ones((other.shape[0], 1))])
    sol, _, rank, _ = np.linalg.lstsq(X, ref, rcond=None)
    return sol[:3].T, sol[3], int(rank)


class VMF(Estimator):
    """Vector-matching fit of each non-reference sensor to its reference (uniform field)."""

    name = "vmf"
    model_summary = 'uniform field: sensor 3 (4) reads what sensor 1 (2) reads (eq. 15)'
    algorithm = 'linear least squares'
    library = 'numpy (LAPACK gelsd)'
    uses = ("uniform field (assumed)",)
    n_unknowns = 12  # per pair; the two pairs are independent problems
    assumes_uniform_field = True
    options = ()

    def __init__(self):
        pass

    def _fit(self, data, d13, d24):
        m = data.measurements
        t0 = time.perf_counter()
        T13, E13, r13 = pair_least_squares(m[:, 0], m[:, 2])
        T24, E24, r24 = pair_least_squares(m[:, 1], m[:, 3])
        fit_s = time.perf_counter() - t0
        # Each pair is a separate 4-column design [B_m3, 1]; report the worse of the two.
        ident = min((identifiability(np.hstack([m[:, k], np.ones((data.n_samples, 1))])) for k in (2, 3)),
                    key=lambda d: (d["jac_rank"], -d["jac_cond"]))
        ok = r13 == 4 and r24 == 4
        return CalibrationResult(
            estimator=self.name,
            params=RelativeCalibration(T13, E13, T24, E24),
            success=ok,
            status="converged" if ok else "failed",
            message="linear least squares" if ok else
            f"rank-deficient design (rank {r13}, {r24} of 4): the motion does not excite all axes",
            iterations=1,
            nfev=1,
            fit_s=fit_s,
            extra=ident,
        )
