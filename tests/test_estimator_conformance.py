"""One conformance suite for every registered estimator (like scikit-learn's check_estimator).

Well-excited, noise-free data on which the method's own assumptions hold exactly:
- assumes_uniform_field (VMF): a uniform field; the truth is then the exact solution.
- otherwise (TI): a first-order field B = B0 + G r (first-order differences are exact) with
  error-free reference sensors Mag1/Mag2 (TI cannot see their errors). The truth is then an
  exact zero-residual solution, up to the directions TI cannot see, which are held at the VMF
  start; so the check is on the calibrated tensor and on what is identifiable.
Random attitudes (400 samples) excite every axis.

Per-sensor estimators (kind 'sensor') get their own half of the suite: one simulated sensor
with scale, hard-iron and misalignment errors in a uniform field, noise-free, random attitudes,
an ideal scalar reference; the truth is then an exact solution (up to the rotation the
magnitude fits cannot see).
"""

import inspect

import numpy as np
import pytest

from magbench import scenario
from magbench.estimators import REGISTRY, CalibrationResult, EstimatorInputError, make_estimator
from magbench.estimators.base import STATUSES
from magbench.fields import Field
from magbench.metrics import evaluate
from magbench.scenario import SourceSpec
from magbench.simulate import simulate

PLUGIN = "examples.my_estimator:RobustVMF"
ALL = [*REGISTRY, PLUGIN]
SENSOR = [n for n in REGISTRY if type(make_estimator(n)).kind == "sensor"]
ARRAY = [n for n in ALL if n not in SENSOR]


def dipole_gradient_nT_per_m():
    src = SourceSpec("dipole", position=np.array([4.4, 1.5, 2.2]), moment=np.array([106.0, 128.0, 163.0]))
    G = Field(np.zeros(3), [src]).gradient(np.zeros(3))
    G = (G + G.T) / 2
    return G - np.trace(G) / 3 * np.eye(3)  # the paper's background, ~221 nT/m, exactly first order


def conformance_data(uniform: bool, samples: int = 400, seed: int = 3):
    field = {"geomagnetic": {"total": 55000, "inclination": 60, "declination": 5}}
    errors = {"noise_rms": 0.0}
    if not uniform:
        field["sources"] = [{"kind": "linear", "gradient": dipole_gradient_nT_per_m().tolist()}]
        # Reference sensors Mag1, Mag2 perfect, Mag3, Mag4 with the paper's Table 2 errors.
        for term, shape in (("scale", (3,)), ("nonorthogonality", (3,)), ("offset", (3,)),
                            ("soft_iron", (3, 3)), ("hard_iron", (3,)), ("misalignment", (3,))):
            rng = np.random.default_rng(seed + len(term))
            lim = {"scale": 0.5, "nonorthogonality": 0.1, "offset": 5, "soft_iron": 0.5, "hard_iron": 15,
                   "misalignment": 2}[term]
            vals = rng.uniform(-lim, lim, size=(4, *shape))
            vals[:2] = 0
            errors[term] = {"values": vals.tolist()}
    raw = {"name": "conformance", "field": field, "array": {"kind": "cross", "baseline": 0.5},
           "sensor_errors": errors, "motion": {"protocol": "random", "samples": samples}}
    return simulate(scenario.from_dict(raw), seed)


def estimator_class(name):
    return type(make_estimator(name))


@pytest.fixture(scope="module", params=ARRAY)
def fitted(request):
    est = make_estimator(request.param)
    data = conformance_data(est.assumes_uniform_field)
    return est, data, est.fit(data)


def test_result_fields_present_and_typed(fitted):
    est, data, res = fitted
    assert isinstance(res, CalibrationResult)
    assert res.status in STATUSES and isinstance(res.success, bool) and isinstance(res.message, str)
    assert isinstance(res.iterations, int) and isinstance(res.nfev, int)
    assert res.fit_s >= 0 and res.build_s >= 0
    for key, shape in (("T13", (3, 3)), ("E13", (3,)), ("T24", (3, 3)), ("E24", (3,))):
        assert getattr(res.params, key).shape == shape
    assert res.tensor(data).shape == (data.n_samples, 3, 3)


def test_noise_free_truth_is_recovered(fitted):
    est, data, res = fitted
    assert res.success, res.message
    m = evaluate(res, data)
    truth = data.truth.relative()
    # The reference: the tensor the true T/E give (the best any relative calibration can do).
    from magbench.tensor import array_tensor

    G_truth = array_tensor(data.measurements, data.positions, truth)
    tensor_err = np.sqrt(np.mean(np.sum((res.tensor(data) - G_truth) ** 2, axis=(1, 2))))
    if est.assumes_uniform_field:
        # Exact linear least squares on noise-free data: round-off only (55 000 nT readings).
        assert m["err_T13"] < 1e-10 and m["err_T24"] < 1e-10
        assert m["err_E13"] < 1e-6 and m["err_E24"] < 1e-6  # nT
        assert tensor_err < 1e-6  # nT/m
    else:
        # What is left comes from the B_xy-split directions held at the VMF start (VMF is biased
        # by the gradient). Measured (CasADi 3.8.2, SciPy 1.17): T errors 6.9e-7, E errors 7e-5 nT,
        # tensor 3.3e-5 nT/m, C_T RMS 9e-6 nT/m; the bounds leave 10-30x for other platforms.
        assert m["err_T13"] < 1e-5 and m["err_T24"] < 1e-5
        assert m["err_E13"] < 1e-2 and m["err_E24"] < 1e-2  # nT
        assert tensor_err < 1e-3  # nT/m, against a 221 nT/m signal
        assert m["ct_rms"] < 1e-3  # nT/m: I1 is constant at the truth


