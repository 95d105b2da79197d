"""sphere-fit: the classic single-sensor calibration, |B_cal| constant while the sensor turns.

In a uniform field the readings of a turning sensor lie on an ellipsoid; fitting it gives
hard iron and offset (o, nT) and soft iron, scale and non-orthogonality (M, upper triangular),
up to a rotation the magnitude cannot see. Start: the algebraic ellipsoid fit; refinement:
Levenberg-Marquardt on the geometric residual |M (B_m - o)| - F with a CasADi Jacobian.
F (nT) fixes the scale: option field_nT, else the mean of the data's scalar reference; with
neither, the scale is not observable and the result is put in the unit-gain gauge det(M) = 1
(F then is the field magnitude in units of the sensor's mean gain). Option model: 'full' (9 unknowns), 'diagonal' (6: per-axis scales and o)
or 'scale-offset' (4), for data that turn the sensor through too little of the sphere; the
reduced models start from M = F / mean|B_m| I, o = 0 instead of the ellipsoid fit.
"""

from __future__ import annotations

import time

import numpy as np

from .base import SensorCalibration, SensorEstimator
from .sensor_model import (MAGNITUDE_MODELS, O_SCALE, UPPER, LeastSquares, ellipsoid_start, magnitude_basis,
                           magnitude_function, reference_magnitude, solve, unit_gain, upper_from_vector)


class SphereFit(SensorEstimator):
    """Ellipsoid (sphere-constraint) fit of one sensor; field_nT: the magnitude F (nT) or None;
    model: 'full' | 'diagonal' | 'scale-offset'; max_nfev: LM evaluation limit (None: SciPy's default, 100 x unknowns)."""

    name = "sphere-fit"
    model_summary = 'per sensor: ‖B_cal‖ constant (ellipsoid)'
    algorithm = 'Levenberg-Marquardt (MINPACK lmder)'
    library = 'SciPy least_squares; Jacobian from CasADi'
    uses = ('uniform field (assumed)', '‖B0‖ (field_nT or scalar reference; else unit gain)')
    n_unknowns = 9
    uses_scalar_reference = False

    def __init__(self, field_nT: float | None = None, model: str = "full", max_nfev: int | None = None):
        if field_nT is not None and not field_nT > 0:
            raise ValueError(f"field_nT must be > 0 nT, got {field_nT}")
        if model not in MAGNITUDE_MODELS:
            raise ValueError(f"model must be one of {', '.join(MAGNITUDE_MODELS)}, got {model!r}")
        self.field_nT = field_nT
        self.model = model
        self.max_nfev = None if max_nfev is None else int(max_nfev)

    def _reference(self, data) -> tuple[np.ndarray, bool]:
        """Per-sample reference magnitude (nT), and whether its scale is free (see unit_gain)."""
        F, free = reference_magnitude(data, self.field_nT)
        return np.full(data.n_samples, F), free

    def _fit_sensor(self, B_m, data, k):
        F, free = self._reference(data)
        if self.model == "full":
            M0, o0 = ellipsoid_start(B_m, float(np.mean(F)))
        else:
            M0, o0 = np.eye(3) * float(np.mean(F)) / float(np.mean(np.linalg.norm(B_m, axis=1))), np.zeros(3)
        t0 = time.perf_counter()
        problem = LeastSquares(magnitude_function(), np.vstack([B_m.T, F]))
        build_s = time.perf_counter() - t0
        x0 = np.concatenate([[M0[i, j] for i, j in UPPER], o0 / O_SCALE])
        x, info = solve(problem, x0, max_nfev=self.max_nfev, basis=magnitude_basis(self.model))
        M = upper_from_vector(x[:6])
        if np.linalg.det(M) < 0:  # M and -M fit |.| equally; keep the proper one
            M = -M
        F_nT = float(np.mean(F))
        if free and np.linalg.det(M) > 0:
            s = unit_gain(M)
            M, F_nT = M / s, F_nT / s
        info.update(build_s=build_s, field_nT=F_nT)
        return SensorCalibration(M, x[6:9] * O_SCALE), info
