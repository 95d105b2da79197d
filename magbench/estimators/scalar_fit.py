"""scalar-fit: a vector fluxgate calibrated against a scalar magnetometer (as for MagNav).

The same magnitude model as sphere-fit, but the reference is the scalar reading of each
sample, so the scale is observed and the field need not be constant: |M (B_m - o)| = F_k.
M (upper triangular) and o (nT) are found up to the rotation a magnitude cannot see.
"""

from __future__ import annotations

import numpy as np

from .options import MAX_NFEV
from .sphere_fit import MODEL, SphereFit


class ScalarFit(SphereFit):
    """Scalar-reference fit of one sensor (the magnitude model of sphere-fit, the scale observed)."""

    name = "scalar-fit"
    model_summary = 'per sensor: ‖B_cal‖ = scalar reference'
    algorithm = 'Levenberg-Marquardt (MINPACK lmder)'
    library = 'SciPy least_squares; Jacobian from CasADi'
    uses = ("scalar reference",)
    needs_scalar = True
    options = (MODEL, MAX_NFEV)

    def __init__(self, model: str = "full", max_nfev: int | None = None):
        super().__init__(field_nT=None, model=model, max_nfev=max_nfev)

    def _reference(self, data) -> tuple[np.ndarray, bool]:
        return np.asarray(data.scalar, dtype=float), False
