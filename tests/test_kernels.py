"""The compiled kernel of the full model (magbench/models/full_model.c, models.kernels) against the
numpy code it replaces, and its choice by $MAGBENCH_KERNEL.

Tolerances: both compute the same sums in another order, so their numbers differ by round-off,
~1e-16 relative to the largest term of a sum; 1e-13 of the largest entry leaves room for the
~100 terms of the longest sums (a wrong index gives 1e-2 or more). ml-joint's fits: the issue's
"same minimum" (cost to 1e-9 relative, every T13, E13, T24, E24 parameter to 1e-6 of its CRLB).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.analysis import crlb
from magbench.analysis.streams import stream_offset
from magbench.bench.testing import SCENARIOS
from magbench.errors import MagbenchInputError
from magbench.estimators import make_estimator
from magbench.io import scenario
from magbench.models import full_model as fm, kernels
from magbench.models.kinematics import Streams, offset_rotvecs, quat_conjugate, quat_multiply, quat_to_rotvec
from magbench.sim.simulate import simulate
from magbench.solvers import block_lm

RTOL = 1e-13  # of the largest entry (see the module docstring)


def _library(name):
    lib, reason = kernels._build(name)
    if lib is None:
        pytest.skip(f"the compiled kernel {name}.c cannot be built here: {reason}")
    return lib


@pytest.fixture
def lib():
    return _library("full_model")


@pytest.fixture
def kin():
    return _library("kinematics")


def _point(rng, K, order, n):
    A = np.eye(3) + 0.02 * rng.standard_normal((K, 3, 3))
    o = 10 * rng.standard_normal((K, 3))
    b0 = np.array([2000.0, 27000.0, -47000.0])
    coeffs = np.concatenate([200 * rng.standard_normal(5), 100 * rng.standard_normal(7),
                             50 * rng.standard_normal(9)])[:fm.n_field(order) - 2]
    R = Rotation.random(n, random_state=rng.integers(1 << 30)).as_matrix()
    P = 0.3 * rng.standard_normal((K, 3))
    r = rng.standard_normal((n, 3 * K))
    return A, o, b0, coeffs, R, P, r


def _close(got, want, scale=None):
    scale = np.max(np.abs(want)) if scale is None else scale
    return np.max(np.abs(got - want)) <= RTOL * scale


# n = 70: two full blocks of the kernel's 32 samples and a partial one; K = 4 (the cross's count)
# and K = 9 at random positions; every Taylor order.
@pytest.mark.parametrize("K, order", [(4, 3), (4, 1), (9, 2), (9, 3)])
def test_kernel_pieces_equal_evaluate_pieces_and_normal_equations(lib, K, order):
    A, o, b0, coeffs, R, P, r = _point(np.random.default_rng(10 * K + order), K, order, 70)
    m, u, F, L = fm.evaluate_pieces(A, o, b0, coeffs, R, P, local=True)
    L = L.copy()
    L[0] = 0.0  # the held first attitude
    _, _, Hll, Hlg, gl = fm.normal_equations(u, F, L, r.reshape(-1, K, 3))
    fused = fm.Fused(lib, b0, coeffs)
    got = fused.pieces(A, R, P, r, hold_first=True)
    for name, g, w in zip(("u", "F", "L", "Hll", "Hlg"), got, (u, F, L, Hll, Hlg), strict=False):
        assert g.shape == w.shape and _close(g, w), name
    # gl = L^T r sums terms of both signs: against the sum of their magnitudes
    scale = np.einsum("nkal,nka->nl", np.abs(L), np.abs(r.reshape(-1, K, 3))).max()
    assert _close(got[5], gl, scale)
    u_got = np.empty_like(u)
    m_got = fused.readings(A, o, R, P, u_got)
    assert _close(m_got, m) and _close(u_got, u)
    assert _close(fused.pieces(A, R, P, r, hold_first=False)[2][0], fm.evaluate_pieces(
        A, o, b0, coeffs, R[:1], P, local=True)[3][0])


@pytest.mark.parametrize("K, order", [(4, 3), (9, 2)])
def test_kernel_jacobian_free_products_equal_numpy(lib, K, order):
    """global_product (Jg dg) and transpose_readings (Jg^T w), the back-substitution's and the
    acceleration's products."""
    A, o, b0, coeffs, R, P, r = _point(np.random.default_rng(K + order), K, order, 70)
    _, u, _, _ = fm.evaluate_pieces(A, o, b0, coeffs, R, P, local=False)
    dg = np.random.default_rng(4).standard_normal(fm.n_global(order, K))
    want = fm.global_product(A, b0, len(coeffs), R, P, u, dg)
    assert _close(fm.global_product(A, b0, len(coeffs), R, P, u, dg, lib=lib), want)
    w = r.reshape(-1, K, 3)
    want = fm.transpose_readings(A, b0, len(coeffs), R, P, u, w)
    assert _close(fm.transpose_readings(A, b0, len(coeffs), R, P, u, w, lib=lib), want)


