"""ml-joint started from the readings alone (option start), against the attitude-started fit.

The paper's protocol turns the array without an IMU: ml-joint then takes its attitudes from
the readings (ml_joint.start_from_readings). It must reach the same solution as from the
recorded attitudes: E13 and E24 errors within 10 % of those of the attitude-started fit on every
seed, and no sample's attitude left in another minimum. Measured on seeds 1-20 of dipole.yaml
(docs/design-notes.md, 'ml-joint without attitudes'): the same minimum on all 20, the ratios
1 +- 3e-5.
"""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.analysis.metrics import evaluate
from magbench.bench.testing import SCENARIOS
from magbench.errors import MagbenchInputError
from magbench.estimators import EstimatorInputError, make_estimator
from magbench.estimators.ml_joint import MLJoint
from magbench.io import scenario
from magbench.sim.simulate import simulate

SEEDS = (1, 2, 3, 4, 5, 6)  # of dipole.yaml: ~1 s a seed (two fits)


def _attitude_error_deg(res, data) -> np.ndarray:
    """Per sample, the angle (deg) between the fitted attitude and the true one, both with
    sample 0's attitude as the world frame (the readings start's gauge)."""
    truth = data.truth.attitudes if data.truth.attitudes is not None else data.attitudes
    fitted = Rotation.from_quat(res.extra["attitudes"], scalar_first=True)
    return np.degrees(((fitted[0].inv() * fitted) * (truth[0].inv() * truth).inv()).magnitude())


@pytest.mark.parametrize("name, seed", [("dipole", s) for s in SEEDS] + [("dipole-random", s) for s in (1, 2)])
def test_readings_start_reaches_the_attitude_started_solution(name, seed):
    data = simulate(scenario.load(SCENARIOS / f"{name}.yaml"), seed)
    ref = make_estimator("ml-joint").fit(data)
    res = make_estimator("ml-joint", {"start": "readings"}).fit(data)
    assert ref.extra["start"] == "attitudes" and res.extra["start"] == "readings"
    assert ref.success and res.success, res.message
    e_ref, e = evaluate(ref, data), evaluate(res, data)
    for key in ("err_E13", "err_E24"):
        assert e[key] == pytest.approx(e_ref[key], rel=0.10), (key, e[key], e_ref[key])
        assert e[key] < 0.1  # nT: the full model's accuracy (CRLB ~0.013 nT), not TI's tens of nT
    assert _attitude_error_deg(res, data).max() < 1.0  # no sample left turned away (deg)


def test_auto_without_attitudes_starts_from_the_readings():
    """start='auto' on data without attitudes is start='readings' (which ignores recorded ones)."""
    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    bare = make_estimator("ml-joint").fit(dataclasses.replace(data, attitudes=None))
    assert bare.extra["start"] == "readings" and bare.success
    same = make_estimator("ml-joint", {"start": "readings"}).fit(data)
    np.testing.assert_array_equal(bare.params.as_vector(), same.params.as_vector())


@pytest.mark.parametrize("options", [{"start": "imu"}, {"start": "readings", "attitudes": "fixed"}])
def test_a_bad_start_is_a_one_line_error(options):
    with pytest.raises(ValueError, match="start") as info:
        MLJoint(**options)
    assert "\n" not in str(info.value)
    with pytest.raises(MagbenchInputError, match="ml-joint: start") as info:  # as the CLI reports it
        make_estimator("ml-joint", options)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("options, message", [({"start": "attitudes"}, "start='attitudes' needs recorded attitudes"),
                                              ({"attitudes": "fixed"}, "attitudes='fixed' needs recorded attitudes")])
def test_recorded_attitudes_asked_for_but_absent_is_a_one_line_input_error(options, message):
    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    with pytest.raises(EstimatorInputError, match=message) as info:
        make_estimator("ml-joint", options).fit(dataclasses.replace(data, attitudes=None))
    assert "\n" not in str(info.value)


def test_triad_to_first_recovers_the_turns_and_matches_align_vectors():
    """triad_to_first against two independent answers: rotations R_i that made the body-frame
    vectors (b_i, c_i) = R_i^T (b_0, c_0) come back exactly (round-off, 1e-13), and on noisy
    vectors scipy's align_vectors with b of infinite weight (the same Wahba problem) to 1e-12;
    where c_i is parallel to b_i, R_i still takes b_i onto b_0."""
    from magbench.estimators.ml_joint import triad_to_first

    rng = np.random.default_rng(7)
    turns = Rotation.random(200, random_state=8)
    turns = turns[0].inv() * turns  # sample 0 is the world frame
    b0, c0 = np.array([2e4, -1e4, 4e4]), np.array([300.0, 500.0, -100.0])
    b, c = turns.inv().apply(b0), turns.inv().apply(c0)
    assert np.max(np.abs(triad_to_first(b, c) - turns.as_matrix())) < 1e-13
    c_noisy = c + rng.normal(0.0, 20.0, c.shape)
    R = triad_to_first(b, c_noisy)
    u = b / np.linalg.norm(b, axis=1, keepdims=True)
    v = c_noisy / np.linalg.norm(c_noisy, axis=1, keepdims=True)
    ref = [Rotation.align_vectors(np.stack([u[0], v[0]]), np.stack([u[i], v[i]]), weights=[np.inf, 1.0])[0]
           for i in range(len(b))]
    assert np.max(np.abs(R - Rotation.concatenate(ref).as_matrix())) < 1e-12
    c_noisy[5] = 3.0 * b[5]
    R = triad_to_first(b, c_noisy)
    assert np.max(np.abs(R[5] @ u[5] - u[0])) < 1e-14


def test_pair_invariant_jacobian_matches_central_differences():
    """The readings start's exact Jacobian of the pair invariants against central differences
    along a random direction: their truncation error falls as h^2 (measured 4e-5 relative at
    h = 1e-5, 4e-7 at h = 1e-6; round-off ~1e-10 there), so at h = 1e-6 they agree to 1e-5."""
    from scipy.linalg import null_space

    from magbench.estimators.ml_joint import _PairInvariants
    from magbench.estimators.ti_newton import TINewton
    from magbench.models.tensor import pair_baselines
    from magbench.models.ti_model import SCALES, gauge_rows

    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    m, P = data.measurements, data.positions
    cal = TINewton().fit(data).params
    basis = null_space(gauge_rows(*pair_baselines(P), "bxy-split")[:, :24])
    pair = _PairInvariants(m, P, cal.as_vector(), SCALES[:24], basis)
    rng = np.random.default_rng(1)
    w, v = 1e-3 * rng.standard_normal(basis.shape[1]), rng.standard_normal(basis.shape[1])
    Jv = pair.jacobian(w) @ v
    h = 1e-6
    fd = (pair.residuals(w + h * v) - pair.residuals(w - h * v)) / (2 * h)
    assert np.max(np.abs(fd - Jv)) < 1e-5 * np.max(np.abs(Jv))
