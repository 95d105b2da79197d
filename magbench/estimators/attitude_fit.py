"""attitude-fit: one sensor calibrated with recorded attitudes (motion capture, an IMU).

Model: B_m,k = A R_k^T b_w + o, R_k the sensor-to-world rotation of sample k and b_w the
(constant) world field. With the attitudes, A is identified completely, misalignment to the
attitude frame included; only the scale is shared between A and |b_w|, fixed at |b_w| = F
(option field_nT, else the mean of the data's scalar reference; with neither, the unit-gain
gauge det(A) = 1). Unknowns: A (9),
o (3, nT), the inclination and declination of b_w (2). Start: linear least squares for the
product A b_w^T and o, split by its rank-one factorisation; refinement: Levenberg-Marquardt
on the measurement residuals (nT) with a CasADi Jacobian.
"""

from __future__ import annotations

import time

import numpy as np

from .base import SensorCalibration, SensorEstimator
from .sensor_model import (O_SCALE, LeastSquares, angles_of, attitude_function, attitude_start, reference_magnitude,
                           solve, unit_gain, world_field)


class AttitudeFit(SensorEstimator):
    """Attitude-aided fit of one sensor; field_nT: |b_w| (nT) or None; max_nfev: LM evaluation limit (None: SciPy's default, 100 x unknowns)."""

    name = "attitude-fit"
    model_summary = 'per sensor: B_m = A R^T b_w + o'
    algorithm = 'Levenberg-Marquardt (MINPACK lmder)'
    library = 'SciPy least_squares; Jacobian from CasADi'
    uses = ('attitudes', 'uniform field (assumed)', '‖B0‖ (field_nT or scalar reference; else unit gain)')
    n_unknowns = 14
    determines_rotation = True
    needs_attitudes = True

    def __init__(self, field_nT: float | None = None, max_nfev: int | None = None):
        if field_nT is not None and not field_nT > 0:
            raise ValueError(f"field_nT must be > 0 nT, got {field_nT}")
        self.field_nT = field_nT
        self.max_nfev = None if max_nfev is None else int(max_nfev)

    def _fit_sensor(self, B_m, data, k):
        F, free = reference_magnitude(data, self.field_nT)
        R = data.attitudes.as_matrix()
        A0, o0, b0 = attitude_start(B_m, R, F)
        t0 = time.perf_counter()
        D = np.vstack([B_m.T, R.reshape(len(R), 9).T, np.full(len(R), F)])
        problem = LeastSquares(attitude_function(), D)
        build_s = time.perf_counter() - t0
        x, info = solve(problem, np.concatenate([A0.ravel(), o0 / O_SCALE, angles_of(b0)]), max_nfev=self.max_nfev)
        A = x[:9].reshape(3, 3)
        b_w = world_field(F, x[12], x[13])
        if free and np.linalg.det(A) > 0:
            s = unit_gain(A)
            A, b_w, F = A / s, b_w * s, F * s
        info.update(build_s=build_s, field_nT=F, b_world_nT=b_w.tolist())
        return SensorCalibration(np.linalg.inv(A), x[9:12] * O_SCALE), info