@pytest.mark.parametrize("name", ["dipole", "dipole-random"])
def test_ml_joint_reaches_the_same_minimum_with_either_kernel(lib, monkeypatch, name):
    scn = scenario.load(SCENARIOS / f"{name}.yaml")
    data = simulate(scn, 1)
    fits = {}
    for mode in ("numpy", "c"):
        monkeypatch.setenv(kernels.KERNEL_ENV, mode)
        fits[mode] = make_estimator("ml-joint").fit(data)
        assert fits[mode].extra["kernel"] == mode and fits[mode].success
    a, b = fits["numpy"], fits["c"]
    assert b.cost == pytest.approx(a.cost, rel=1e-9)
    sigma = np.sqrt(np.diag(crlb.scenario_crlb(scn, data).cov_TE))
    assert np.all(np.abs(b.params.as_vector() - a.params.as_vector()) <= 1e-6 * sigma)


def test_the_choice_of_kernel(monkeypatch, tmp_path):
    monkeypatch.setenv(kernels.KERNEL_ENV, "numpy")
    assert kernels.library("full_model") is None and kernels.status("full_model") == "numpy"
    monkeypatch.setenv(kernels.KERNEL_ENV, "fast")
    with pytest.raises(MagbenchInputError, match=r"^\$MAGBENCH_KERNEL='fast': expected one of auto, c, numpy$"):
        kernels.library("full_model")
    # no compiler: auto falls back to numpy, c is an error that says why
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    kernels._build.cache_clear()
    try:
        monkeypatch.setenv(kernels.KERNEL_ENV, "auto")
        assert kernels.library("full_model") is None
        monkeypatch.setenv(kernels.KERNEL_ENV, "c")
        with pytest.raises(RuntimeError, match="no C compiler"):
            kernels.library("full_model")
    finally:
        kernels._build.cache_clear()


def test_a_built_kernel_is_kept_in_the_cache(lib, monkeypatch, tmp_path):
    monkeypatch.setenv(kernels.CACHE_ENV, str(tmp_path))
    kernels._build.cache_clear()
    try:
        assert kernels._build("full_model")[0] is not None
        built = list((tmp_path / "kernels").glob("full_model-*.so"))
        assert len(built) == 1
        stamp = built[0].stat().st_mtime_ns
        kernels._build.cache_clear()
        assert kernels._build("full_model")[0] is not None
        assert [p.stat().st_mtime_ns for p in (tmp_path / "kernels").glob("full_model-*.so")] == [stamp]
    finally:
        kernels._build.cache_clear()


def test_the_kernel_refuses_an_array_of_the_wrong_shape(lib):
    """The C code indexes by the sizes it is given: a wrong shape is refused before the call."""
    A, o, b0, coeffs, R, P, r = _point(np.random.default_rng(0), 4, 3, 10)
    fused = fm.Fused(lib, b0, coeffs)
    with pytest.raises(ValueError, match=r"^the kernel's R: shape \(10, 9\), expected \(10, 3, 3\)$"):
        fused.readings(A, o, R.reshape(10, 9), P)
    with pytest.raises(ValueError, match=r"^the kernel's r: shape \(10, 11\), expected \(10, 12\)$"):
        fused.pieces(A, R, P, r[:, :11], hold_first=True)


