"""Error model term by term (eq. 1-10), field sources, IGRF, tensor invariants."""

import datetime as dt

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.io.schema import DipoleSource
from magbench.models.tensor import c_t, full_tensor, invariants
from magbench.sim import sensors
from magbench.sim.fields import Field, dipole_field_closed_form, geomagnetic_enu, igrf_enu

B_T = np.array([27395.351, -2396.783, 47631.397])  # nT, the paper's section-1 field


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def apply(**term):
    A, o = sensors.compose(**term)
    return A @ B_T + o


def test_scale_alone():
    assert np.allclose(apply(scale=[0.5, -0.2, 0.1]), B_T * [1.005, 0.998, 1.001], rtol=0, atol=1e-9)


def test_nonorthogonality_alone_is_the_papers_rz_ry_rx():
    a, b, g = np.deg2rad([0.1, -0.05, 0.08])
    got = apply(nonorthogonality_deg=[0.1, -0.05, 0.08])
    assert np.allclose(got, Rz(a) @ Ry(b) @ Rx(g) @ B_T, atol=1e-9)


def test_offset_alone_adds_before_the_matrices():
    b = np.array([5.0, -3.0, 2.0])
    assert np.allclose(apply(offset_nT=b), B_T + b, atol=1e-9)
    # With a scale factor, the offset is scaled too: B_m = M_f (B_t + b), eq. (5).
    assert np.allclose(apply(offset_nT=b, scale=[1, 1, 1]), 1.01 * (B_T + b), atol=1e-9)


def test_soft_iron_alone():
    S = np.arange(9).reshape(3, 3) / 10.0 - 0.4  # percent
    assert np.allclose(apply(soft_iron=S), (np.eye(3) + S / 100) @ B_T, atol=1e-9)


def test_hard_iron_alone_adds_after_the_matrices():
    h = np.array([15.0, -7.0, 1.0])
    assert np.allclose(apply(hard_iron_nT=h, scale=[1, 1, 1]), 1.01 * B_T + h, atol=1e-9)


def test_misalignment_alone_is_a_proper_rotation_with_the_first_order_form():
    eps = np.deg2rad([0.3, -0.2, 0.25])
    A, o = sensors.compose(misalignment_deg=np.rad2deg(eps))
    assert np.allclose(A @ A.T, np.eye(3), atol=1e-12) and np.linalg.det(A) == pytest.approx(1.0)
    ex, ey, ez = eps
    first_order = np.array([[1, -ez, ey], [ez, 1, -ex], [-ey, ex, 1]])
    assert np.abs(A - first_order).max() < np.max(np.abs(eps)) ** 2  # agrees to second order
    assert np.allclose(o, 0)


def test_composition_order_of_eq10():
    kw = dict(scale=[0.4, -0.3, 0.2], nonorthogonality_deg=[0.1, 0.05, -0.07], offset_nT=[1, 2, 3],
              soft_iron=np.full((3, 3), 0.2), hard_iron_nT=[-4, 5, 6], misalignment_deg=[1, -2, 1.5])
    Mf = np.diag([1.004, 0.997, 1.002])
    a, b, g = np.deg2rad([0.1, 0.05, -0.07])
    Mo = Rz(a) @ Ry(b) @ Rx(g)
    Ms = np.eye(3) + 0.002
    ex, ey, ez = np.deg2rad([1, -2, 1.5])
    R = Rz(ez) @ Ry(ey) @ Rx(ex)
    expected = R @ Ms @ Mo @ Mf @ (B_T + [1, 2, 3]) + [-4, 5, 6]
    assert np.allclose(apply(**kw), expected, atol=1e-8)


def test_magpylib_dipole_matches_closed_form():
    src = DipoleSource(kind="dipole", position=[4.4, 1.5, 2.2], moment=[106.0, 128.0, 163.0])
    pts = np.random.default_rng(0).uniform(-1, 1, size=(50, 3))
    got = Field(np.zeros(3), [src]).B(pts)
    ref = dipole_field_closed_form(src.position, src.moment, pts)
    # magpylib uses the CODATA mu0 = 1.25663706212e-6, 5.5e-10 above 4 pi 1e-7 (relative).
    assert np.allclose(got, ref, rtol=1e-9, atol=0)


