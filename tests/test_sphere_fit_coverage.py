"""sphere-fit under partial coverage (issue 19, item 3): a vehicle yaws through 360 deg but
pitches and rolls little, so its readings cover a band of the sphere. The ellipsoid-specific
start, the not-determined verdict with its reduced model, and the magnitude model's CRLB
(crlb.magnitude_crlb) checked by Monte Carlo. The vehicle motion is built here (not the
simulator's protocol): 6000 samples at 50 Hz, yaw 4 turns, pitch and roll sinusoids, a 50 000 nT
field at 60 deg inclination, soft iron of a few % and hard iron of 300-3000 nT.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.analysis import crlb
from magbench.estimators.base import sensor_solve as solve
from magbench.estimators.sphere_fit import SphereFit, out_of_bounds
from magbench.io.data import ArrayData, Truth
from magbench.models.sensor_model import (
    O_SCALE,
    UPPER,
    LeastSquares,
    distance_function,
    ellipsoid_specific_start,
    ellipsoid_start,
    magnitude_function,
    upper_from_vector,
)

F_NT = 50_000.0  # nT
INCLINATION_DEG = 60.0
NOISE = 0.02 * F_NT  # nT per axis: 2 % of |B|
RATE_HZ = 50.0
PITCH_PERIOD_S, ROLL_PERIOD_S = 15.0, 5.0


def vehicle(seed: int, pitch_deg: float = 45.0, roll_deg: float = 5.0, samples: int = 6000, turns: int = 4,
            noise_nT: float = NOISE):
    """(data, noise-free readings (N, 3) nT): one sensor on a vehicle turning `turns` times
    through 360 deg of yaw while pitching and rolling as sinusoids of the given amplitudes (deg)
    with phases drawn from the seed; A = I + uniform(-3 %, 3 %) per entry, o of 300-3000 nT in
    a random direction; B_m = A B + o + white noise of noise_nT per axis."""
    rng = np.random.default_rng([19, seed])
    t = np.arange(samples) / RATE_HZ
    yaw = 2 * np.pi * turns * t / t[-1]
    pitch = np.radians(pitch_deg) * np.sin(2 * np.pi * t / PITCH_PERIOD_S + rng.uniform(0, 2 * np.pi))
    roll = np.radians(roll_deg) * np.sin(2 * np.pi * t / ROLL_PERIOD_S + rng.uniform(0, 2 * np.pi))
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))  # body -> world (ENU)
    inc = np.radians(INCLINATION_DEG)
    B = att.inv().apply(F_NT * np.array([0.0, np.cos(inc), -np.sin(inc)]))  # body axes, nT
    A = np.eye(3) + rng.uniform(-0.03, 0.03, (3, 3))
    d = rng.standard_normal(3)
    o = d / np.linalg.norm(d) * rng.uniform(300.0, 3000.0)
    clean = B @ A.T + o
    noisy = clean + noise_nT * rng.standard_normal(clean.shape)
    data = ArrayData(noisy[:, None], np.zeros((1, 3)), t, attitudes=att,
                     truth=Truth(A=A[None], o=o[None], B_true=B[:, None]), seed=seed)
    return data, clean


def with_readings(data, B_m):
    from dataclasses import replace

    return replace(data, measurements=B_m[:, None])


def bound(data, noise_nT: float = NOISE):
    return crlb.magnitude_crlb(data.truth.B_true[:, 0], data.truth.A[0], data.truth.o[0], noise_nT)


# ----------------------------------------------------------------------------- the start
@pytest.mark.parametrize("pitch_deg, roll_deg", [(45, 5), (5, 2), (90, 90)])
def test_ellipsoid_specific_start_is_exact_on_noise_free_readings(pitch_deg, roll_deg):
    """Readings exactly on the ellipsoid: the eigenvector is the quadric itself (round-off:
    measured <= 1.6e-6 nT on o, 3.2e-11 on U, both on the +-5 deg band)."""
    data, clean = vehicle(1, pitch_deg, roll_deg)
    M, o = ellipsoid_specific_start(clean, F_NT)
    assert np.allclose(M, np.triu(M)) and np.all(np.diag(M) > 0)
    assert np.linalg.norm(o - data.truth.o[0]) < 1e-4  # nT
    assert np.abs(M - crlb.upper_gauge(np.linalg.inv(data.truth.A[0]))).max() < 1e-8


def test_ellipsoid_specific_start_is_an_ellipsoid_where_the_unconstrained_fit_is_not():
    """A level turn (no pitch, no roll) traces a circle; with 0.5 % noise the unconstrained
    quadric is a hyperboloid (ellipsoid_start falls back to o = 0), the constrained one is an
    ellipsoid. On the noisy bands every start is a proper ellipsoid (positive-diagonal M)."""
    data, _ = vehicle(5, 0.0, 0.0, noise_nT=0.005 * F_NT)
    B = data.measurements[:, 0]
    assert np.array_equal(ellipsoid_start(B, F_NT)[1], np.zeros(3))  # the fallback: no ellipsoid
    M, o = ellipsoid_specific_start(B, F_NT)
    assert np.all(np.diag(M) > 0) and np.linalg.norm(o) > 0
    for seed in range(1, 6):
        for pitch_deg, roll_deg in ((45, 5), (5, 2)):
            M, o = ellipsoid_specific_start(vehicle(seed, pitch_deg, roll_deg)[0].measurements[:, 0], F_NT)
            assert np.all(np.isfinite(o)) and np.all(np.diag(M) > 0) and np.linalg.norm(o) > 0


# ----------------------------------------------------------------------------- the bound
def test_magnitude_crlb_gauge_and_scaling():
    """The magnitude cannot see a rotation of M: the same readings split as (A Q^T, Q B) give
    the same bound and U; the root bounds scale with sigma, and halve with every sample 4x."""
    data, _ = vehicle(2, samples=1500)
    B, A, o = data.truth.B_true[:, 0], data.truth.A[0], data.truth.o[0]
    Q = Rotation.from_rotvec([0.3, -0.5, 1.1]).as_matrix()
    b, b_rot = crlb.magnitude_crlb(B, A, o, 100.0), crlb.magnitude_crlb(B @ Q.T, A @ Q.T, o, 100.0)
    assert b.rank == 9
    assert np.allclose(b_rot.U, b.U, atol=1e-12) and b_rot.o_nT == pytest.approx(b.o_nT, rel=1e-9)
    assert np.allclose(np.linalg.norm(B @ A.T @ b.U.T, axis=1), F_NT)  # |U (B_m - o)| = F at the truth
    assert crlb.magnitude_crlb(B, A, o, 200.0).o_nT == pytest.approx(2 * b.o_nT, rel=1e-9)
    four = crlb.magnitude_crlb(np.tile(B, (4, 1)), A, o, 100.0)
    assert four.o_nT == pytest.approx(b.o_nT / 2, rel=1e-9) and four.M == pytest.approx(b.M / 2, rel=1e-9)


def test_magnitude_crlb_against_monte_carlo_of_sphere_fit():
    """One truth and motion (vehicle, 1000 samples), 200 noise draws of 0.5 % of |B| per axis:
    sphere-fit (F known) is efficient, mean |o - o_true|^2 / bound^2 and the same for
    ||upper_gauge(M) - U||_F^2 are 1 within 3 standard errors of the mean over the draws.
    Measured: 0.97 +- 0.09 (o, bound 561 nT), 0.97 +- 0.09 (M, bound 0.013)."""
    data, clean = vehicle(4, samples=1000, noise_nT=0.005 * F_NT)
    sigma = 0.005 * F_NT
    b = bound(data, sigma)
    rng = np.random.default_rng(2004)
    err_o, err_M = [], []
    for _ in range(200):
        res = SphereFit(field_nT=F_NT).fit(with_readings(data, clean + sigma * rng.standard_normal(clean.shape)))
        assert res.status == "converged", res.message
        err_o.append(np.sum((res.sensors[0].o - data.truth.o[0]) ** 2) / b.o_nT**2)
        err_M.append(np.sum((crlb.upper_gauge(res.sensors[0].M) - b.U) ** 2) / b.M**2)
    for name, r in (("o", np.array(err_o)), ("M", np.array(err_M))):
        se = r.std(ddof=1) / np.sqrt(len(r))
        assert abs(r.mean() - 1) < 3 * se, f"{name}: MSE / CRLB^2 = {r.mean():.3f} +- {se:.3f}"


# ----------------------------------------------------------------------------- the acceptance
def test_vehicle_sphere_fit_converges_on_every_seed_within_1_5_of_the_crlb():
    """Yaw 4 x 360 deg, pitch +-45 deg, roll +-5 deg, 6000 samples, noise 2 % of |B| per axis,
    seeds 1-20: every fit converges, and the RMS over seeds of |o - o_true| / bound is within
    1.5 (the per-seed ratio of one efficient estimate is ~|N(0, 1)|: up to ~2.3 in 20 draws).
    Measured: 20 of 20 converged, RMS ratio 1.02 (hard iron), 1.02 (U); per seed 0.25-2.05;
    bound 726-1064 nT."""
    ratios, ratios_M = [], []
    for seed in range(1, 21):
        data, _ = vehicle(seed)
        res = SphereFit(field_nT=F_NT).fit(data)
        assert res.status == "converged", f"seed {seed}: {res.message}"
        assert res.extra["undetermined"] == [[]] and res.extra["suggested_model"] == [None]
        b = bound(data)
        ratios.append(np.linalg.norm(res.sensors[0].o - data.truth.o[0]) / b.o_nT)
        ratios_M.append(np.linalg.norm(crlb.upper_gauge(res.sensors[0].M) - b.U) / b.M)
    rms, rms_M = np.sqrt(np.mean(np.square(ratios))), np.sqrt(np.mean(np.square(ratios_M)))
    assert rms <= 1.5 and rms_M <= 1.5, (np.round(ratios, 2), rms, rms_M)


def test_narrow_band_is_not_converged_names_the_parameters_and_the_reduced_model_converges():
    """Pitch +-5 deg, roll +-2 deg: the z axis stays near vertical, so its scale m33 trades
    against o_z (the full model's bound on o is ~1e5 nT). sphere-fit says so, names them,
    and offers scale-offset, which then converges with every parameter determined."""
    for seed in (1, 2):
        data, _ = vehicle(seed, pitch_deg=5.0, roll_deg=2.0)
        assert bound(data).o_nT > 10_000  # nT: the data do not determine the full model
        res = SphereFit(field_nT=F_NT).fit(data)
        assert res.status == "not_converged" and not res.success
        undetermined = res.extra["undetermined"][0]
        assert {"m33", "o_z"} <= set(undetermined), res.message
        assert res.extra["suggested_model"] == ["scale-offset"]
        assert "\n" not in res.message and "undetermined m" in res.message and "model: scale-offset" in res.message
        assert all(res.extra["standard_error"][0][n] > 0 for n in undetermined)
        small = SphereFit(field_nT=F_NT, model="scale-offset").fit(data)
        assert small.status == "converged", small.message
        assert small.extra["undetermined"] == [[]]
        # nT: scale-offset cannot represent the 3 % soft iron, whose error lands in o (measured
        # 690 and 4992 nT); the full model's fit can be off by 1e5 nT.
        assert np.linalg.norm(small.sensors[0].o - data.truth.o[0]) < 0.2 * F_NT


def test_the_plain_magnitude_residual_slides_to_the_degenerate_ellipsoid():
    """Why the fit minimises the distance (magnitude residual over |M^T b_hat|): on the vehicle
    band at 2 % noise, least squares on |M (B_m - o)| - F started at the truth shrinks M and
    runs to a huge ellipsoid (measured |o| = 1.0e7 nT, residual 7.6 nT RMS against 1000 nT noise),
    which the bounds reject; the distance stays at the truth's minimum."""
    data, _ = vehicle(1)
    B = data.measurements[:, 0]
    U = crlb.upper_gauge(np.linalg.inv(data.truth.A[0]))
    x0 = np.concatenate([[U[i, j] for i, j in UPPER], data.truth.o[0] / O_SCALE])
    D = np.vstack([B.T, np.full(len(B), F_NT)])
    x, _ = solve(LeastSquares(magnitude_function(), D), x0, max_nfev=None)
    assert np.linalg.norm(x[6:] * O_SCALE) > 1e5 and out_of_bounds(upper_from_vector(x[:6]), True)
    x, info = solve(LeastSquares(distance_function(), D), x0, max_nfev=None)
    assert not out_of_bounds(upper_from_vector(x[:6]), True)
    assert np.linalg.norm(x[6:] * O_SCALE - data.truth.o[0]) < 3 * bound(data).o_nT
    assert info["residual_rms_nT"] == pytest.approx(NOISE, rel=0.05)
