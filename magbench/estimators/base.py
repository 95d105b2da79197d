"""The estimator contract: one base class, one result type shared by every estimator.

An estimator is a class with its options as explicit keyword arguments (with defaults) and a
`fit(data: ArrayData) -> CalibrationResult`. It knows nothing about YAML, files or the runner.
Metadata are class attributes (benchopt style):

- name: the CLI name ('vmf', 'ti-scipy', ...)
- n_unknowns: the number of estimated numbers; fit refuses N <= n_unknowns samples
- assumes_uniform_field: True when the method is only right in a uniform background (VMF);
  the conformance suite then checks it on uniform-field data, otherwise on a gradient field.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..array import pair_baselines
from ..data import ArrayData
from ..errors import MagbenchInputError
from ..tensor import RelativeCalibration, array_tensor

STATUSES = ("converged", "not_converged", "failed")


class EstimatorInputError(MagbenchInputError):
    """The data cannot be used by this estimator (too few samples, wrong array, ...)."""


@dataclass
class CalibrationResult:
    """What every estimator returns (after scipy's OptimizeResult).

    params: the paper's T13, E13 (nT), T24, E24 (nT); c: the TI constant I1 (nT^2/m^2), or None;
    success: True when status == 'converged'; status: one of STATUSES; message: the solver's
    words; iterations / nfev: solver iterations and residual evaluations; fit_s: solve wall
    time (s); build_s: one-off construction time in this call (s; 0 when a cached solver was
    reused); x: the solver's own parameter vector; extra: method-specific numbers.
    """

    estimator: str
    params: RelativeCalibration
    success: bool
    status: str
    message: str
    iterations: int = 0
    nfev: int = 0
    fit_s: float = 0.0
    build_s: float = 0.0
    c: float | None = None
    x: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    def tensor(self, data: ArrayData, bxy: str = "mean") -> np.ndarray:
        """Apply the calibration: corrected gradient tensors G (N, 3, 3) nT/m, body frame."""
        return array_tensor(data.measurements, data.positions, self.params, bxy)


class Estimator:
    """Base class. Subclasses set the class attributes and implement `_fit`."""

    name: ClassVar[str] = ""
    n_unknowns: ClassVar[int] = 24
    assumes_uniform_field: ClassVar[bool] = False

    def get_params(self) -> dict:
        """The options, read back from the __init__ signature (as in scikit-learn)."""
        sig = inspect.signature(type(self).__init__)
        return {k: getattr(self, k) for k in sig.parameters if k != "self"}

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({opts})"

    def check_data(self, data: ArrayData) -> tuple[float, float]:
        """Refuse data this estimator cannot use; returns the pair baselines (d13, d24) in m."""
        try:
            d13, d24 = pair_baselines(data.positions)
        except ValueError as exc:
            raise EstimatorInputError(f"{self.name}: {exc}") from None
        if data.n_samples <= self.n_unknowns:
            raise EstimatorInputError(
                f"{self.name}: needs more samples than its {self.n_unknowns} unknowns, got {data.n_samples}")
        if not np.all(np.isfinite(data.measurements)):
            raise EstimatorInputError(f"{self.name}: measurements contain NaN or Inf")
        return d13, d24

    def fit(self, data: ArrayData) -> CalibrationResult:
        d13, d24 = self.check_data(data)
        return self._fit(data, d13, d24)

    def _fit(self, data: ArrayData, d13: float, d24: float) -> CalibrationResult:
        raise NotImplementedError