def test_kernel_turn_equals_scipy(lib):
    """fm_turn: R_i exp([phi_i]x), small and large angles (the series below 1e-3 rad)."""
    rng = np.random.default_rng(2)
    R = Rotation.random(64, random_state=3).as_matrix()
    phi = rng.standard_normal((64, 3)) * np.repeat([1e-5, 1e-3, 0.1, 2.0], 16)[:, None]
    assert _close(fm.turn(R, phi, lib), fm.turn(R, phi), 1.0)


def test_kinematics_kernel_equals_the_quaternion_functions(kin):
    """kin_shifted and kin_residual against Streams.quaternions_at and the numpy quaternion
    products, on a stream with a gap (the interval longer than GAP median intervals)."""
    rng = np.random.default_rng(5)
    t = np.cumsum(np.r_[0.0, np.full(39, 0.05), 0.5, np.full(39, 0.05)])
    rec = Rotation.from_rotvec(np.cumsum(0.05 * rng.standard_normal((80, 3)), axis=0))
    F = (Rotation.from_rotvec(0.01 * rng.standard_normal((80, 3))) * rec).as_quat()
    streams = Streams(t, rec)
    for tau in (-0.07, 0.0, 0.013):
        S_want, gap_want = streams.quaternions_at(tau, t)
        S, K, gap = streams.offset_products(kin, tau, t, F)
        assert _close(S, S_want, 1.0) and np.array_equal(gap, gap_want) and gap.any()
        P = quat_multiply(F, quat_conjugate(S_want))
        assert _close(K, P.T @ P, len(P))
        Q = np.linalg.eigh(K)[1][:, -1]
        want = quat_to_rotvec(quat_multiply(quat_multiply(quat_conjugate(F), Q), S_want))
        want[gap_want] = 0.0
        assert _close(offset_rotvecs(kin, F, Q, S, gap), want, np.abs(want).max())


def test_the_time_offset_fit_is_the_same_with_either_kernel(kin, monkeypatch):
    """stream_offset on attitude-delay.yaml (100 Hz): tau within Brent's xatol, 1e-6 of the median
    sample interval (1e-8 s; round-off in the objective can move its last steps that far), and
    its standard error within 1e-6 relative."""
    data = simulate(scenario.load(SCENARIOS / "attitude-delay.yaml"), 1)
    fitted = data.truth.attitudes if data.truth.attitudes is not None else data.attitudes
    out = {}
    for mode in ("numpy", "c"):
        monkeypatch.setenv(kernels.KERNEL_ENV, mode)
        out[mode] = stream_offset(data.t, data.attitudes, fitted, 0.2)
    assert abs(out["c"][0] - out["numpy"][0]) <= 1e-6 * np.median(np.diff(data.t))
    assert out["c"][1] == pytest.approx(out["numpy"][1], rel=1e-6)


def test_kernel_schur_pieces_equal_numpy(lib):
    """fm_schur: the damped blocks' inverse, W = C^-1 Hlg and C^-1 gl against
    block_lm.cholesky_inverse3 and numpy's products; a block that is not positive definite raises
    LinAlgError, as there."""
    A, o, b0, coeffs, R, P, r = _point(np.random.default_rng(8), 4, 3, 70)
    _, u, F, L = fm.evaluate_pieces(A, o, b0, coeffs, R, P, local=True)
    _, _, Hll, Hlg, gl = fm.normal_equations(u, F, L, r.reshape(-1, 4, 3))
    D, lam = np.einsum("naa->na", Hll).copy(), 1e-3
    Ci, inv = block_lm.cholesky_inverse3(Hll + lam * np.einsum("na,ab->nab", D, np.eye(3)))
    got = fm.schur_pieces(lib, Hll, Hlg, gl, D, lam)
    for g, w in zip(got, (inv, Ci @ Hlg, (Ci @ gl[:, :, None])[:, :, 0]), strict=True):
        assert _close(g, w)
    Hll[5], D[5] = -np.eye(3), 1.0  # M = (lam - 1) I there
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        fm.schur_pieces(lib, Hll, Hlg, gl, D, lam)