def test_field_gradient_is_symmetric_traceless_and_matches_differences():
    src = DipoleSource(kind="dipole", position=[4.4, 1.5, 2.2], moment=[106.0, 128.0, 163.0])
    f = Field(np.zeros(3), [src])
    G = f.gradient(np.zeros(3))
    assert np.abs(G - G.T).max() < 1e-6 * np.abs(G).max()
    assert abs(np.trace(G)) < 1e-6 * np.abs(G).max()
    h = 1e-4
    col = (dipole_field_closed_form(src.position, src.moment, [[h, 0, 0]])
           - dipole_field_closed_form(src.position, src.moment, [[-h, 0, 0]]))[0] / (2 * h)
    assert np.allclose(G[:, 0], col, rtol=1e-6)


def test_geomagnetic_vector_enu():
    B = geomagnetic_enu(55000, 60, 5)
    assert np.linalg.norm(B) == pytest.approx(55000)
    assert B[2] == pytest.approx(-55000 * np.sin(np.deg2rad(60)))  # down = negative up
    assert np.degrees(np.arctan2(B[0], B[1])) == pytest.approx(5)


def test_igrf_matches_ppigrf_and_a_known_place():
    import ppigrf

    be, bn, bu = ppigrf.igrf(116.4, 39.9, 0.05, dt.datetime(2021, 1, 1))
    got = igrf_enu(39.9, 116.4, 50.0, dt.date(2021, 1, 1))
    assert np.allclose(got, [np.ravel(be)[0], np.ravel(bn)[0], np.ravel(bu)[0]])
    # Beijing, 2021 (NOAA/IGRF calculators): F ~ 54 600 nT, I ~ 59.6 deg, D ~ -7.3 deg.
    F = np.linalg.norm(got)
    inc = np.degrees(np.arcsin(-got[2] / F))
    dec = np.degrees(np.arctan2(got[0], got[1]))
    assert F == pytest.approx(54600, abs=800)
    assert inc == pytest.approx(59.6, abs=1.0)
    assert dec == pytest.approx(-7.3, abs=1.0)


def test_full_tensor_is_symmetric_traceless_and_ct_is_sqrt_minus_2_I1():
    rng = np.random.default_rng(1)
    dBdx, dBdy = rng.normal(size=(20, 3)) * 100, rng.normal(size=(20, 3)) * 100
    G = full_tensor(dBdx, dBdy)
    I0, I1, _ = invariants(G)
    assert np.allclose(G, np.transpose(G, (0, 2, 1)))
    assert np.allclose(I0, 0, atol=1e-10)
    assert np.allclose(c_t(G), np.sqrt(-2 * I1))
    assert np.allclose(G[:, 0, 1], 0.5 * (dBdx[:, 1] + dBdy[:, 0]))
    assert np.allclose(full_tensor(dBdx, dBdy, "x-pair")[:, 0, 1], dBdx[:, 1])


def test_invariants_do_not_change_under_rotation():
    rng = np.random.default_rng(2)
    M = rng.normal(size=(3, 3))
    G = (M + M.T) / 2
    G -= np.trace(G) / 3 * np.eye(3)
    R = Rotation.random(10, random_state=3).as_matrix()
    Gr = np.einsum("nji,jk,nkl->nil", R, G, R)
    I0, I1, I2 = invariants(Gr)
    ref = invariants(G[None])
    assert np.allclose(I1, ref[1]) and np.allclose(I2, ref[2]) and np.allclose(I0, 0)


def test_pair_baselines_accepts_a_cross_and_refuses_anything_else():
    from magbench.models.geometry import cross_positions, pair_baselines

    p = cross_positions(0.5)
    assert pair_baselines(p) == (0.5, 0.5)
    assert pair_baselines(p + np.array([[0, 5e-9, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])) == (0.5, 0.5)
    for i, j, value in ((0, 1, 1e-6), (1, 2, 1e-6), (0, 0, np.nan), (3, 0, np.nan)):
        bad = p.copy()
        bad[i, j] = value
        with pytest.raises(ValueError, match="must be separated"):
            pair_baselines(bad)
    with pytest.raises(ValueError, match="4-sensor cross"):
        pair_baselines(p[:3])
