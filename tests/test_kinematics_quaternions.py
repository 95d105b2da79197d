"""The quaternion helpers of models/kinematics.py against scipy's Rotation (an independent
implementation of the same maps): products, inverses, rotation vectors both ways (small angles
on their series branch, angles near pi), and Streams.quaternions_at against Streams.at (Slerp).
Tolerances: 1e-14 in quaternion entries and 1e-12 rad in rotation vectors (round-off of a few
products of unit quaternions; near a = pi the rotation vector's direction carries 1/sin(a/2)~1)."""

import numpy as np
from scipy.spatial.transform import Rotation

from magbench.models.kinematics import (
    Streams,
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotvec,
)


def _same_rotation(q1, q2):
    """Largest entry difference of q1 and q2 up to the sign of each quaternion."""
    sign = np.sign(np.sum(q1 * q2, axis=-1, keepdims=True))
    return float(np.max(np.abs(q1 - sign * q2)))


def test_products_and_inverses_match_scipy():
    a, b = Rotation.random(500, random_state=1), Rotation.random(500, random_state=2)
    assert _same_rotation(quat_multiply(a.as_quat(), b.as_quat()), (a * b).as_quat()) < 1e-14
    assert _same_rotation(quat_conjugate(a.as_quat()), a.inv().as_quat()) < 1e-15


def test_rotation_vectors_both_ways_match_scipy():
    rng = np.random.default_rng(3)
    axes = rng.standard_normal((600, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 200), 10.0 ** rng.uniform(-12, -3, 200),
                             np.pi - 10.0 ** rng.uniform(-9, -3, 200)])
    phi = axes * angles[:, None]
    assert _same_rotation(quat_from_rotvec(phi), Rotation.from_rotvec(phi).as_quat()) < 1e-14
    q = Rotation.from_rotvec(phi).as_quat()
    q[::2] *= -1  # q and -q: the same rotation
    assert np.max(np.abs(quat_to_rotvec(q) - Rotation.from_quat(q).as_rotvec())) < 1e-12


def test_quaternions_at_follow_slerp():
    t = np.arange(300) * 0.1
    att = Rotation.from_rotvec(np.column_stack([0.3 * np.sin(0.2 * t), 0.1 * t, 0.05 * t**1.2]))
    streams = Streams(t, att)
    for tau in (0.0, 0.037, -0.21, 5.0):
        q, gap = streams.quaternions_at(tau, t)
        ref = streams.at(tau, t)
        assert _same_rotation(q, ref.attitudes.as_quat()) < 1e-14
        assert np.array_equal(gap, ref.in_gap)
