"""The estimator contract: one base class, one result type shared by every estimator.

An estimator is a class with its options as explicit keyword arguments (with defaults) and a
`fit(data: ArrayData) -> CalibrationResult`. It knows nothing about YAML, files or the runner.
Metadata are class attributes (benchopt style):

- name: the CLI name ('vmf', 'ti-scipy', ...)
- n_unknowns: the number of estimated numbers; fit refuses N <= n_unknowns samples
- assumes_uniform_field: True when the method is only right in a uniform background (VMF);
  the conformance suite then checks it on uniform-field data, otherwise on a gradient field.
- kind: 'array' (calibrates the 4-sensor cross: T13, E13, T24, E24) or 'sensor' (calibrates
  each sensor on its own, B_cal = M (B_m - o); any number of sensors, e.g. a one-sensor
  recording). Sensor estimators subclass SensorEstimator.
- determines_rotation (sensor estimators): False when the data fix M only up to a rotation
  (a magnitude constraint); the metrics then compare fields after the best rotation.
- model_summary, algorithm, library: what is fitted, by which algorithm, and which library does
  the solving (the README's estimator table and every tables.md print them);
- uses: what the estimator takes beyond the readings and the array geometry (attitudes as a
  start, |B0|, a scalar reference, a uniform-field assumption); () for readings only. A
  comparison of estimators is fair only beside this column.
- options: the declaration of the __init__ keyword options, a tuple of options.Option in their
  order (() for none; None, the default: not declared, for a plug-in that checks its own).

Options are explicit keyword arguments of `__init__` (get_params reads them back from the
signature, as in scikit-learn); `__init__` only stores them. The base class wraps every
subclass's `__init__` (in __init_subclass__): each declared option's value is checked
(Option.check: type, allowed values, bounds; one-line ValueError) and passed on as checked,
then `_check_option_combination` checks rules that join options. It also appends the numpydoc
Parameters section rendered from the declaration to the class docstring.
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import MagbenchInputError
from ..io.data import ArrayData
from ..models.tensor import RelativeCalibration, array_tensor
from ..models.geometry import pair_baselines
from .options import Option, with_parameters

STATUSES = ("converged", "not_converged", "failed")


@dataclass(frozen=True)
class SensorCalibration:
    """One sensor's calibration: B_cal = M (B_m - o), M (3, 3) dimensionless, o (3,) nT.

    M = A^-1 of the measurement model B_m = A B + o (eq. 10 composed): scale, non-orthogonality,
    soft iron and misalignment in A, offset and hard iron in o.
    """

    M: np.ndarray
    o: np.ndarray

    def apply(self, B_m: np.ndarray) -> np.ndarray:
        """Calibrated field (..., 3) nT from readings (..., 3) nT."""
        return (np.asarray(B_m) - self.o) @ self.M.T

    def as_dict(self) -> dict:
        return {"M": self.M.tolist(), "o_nT": self.o.tolist()}


class EstimatorInputError(MagbenchInputError):
    """The data cannot be used by this estimator (too few samples, wrong array, ...)."""


@dataclass
class CalibrationResult:
    """What every estimator returns (after scipy's OptimizeResult).

    params: the paper's T13, E13 (nT), T24, E24 (nT), or None for a sensor estimator;
    sensors: per-sensor calibrations (SensorCalibration), or None; c: the TI constant I1
    (nT^2/m^2), or None;
    success: True when status == 'converged'; status: one of STATUSES; message: the solver's
    words; iterations / nfev: solver iterations and residual evaluations; fit_s: solve wall
    time (s); build_s: one-off construction time in this call (s; 0 when a cached solver was
    reused); x: the solver's own parameter vector; extra: method-specific numbers.
    """

    estimator: str
    params: RelativeCalibration | None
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
    sensors: tuple[SensorCalibration, ...] | None = None
    # The estimator's own model of the tensor on the data it was fitted to, (N, 3, 3) nT/m, when
    # it has one (ml-joint: R_i^T G R_i at the centre). tensor(data) is the estimate from the
    # readings alone, for any data; metrics score both.
    fitted_tensor: np.ndarray | None = None

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if self.params is None and self.sensors is None:
            raise ValueError("a result needs params (array) or sensors (per-sensor calibrations)")

    def tensor(self, data: ArrayData, bxy: str = "mean") -> np.ndarray:
        """Apply the calibration: corrected gradient tensors G (N, 3, 3) nT/m, body frame."""
        if self.params is None:
            raise ValueError(f"{self.estimator}: a per-sensor calibration gives no T13/E13/T24/E24 tensor")
        if self.sensors is not None and len(self.sensors) == data.n_sensors == 4:
            # A full-model estimate calibrates every sensor, the references too: the tensor from
            # the four calibrated fields, without the references' own errors.
            return array_tensor(self.calibrated(data), data.positions, None, bxy)
        return array_tensor(data.measurements, data.positions, self.params, bxy)

    def calibrated(self, data: ArrayData) -> np.ndarray:
        """Apply the per-sensor calibrations: B_cal (N, K, 3) nT, each sensor's calibrated axes."""
        if self.sensors is None or len(self.sensors) != data.n_sensors:
            raise ValueError(f"{self.estimator}: has no per-sensor calibration for {data.n_sensors} sensor(s)")
        return np.stack([s.apply(data.measurements[:, k]) for k, s in enumerate(self.sensors)], axis=1)

    def finite(self) -> bool:
        """True when every estimated number is finite."""
        parts = [] if self.params is None else [self.params.as_vector()]
        parts += [np.concatenate([s.M.ravel(), s.o]) for s in self.sensors or ()]
        return bool(all(np.all(np.isfinite(p)) for p in parts))


class Estimator:
    """Base class. Subclasses set the class attributes and implement `_fit`."""

    name: ClassVar[str] = ""
    n_unknowns: ClassVar[int] = 24
    assumes_uniform_field: ClassVar[bool] = False
    kind: ClassVar[str] = "array"
    model_summary: ClassVar[str] = "not declared"
    algorithm: ClassVar[str] = "not declared"
    library: ClassVar[str] = "not declared"
    uses: ClassVar[tuple[str, ...] | None] = None  # None: not declared (a plug-in that says nothing)
    options: ClassVar[tuple[Option, ...] | None] = None  # None: not declared (its options unchecked)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            cls.__init__ = _checked_init(cls.__dict__["__init__"])
        if cls.options is not None and ("options" in cls.__dict__ or cls.__dict__.get("__doc__")):
            cls.__doc__ = with_parameters(cls.__dict__.get("__doc__"), cls.options)

    @classmethod
    def declared_options(cls) -> dict[str, Option] | None:
        """name -> Option of the declared options, or None when the class declares none."""
        return None if cls.options is None else {o.name: o for o in cls.options}

    def _check_option_combination(self) -> None:
        """Rules that join options (e.g. one option only applies with a value of another):
        raise ValueError in one line. Runs after __init__, on the stored options."""

    @classmethod
    def uses_given(cls, options: dict) -> tuple[str, ...] | None:
        """What the estimator uses with these options; `uses` unless an option changes it."""
        return cls.uses

    @classmethod
    def uses_text(cls, options: dict | None = None) -> str:
        """'readings only', the declared items joined, or 'not declared' (for these options)."""
        uses = cls.uses if options is None else cls.uses_given(options)
        if uses is None:
            return "not declared"
        return ", ".join(uses) if uses else "readings only"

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


def _checked_init(init):
    """init, with the declared options of type(self) checked (and passed on as checked) before it
    runs, and _check_option_combination after it when it is the outermost __init__ (a subclass's
    __init__ that calls its parent's: once, on the finished instance)."""
    sig = inspect.signature(init)

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        declared = type(self).declared_options()
        if declared:
            bound = sig.bind(self, *args, **kwargs)
            for name, value in bound.arguments.items():
                if name in declared:
                    bound.arguments[name] = declared[name].check(value)
            args, kwargs = bound.args[1:], bound.kwargs
        init(self, *args, **kwargs)
        if type(self).__init__ is __init__:
            self._check_option_combination()

    return __init__


# A sensor plus its platform distorts the field by scale errors of %, non-orthogonality of
# tenths of a degree and soft iron of at most tens of %: the calibration M stretches no axis
# 3x more than another. Beyond that, a magnitude fit has found its degenerate solution (an
# ellipsoid of huge radius whose cap is nearly flat: |o| >> |B|, M nearly singular), which
# shrinks the noise and scores below the noise floor. Such a result is marked failed.
MAX_AXIS_RATIO = 3.0


class SensorEstimator(Estimator):
    """Base class of the per-sensor estimators: each sensor of the data calibrated on its own.

    n_unknowns counts one sensor's unknowns; fit refuses N <= n_unknowns samples. Subclasses
    implement `_fit_sensor(B_m (N, 3) nT, data, k) -> (SensorCalibration, info dict)` where
    info holds iterations, nfev, status, message and method-specific extras; `_fit` puts the
    sensors together.
    """

    kind: ClassVar[str] = "sensor"
    determines_rotation: ClassVar[bool] = False
    needs_attitudes: ClassVar[bool] = False
    needs_scalar: ClassVar[bool] = False

    def check_data(self, data: ArrayData):
        if data.n_samples <= self.n_unknowns:
            raise EstimatorInputError(
                f"{self.name}: needs more samples than its {self.n_unknowns} unknowns, got {data.n_samples}")
        if not np.all(np.isfinite(data.measurements)):
            raise EstimatorInputError(f"{self.name}: measurements contain NaN or Inf")
        if self.needs_attitudes and data.attitudes is None:
            raise EstimatorInputError(f"{self.name}: needs recorded attitudes (the data has none)")
        if self.needs_scalar and data.scalar is None:
            raise EstimatorInputError(f"{self.name}: needs a scalar magnetometer reference (the data has none)")
        if data.scalar is not None and not np.all(np.isfinite(data.scalar)):
            raise EstimatorInputError(f"{self.name}: the scalar reference contains NaN or Inf")
        return None, None

    def fit(self, data: ArrayData) -> CalibrationResult:
        import time

        self.check_data(data)
        t0 = time.perf_counter()
        cals, infos = [], []
        for k in range(data.n_sensors):
            cal, info = self._fit_sensor(data.measurements[:, k], data, k)
            cals.append(cal)
            infos.append(info)
        fit_s = time.perf_counter() - t0
        for cal, info in zip(cals, infos):
            sv = np.linalg.svd(cal.M, compute_uv=False)
            if not sv[-1] > 0 or sv[0] / sv[-1] > MAX_AXIS_RATIO:
                info["status"] = "failed"
                info["message"] = (f"degenerate calibration: singular values of M {np.array2string(sv, precision=3)} "
                                   f"(axis ratio > {MAX_AXIS_RATIO:g}), |o| = {np.linalg.norm(cal.o):.3g} nT; the "
                                   "readings do not pin down an ellipsoid (too little of the sphere covered, or a "
                                   "field that is not uniform)")
        worst = max(infos, key=lambda i: STATUSES.index(i["status"]))
        extra = {key: [i[key] for i in infos] for key in infos[0] if key not in ("status", "message",
                                                                                 "iterations", "nfev", "build_s")}
        for key in ("jac_rank", "jac_cond", "n_free"):  # identifiability: the worst sensor
            if key in extra:
                extra[key] = (min if key == "jac_rank" else max)(extra[key])
        return CalibrationResult(self.name, None, worst["status"] == "converged", worst["status"], worst["message"],
                                 iterations=int(sum(i["iterations"] for i in infos)),
                                 nfev=int(sum(i["nfev"] for i in infos)),
                                 fit_s=fit_s - sum(i.get("build_s", 0.0) for i in infos),
                                 build_s=float(sum(i.get("build_s", 0.0) for i in infos)),
                                 sensors=tuple(cals), extra=extra)

    def _fit_sensor(self, B_m: np.ndarray, data: ArrayData, k: int):
        raise NotImplementedError
