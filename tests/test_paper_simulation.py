"""The paper's section-3 simulation: the numbers of its Table 3 that depend on no estimator."""

import numpy as np
import pytest

from magbench.models.tensor import array_tensor, c_t, ct_stats
from magbench.sim.simulate import simulate


def theory_ct(data):
    return c_t(array_tensor(data.truth.B_true, data.positions))


def test_theoretical_ct_matches_paper_table3(dipole):
    # Paper Table 3, theory column: mean 221.025, RMS 0.719 nT/m (first-order differences, d = 0.5 m).
    mean, rms = ct_stats(theory_ct(simulate(dipole, dipole.seed)))
    assert mean == pytest.approx(221.025, abs=0.005)
    assert rms == pytest.approx(0.719, abs=0.01)


def test_theoretical_ct_is_zero_in_a_uniform_field(geomagnetic):
    ct = theory_ct(simulate(geomagnetic, geomagnetic.seed))
    assert np.max(ct) < 1e-9  # nT/m: only round-off of 55 000 nT differences


def test_true_point_gradient_is_rotation_invariant(dipole):
    # C_T of the true point tensor does not change as the array turns (eq. 16-18); the
    # theoretical curve varies only because first-order differences truncate the gradient.
    data = simulate(dipole, dipole.seed)
    ct = c_t(data.truth.G_true)
    assert np.ptp(ct) < 1e-9 * ct.mean()
    assert ct.mean() == pytest.approx(220.66, abs=0.01)  # below 221.025: truncation adds +0.37 nT/m


@pytest.mark.parametrize("seed", range(1, 6))
def test_raw_ct_is_in_the_thousands_and_varies(dipole, seed):
    # Paper: raw C_T ranged 3 159 - 10 305 nT/m for its draw; ours differ per draw.
    data = simulate(dipole, seed)
    ct = c_t(array_tensor(data.measurements, data.positions))
    mean, rms = ct_stats(ct)
    assert 1000 < mean < 30000
    assert rms > 100  # varies with attitude, >> the theory's 0.72 nT/m


def test_same_seed_same_data_different_seed_different_errors(dipole):
    a, b, c = simulate(dipole, 7), simulate(dipole, 7), simulate(dipole, 8)
    assert np.array_equal(a.measurements, b.measurements)
    assert not np.allclose(a.truth.A, c.truth.A)
    assert not np.allclose(a.measurements, c.measurements)


def test_switching_one_error_term_off_leaves_the_others(dipole):
    scn = dipole.model_copy(update={"sensor_errors": dipole.sensor_errors.model_copy(update={"hard_iron": None})})
    full, less = simulate(dipole, 3).truth.sensor_errors, simulate(scn, 3).truth.sensor_errors
    assert np.all(np.array(less["hard_iron"]) == 0)
    assert np.array_equal(full["misalignment"], less["misalignment"])
    assert np.array_equal(full["offset"], less["offset"])


def test_truth_relative_parameters_make_uniform_field_readings_consistent(geomagnetic):
    # T13 = A1 A3^-1, E13 = o1 - T13 o3: in a uniform field B_m1 = T13 B_m3 + E13 up to noise.
    data = simulate(geomagnetic, 2)
    rel = data.truth.relative()
    m = data.measurements
    resid = m[:, 0] - m[:, 2] @ rel.T13.T - rel.E13
    assert np.sqrt(np.mean(resid**2)) < 3 * 0.1 * np.sqrt(2)  # noise of two sensors, 0.1 nT RMS
