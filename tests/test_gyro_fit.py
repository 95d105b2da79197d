"""gyro-fit on vehicle-like motion: recovery of M, o and the gyro bias against the truth, a turn
about one axis reported as undetermined, and data without gyro refused in one line."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.bench.testing import with_gyro
from magbench.estimators import EstimatorInputError
from magbench.estimators.gyro_fit import WINDOW_ANGLE_DEG, GyroFit, Kinematics, auto_window, window_angles
from magbench.io.data import ArrayData, Truth
from magbench.models.sensor_model import world_field

F_NT = 50000.0  # field magnitude, nT
RATE_HZ = 100.0
READING_NOISE_NT = 20.0  # per axis, RMS
GYRO_NOISE_RAD_S = 1e-3  # per axis and sample, RMS
GYRO_BIAS_RAD_S = 0.01  # per axis, random sign

# Bounds: 4 x the RMS error over the Monte Carlo seeds 1000-1019 of vehicle_data (default
# arguments, field_nT given; measured 1.24e-4, 6.0 nT, 7.8e-5 rad/s; the largest of the 20 were
# 1.9x, 1.8x and 1.8x the RMS).
M_REL_TOL = 4 * 1.24e-4  # ‖M - M_true‖_F / ‖M_true‖, dimensionless
O_TOL_NT = 4 * 6.0  # |o - o_true|, nT
BIAS_TOL_RAD_S = 4 * 7.8e-5  # |b_g - b_true|, rad/s


def vehicle_data(seed: int, n: int = 6000, turns: float = 5, pitch_deg: float = 45.0, roll_deg: float = 5.0):
    """One sensor on a vehicle: yaw through `turns` full turns at a constant rate, pitch
    ±pitch_deg (period 17 s) and roll ±roll_deg (period 5.3 s) sinusoids, 100 Hz; a 50 000 nT
    field at 60° inclination; soft iron and misalignment (A = I + 3 % Gaussian entries), hard
    iron (300 nT RMS per axis); gyro = mean body rate over each interval + bias + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    yaw = 2 * np.pi * turns * t / t[-1]
    pitch = np.radians(pitch_deg) * np.sin(2 * np.pi * t / 17.0)
    roll = np.radians(roll_deg) * np.sin(2 * np.pi * t / 5.3 + 1.0)
    att = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))  # body -> world
    A = np.eye(3) + 0.03 * rng.standard_normal((3, 3))
    o = 300.0 * rng.standard_normal(3)
    B = att.inv().apply(world_field(F_NT, np.radians(60.0), np.radians(5.0)))  # body axes, nT
    B_m = B @ A.T + o + READING_NOISE_NT * rng.standard_normal((n, 3))
    data = ArrayData(B_m[:, None], np.zeros((1, 3)), t, att, Truth(A[None], o[None], B[:, None]), seed=seed)
    bias = GYRO_BIAS_RAD_S * rng.choice([-1.0, 1.0], 3)
    return replace(with_gyro(data, bias, GYRO_NOISE_RAD_S, seed=seed + 1), attitudes=None)


def errors(res, data) -> tuple[float, float, float]:
    """(‖M - M_true‖_F / ‖M_true‖, |o - o_true| nT, |b_g - b_true| rad/s)."""
    M_true = np.linalg.inv(data.truth.A[0])
    return (float(np.linalg.norm(res.sensors[0].M - M_true) / np.linalg.norm(M_true)),
            float(np.linalg.norm(res.sensors[0].o - data.truth.o[0])),
            float(np.linalg.norm(res.gyro_bias_rad_s - data.truth.gyro_bias)))


def test_recovers_calibration_and_gyro_bias():
    data = vehicle_data(7)
    res = GyroFit(field_nT=F_NT).fit(data)
    assert res.status == "converged", res.message
    e_M, e_o, e_b = errors(res, data)
    assert e_M < M_REL_TOL and e_o < O_TOL_NT and e_b < BIAS_TOL_RAD_S, (e_M, e_o, e_b)
    assert res.identifiability.jac_rank == res.identifiability.n_free


def test_without_a_magnitude_the_scale_is_unit_gain():
    data = vehicle_data(8)
    res = GyroFit().fit(data)
    M = res.sensors[0].M
    assert res.status == "converged", res.message
    assert abs(np.linalg.det(M) - 1) < 1e-12
    M_true = np.linalg.inv(data.truth.A[0])
    M_true = M_true / np.cbrt(np.linalg.det(M_true))
    assert np.linalg.norm(M - M_true) / np.linalg.norm(M_true) < M_REL_TOL


def test_turn_about_one_axis_is_reported_undetermined():
    data = vehicle_data(9, pitch_deg=0.0, roll_deg=0.0)  # yaw only: every rotation about body z
    res = GyroFit(field_nT=F_NT).fit(data)
    assert res.status != "converged"
    # The offset along the turn axis (M^-1 e_z: mostly o_z) does not change how the readings
    # turn, nor does a turn of M about that axis: offsets and M's entries are named.
    assert "does not determine" in res.message, res.message
    named = res.message.split("does not determine ")[1].split(" (")[0].split(", ")
    assert {"M[0,1]", "M[1,0]"} <= set(named) and {"o_x", "o_y", "o_z"} & set(named), res.message


def test_data_without_gyro_is_refused_in_one_line():
    data = replace(vehicle_data(10, n=200), gyro=None)
    with pytest.raises(EstimatorInputError) as exc:
        GyroFit().fit(data)
    assert str(exc.value) == "gyro-fit: needs gyro rates (columns gx, gy, gz)"


def test_default_window_reaches_the_angle():
    data = vehicle_data(11)
    P, _ = Kinematics(data.measurements[:, 0], data.gyro, np.diff(data.t), 1).rotations(np.zeros(3))
    L = auto_window(P, np.radians(WINDOW_ANGLE_DEG), data.n_samples // 4)
    assert np.degrees(np.median(window_angles(P, L))) >= WINDOW_ANGLE_DEG
    assert np.degrees(np.median(window_angles(P, L - 1))) < WINDOW_ANGLE_DEG


@pytest.mark.parametrize("L", [1, 7])
def test_jacobian_matches_central_differences(L):
    data = vehicle_data(12, n=300)
    problem = Kinematics(data.measurements[:, 0], data.gyro, np.diff(data.t), L)
    rng = np.random.default_rng(0)
    x = np.concatenate([(np.eye(3) + 0.02 * rng.standard_normal((3, 3))).ravel(), rng.standard_normal(3),
                        5 * rng.standard_normal(3)])
    J = problem.jacobian(x).copy()
    for i in range(15):
        h = (1e-6 if i < 12 else 1e-2) * max(1.0, abs(x[i]))  # internal units; the bias step larger
        e = np.zeros(15)
        e[i] = h
        col = (problem.residual(x + e) - problem.residual(x - e)) / (2 * h)
        # Central differences: truncation and round-off leave ~1e-7 of the column's size.
        assert np.abs(col - J[:, i]).max() < 1e-6 * np.abs(J[:, i]).max(), i