def test_same_data_same_result(fitted):
    est, data, res = fitted
    again = make_estimator(est.name if est.name in REGISTRY else PLUGIN).fit(data)
    assert np.array_equal(again.params.as_vector(), res.params.as_vector())


@pytest.mark.parametrize("name", ARRAY)
def test_too_few_samples_is_a_clear_error(name):
    est = make_estimator(name)
    data = conformance_data(est.assumes_uniform_field, samples=est.n_unknowns)
    with pytest.raises(EstimatorInputError, match=rf"needs more samples than its {est.n_unknowns} unknowns"):
        est.fit(data)


@pytest.mark.parametrize("name", ALL)
def test_options_are_explicit_keywords_with_defaults(name):
    cls = estimator_class(name)
    for p in list(inspect.signature(cls.__init__).parameters.values())[1:]:
        assert p.kind == p.POSITIONAL_OR_KEYWORD and p.default is not p.empty, p
    assert cls.name and isinstance(cls.n_unknowns, int)


# ----------------------------------------------------------------------------- per-sensor estimators
def sensor_data(samples: int = 400, seed: int = 3, motion=None):
    raw = {"name": "conformance-sensor", "field": {"geomagnetic": {"total": 55000, "inclination": 60, "declination": 5}},
           "array": {"kind": "custom", "positions": [[0, 0, 0]]},
           "sensor_errors": {"noise_rms": 0.0, "scale": {"uniform": [-0.5, 0.5]}, "hard_iron": {"uniform": [-15, 15]},
                             "soft_iron": {"uniform": [-0.5, 0.5]}, "misalignment": {"uniform": [-2, 2]}},
           "motion": motion or {"protocol": "random", "samples": samples}}
    return simulate(scenario.from_dict(raw), seed)


@pytest.fixture(scope="module", params=SENSOR)
def sensor_fitted(request):
    est = make_estimator(request.param)
    data = sensor_data()
    return est, data, est.fit(data)


def test_sensor_result_fields_present_and_typed(sensor_fitted):
    est, data, res = sensor_fitted
    assert isinstance(res, CalibrationResult) and res.params is None
    assert res.status in STATUSES and isinstance(res.message, str) and isinstance(res.iterations, int)
    assert len(res.sensors) == data.n_sensors
    assert res.sensors[0].M.shape == (3, 3) and res.sensors[0].o.shape == (3,)
    assert res.calibrated(data).shape == data.measurements.shape
    with pytest.raises(ValueError, match="no T13/E13/T24/E24"):
        res.tensor(data)


def test_sensor_noise_free_truth_is_recovered(sensor_fitted):
    from magbench.metrics import field_rmse

    est, data, res = sensor_fitted
    assert res.success, res.message
    B = res.calibrated(data)[:, 0]
    # Exact model, exact data: round-off only. Measured 1.1e-11 to 1.6e-11 nT on 55 000 nT fields.
    assert field_rmse(B, data.truth.B_true[:, 0], align_rotation=not est.determines_rotation) < 1e-6  # nT
    assert np.linalg.norm(res.sensors[0].o - data.truth.o[0]) < 1e-6  # nT
    if est.determines_rotation:  # the full A, misalignment included
        assert np.abs(res.sensors[0].M @ data.truth.A[0] - np.eye(3)).max() < 1e-9


def test_sensor_same_data_same_result(sensor_fitted):
    est, data, res = sensor_fitted
    again = make_estimator(est.name).fit(data)
    assert np.array_equal(again.sensors[0].M, res.sensors[0].M) and np.array_equal(again.sensors[0].o, res.sensors[0].o)


@pytest.mark.parametrize("name", SENSOR)
def test_sensor_too_few_samples_is_a_clear_error(name):
    est = make_estimator(name)
    with pytest.raises(EstimatorInputError, match=rf"needs more samples than its {est.n_unknowns} unknowns"):
        est.fit(sensor_data(samples=est.n_unknowns))


@pytest.mark.parametrize("name", SENSOR)
def test_sensor_missing_inputs_are_clear_errors(name):
    from dataclasses import replace

    est = make_estimator(name)
    data = sensor_data()
    if est.needs_attitudes:
        with pytest.raises(EstimatorInputError, match="needs recorded attitudes"):
            est.fit(replace(data, attitudes=None))
    if est.needs_scalar:
        with pytest.raises(EstimatorInputError, match="needs a scalar magnetometer reference"):
            est.fit(replace(data, scalar=None))
    if not (est.needs_attitudes or est.needs_scalar):
        assert est.fit(replace(data, attitudes=None, scalar=None)).success


@pytest.mark.parametrize("name", SENSOR)
def test_sensor_single_axis_turn_is_flagged(name):
    """A turn about one axis traces a circle, not a sphere: the result must say so, either as a
    degenerate (failed) calibration or as a rank-deficient Jacobian, never as a clean success."""
    data = sensor_data(motion={"protocol": "axis-turns", "axes": ["-z"], "samples_per_turn": 360})
    res = make_estimator(name).fit(data)
    assert res.status == "failed" or res.extra["jac_rank"] < res.extra["n_free"], (res.status, res.extra)
