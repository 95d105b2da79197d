"""The TI objective from sufficient statistics: O(N) once, then every iteration costs O(1).

Around the start point (T0, E0), the calibrated columns of sample i are

    dB/dx = (e13_i - dT13 m3_i - dE13) / d13,   e13_i = m1_i - T0_13 m3_i - E0_13   (nT)
    dB/dy = (e24_i - dT24 m4_i - dE24) / d24,   e24_i = m2_i - T0_24 m4_i - E0_24

i.e. g_i = G(z) phi_i with phi_i = [e13, m3, e24, m4, 1] (13 numbers) and G affine in z. I1 is
a quadratic form in g (I1 = g^T C g / 2, C constant), so I1_i = kappa(z) . v_i with v_i the 91
products phi_a phi_b (a <= b) and kappa quadratic in z. Hence, exactly,

    sum_i (I1_i - c)^2 = kappa^T S_c kappa + N (kappa . v_mean - c)^2,
    S_c = sum_i (v_i - v_mean)(v_i - v_mean)^T   (91 x 91, centred: no cancellation of ~c^2 N)

The data enter only through S_c, v_mean and N, so one small solver serves every N. Working about
the start point keeps phi's entries at the size of the gradient signal (e ~ 100 nT) instead of
the field (m ~ 5e4 nT), and each feature is scaled by its RMS before the products are formed.
A test checks the moment objective against the per-sample one (agreement to ~1e-13).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from .ti_model import N_UNKNOWNS, RESIDUAL_SCALE, SCALES, I1_hessian, NumpyResidual, to_physical

N_FEATURES = 13
_IU = np.triu_indices(N_FEATURES)  # the 91 pairs a <= b
N_PRODUCTS = len(_IU[0])
_PACK = np.where(_IU[0] == _IU[1], 1.0, 2.0)  # kappa_ab collects X_ab + X_ba off the diagonal
# Only T and E enter G, and they multiply the features m3, m4 and 1: kappa_j is quadratic in the
# unknowns only for the 28 products of those 7 features (linear for the other 63).
_SECOND = np.array([3, 4, 5, 9, 10, 11, 12])
QUADRATIC = np.flatnonzero(np.isin(_IU[0], _SECOND) & np.isin(_IU[1], _SECOND))
CHUNK = 100_000  # samples per block while accumulating S_c (bounds memory to ~75 MB)


@dataclass(frozen=True)
class TIMoments:
    """Sufficient statistics of one data set for the TI objective about the start point z0.

    With per-sample residual weights u_i (1 when unweighted), sum_i u_i^2 (I1_i - c)^2 =
    kappa^T S_c kappa + W (kappa . v_mean - c)^2 with S_c, v_mean the u^2-weighted centred
    moment and mean of the products v_i and W = sum_i u_i^2 (= N unweighted). P = sum_i phi_i
    phi_i^T (13 x 13, unweighted) serves residuals linear in phi (ti-sym's symmetry).
    """

    S_c: np.ndarray  # (91, 91)
    v_mean: np.ndarray  # (91,)
    n: int
    sigma: np.ndarray  # (13,) RMS of each feature (nT, or 1 for the constant)
    W: float = 0.0  # sum of the squared weights (N when unweighted)
    P: np.ndarray | None = None  # (13, 13) second moment of the scaled features

    def factor(self) -> np.ndarray:
        """L (91, 91) with L^T L = S_c, so kappa^T S_c kappa = ||L kappa||^2."""
        lam, U = np.linalg.eigh(self.S_c)
        return np.sqrt(np.clip(lam, 0, None))[:, None] * U.T


def _features(measurements: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """phi (13, N), one column a sample: [e13, m3, e24, m4, 1] (nT, and 1)."""
    cal, _ = to_physical(z0)
    m = np.transpose(measurements, (1, 2, 0))  # (4, 3, N)
    phi = np.empty((N_FEATURES, m.shape[2]))  # filled in place (np.vstack of the parts costs 2x)
    np.subtract(m[0], cal.E13[:, None], out=phi[0:3])
    phi[0:3] -= cal.T13 @ m[2]
    phi[3:6] = m[2]
    np.subtract(m[1], cal.E24[:, None], out=phi[6:9])
    phi[6:9] -= cal.T24 @ m[3]
    phi[9:12] = m[3]
    phi[12] = 1.0
    return phi


def _products(phi: np.ndarray) -> np.ndarray:
    """V (91, N): the products phi_a phi_b, a <= b, in _IU order (row-wise slices: 9x faster
    than fancy indexing)."""
    V = np.empty((N_PRODUCTS, phi.shape[1]))
    at = 0
    for a in range(N_FEATURES):
        np.multiply(phi[a], phi[a:], out=V[at:at + N_FEATURES - a])
        at += N_FEATURES - a
    return V


def moments(measurements: np.ndarray, z0: np.ndarray, weights: np.ndarray | None = None) -> TIMoments:
    """S_c, v_mean, W and P for readings (N, 4, 3) nT about the internal start vector z0;
    weights: per-sample residual weights u_i (N,), or None for 1.

    One pass over blocks of CHUNK samples (bounded memory). The cross products are taken about
    the first block's mean s, S_c = sum u^2 (v - s)(v - s)^T - W (v_mean - s)(v_mean - s)^T,
    which is as accurate as exact centring when s is close to v_mean. The feature scale sigma
    (RMS of each feature) also comes from the first block: any fixed scale gives the same
    objective.
    """
    n = measurements.shape[0]
    u = None if weights is None else np.asarray(weights, dtype=float)
    first = _features(measurements[:CHUNK], z0)
    sigma = np.sqrt(np.mean(first**2, axis=1))
    sigma[sigma == 0] = 1.0
    shift = None
    v_sum = np.zeros(N_PRODUCTS)
    W = 0.0
    S = np.zeros((N_PRODUCTS, N_PRODUCTS))
    P = np.zeros((N_FEATURES, N_FEATURES))
    for start in range(0, n, CHUNK):
        phi = (first if start == 0 else _features(measurements[start:start + CHUNK], z0)) / sigma[:, None]
        P += phi @ phi.T
        V = _products(phi)
        if shift is None:
            shift = V.mean(axis=1)
        V -= shift[:, None]
        if u is None:
            W += V.shape[1]
            v_sum += V.sum(axis=1)
        else:
            ub = u[start:start + CHUNK]
            W += float(ub @ ub)
            v_sum += V @ (ub * ub)
            V *= ub  # columns u (v - s): the rank-k update below then carries u^2
        # numpy computes V V^T as a symmetric rank-k update (exactly symmetric), faster here
        # than scipy's dsyrk on the same array (docs/design-notes.md).
        S += V @ V.T
    dv = v_sum / W
    return TIMoments(S - W * np.outer(dv, dv), shift + dv, n, sigma, W, P)


@lru_cache(maxsize=None)
def kappa_function(n_free: int) -> tuple[ca.Function, ca.Function]:
    """(kappa, J_kappa, c, dc/dw)(w, sigma, q, z0, B) and H_kappa(...): kappa is quadratic in w,
    so H_kappa (n_free^2 x 91, column j = vec of d2 kappa_j/dw2) does not depend on w."""
    w = ca.SX.sym("w", n_free)
    sigma, q = ca.SX.sym("sigma", N_FEATURES), ca.SX.sym("q", 2)
    z0, B = ca.SX.sym("z0", N_UNKNOWNS), ca.SX.sym("B", N_UNKNOWNS, n_free)
    kappa, c = kappa_and_c(z0 + ca.mtimes(B, w), z0, sigma, q)
    J = ca.jacobian(kappa, w)
    f_kappa = ca.Function("ti_kappa", [w, sigma, q, z0, B], [kappa, J, c, ca.jacobian(c, w).T],
                          ["w", "sigma", "q", "z0", "B"], ["kappa", "J", "c", "dc"])
    H = ca.horzcat(*[ca.vec(ca.jacobian(J[j, :], w)) for j in range(N_PRODUCTS)])
    f_H = ca.Function("ti_kappa_hess", [w, sigma, q, z0, B], [H], ["w", "sigma", "q", "z0", "B"], ["H"])
    return f_kappa, f_H


def nlp_functions(n_free: int, hessian: str):
    """Symbols and expressions of the moment-form NLP in MX: w, p, f, grad f, Hessian.

    p = [vec(L) (8281), v_mean (91), sqrt(N), sigma (13), 1/d13, 1/d24, z0 (25), vec(B)].
    Residuals rho = [L kappa, sqrt(N) (kappa . v_mean - c)] / RESIDUAL_SCALE (92 of them):
    0.5 ||rho||^2 equals 0.5 sum_i r_i^2 of the per-sample form exactly.
    """
    w = ca.MX.sym("w", n_free)
    L = ca.MX.sym("L", N_PRODUCTS, N_PRODUCTS)
    v_mean, sqrt_n = ca.MX.sym("v_mean", N_PRODUCTS), ca.MX.sym("sqrt_n")
    sigma, q = ca.MX.sym("sigma", N_FEATURES), ca.MX.sym("q", 2)
    z0, B = ca.MX.sym("z0", N_UNKNOWNS), ca.MX.sym("B", N_UNKNOWNS, n_free)
    p = ca.vertcat(ca.vec(L), v_mean, sqrt_n, sigma, q, z0, ca.vec(B))
    f_kappa, f_H = kappa_function(n_free)
    kappa, J, c, dc = f_kappa(w, sigma, q, z0, B)
    rho1 = ca.mtimes(L, kappa) / RESIDUAL_SCALE
    rho2 = sqrt_n * (ca.dot(kappa, v_mean) - c) / RESIDUAL_SCALE
    J1 = ca.mtimes(L, J) / RESIDUAL_SCALE  # 91 x n_free
    j2 = sqrt_n * (ca.mtimes(J.T, v_mean) - dc) / RESIDUAL_SCALE  # n_free
    f = 0.5 * (ca.sumsqr(rho1) + rho2**2)
    grad = ca.mtimes(J1.T, rho1) + rho2 * j2
    hess = ca.mtimes(J1.T, J1) + ca.mtimes(j2, j2.T)
    if hessian == "exact":
        weights = (ca.mtimes(L.T, rho1) + rho2 * sqrt_n * v_mean) / RESIDUAL_SCALE  # d f / d kappa
        hess = hess + ca.reshape(ca.mtimes(f_H(w, sigma, q, z0, B), weights), n_free, n_free)
    return w, p, f, grad, hess


def columns_matrix(z, z0, sigma, q):
    """G (6 x 13), affine in z: the calibrated columns [dB/dx; dB/dy] (nT/m) of a sample are
    G phi_s, phi_s its features divided by sigma."""
    dx = (z - z0) * ca.DM(SCALES)
    dT13 = ca.reshape(dx[0:9], 3, 3).T
    dT24 = ca.reshape(dx[12:21], 3, 3).T
    zero3 = ca.SX.zeros(3, 3) if isinstance(z, ca.SX) else ca.MX.zeros(3, 3)
    eye3 = ca.SX.eye(3) if isinstance(z, ca.SX) else ca.MX.eye(3)
    rows_x = ca.horzcat(eye3, -dT13, zero3, zero3, -dx[9:12]) * q[0]
    rows_y = ca.horzcat(zero3, zero3, eye3, -dT24, -dx[21:24]) * q[1]
    return ca.mtimes(ca.vertcat(rows_x, rows_y), ca.diag(sigma))


def kappa_and_c(z, z0, sigma, q):
    """kappa (91): I1_i = kappa . v_i for the scaled products v_i; c (nT^2/m^2)."""
    G = columns_matrix(z, z0, sigma, q)  # g = G phi_scaled
    K = 0.5 * ca.mtimes([G.T, ca.DM(I1_hessian()), G])  # I1 = phi^T K phi
    kappa = ca.vertcat(*[K[a, b] * (1 if a == b else 2) for a, b in zip(*_IU, strict=True)])
    return kappa, (z * ca.DM(SCALES))[24]


def parameters(mom: TIMoments, d13: float, d24: float, z0: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.concatenate([mom.factor().ravel(order="F"), mom.v_mean, [np.sqrt(mom.W)], mom.sigma,
                           [1 / d13, 1 / d24], z0, B.ravel(order="F")])


# ----------------------------------------------------------------------------- Newton on moments
@lru_cache(maxsize=None)
def _columns_function() -> ca.Function:
    """(sigma, q) -> G0 (6 x 13) and dG/dz (78 x 25, rows vec(G) column-major) of
    columns_matrix at z = z0: G is affine in z, so these are its exact coefficients."""
    z, sigma, q = ca.SX.sym("z", N_UNKNOWNS), ca.SX.sym("sigma", N_FEATURES), ca.SX.sym("q", 2)
    G = columns_matrix(z, ca.SX.zeros(N_UNKNOWNS), sigma, q)
    G0 = ca.substitute(G, z, ca.DM.zeros(N_UNKNOWNS))
    return ca.Function("ti_columns", [sigma, q], [ca.densify(G0), ca.densify(ca.jacobian(ca.vec(G), z))])


def _columns_derivative(sigma: np.ndarray, q) -> tuple[np.ndarray, np.ndarray]:
    """G0 (6, 13) and dG/dz (25, 6, 13) of columns_matrix."""
    G0, Gz = (np.asarray(x) for x in _columns_function()(sigma, q))
    return G0, Gz.reshape(N_FEATURES, 6, N_UNKNOWNS).transpose(2, 1, 0)


def _pack(X: np.ndarray) -> np.ndarray:
    """kappa-packing of X (..., 13, 13): X_ab + X_ba for a < b, X_aa on the diagonal, so that
    phi^T X phi = pack(X) . v with v the products phi_a phi_b (a <= b)."""
    return (X + np.swapaxes(X, -1, -2))[..., _IU[0], _IU[1]] * (0.5 * _PACK)


@dataclass(frozen=True)
class _UnitCoefficients:
    """MomentObjective's coefficients for unit feature scales (sigma = 1): kappa(w) = k0 + K1 w
    + 0.5 [w^T H_j w]_j, and ti-sym's B_yx - B_xy = (a0 + A1 w) . phi."""

    k0: np.ndarray  # (91,)
    K1: np.ndarray  # (91, m)
    H: np.ndarray  # (28, m, m): the Hessians of the QUADRATIC kappa_j (the others are 0)
    a0: np.ndarray  # (13,)
    A1: np.ndarray  # (13, m)


@lru_cache(maxsize=32)
def _unit_coefficients(q13: float, q24: float, B_bytes: bytes, B_shape: tuple) -> _UnitCoefficients:
    """The coefficients for 1/d13 = q13, 1/d24 = q24 (1/m) and the free basis B (25, m), whose
    bytes key the cache (a trial of the same array and gauge reuses them: ~0.5 ms saved)."""
    B = np.frombuffer(B_bytes).reshape(B_shape)
    m = B_shape[1]
    G0, Gz = _columns_derivative(np.ones(N_FEATURES), (q13, q24))
    Gw = np.tensordot(B.T, Gz, axes=1)  # (m, 6, 13): dG / dw_l
    C = I1_hessian()
    CG0 = C @ G0
    k0 = _pack(0.5 * G0.T @ CG0)
    K1 = np.ascontiguousarray(_pack(np.swapaxes(Gw, 1, 2) @ CG0).T)  # (91, m)
    # Z[(l, a), (l', b)] = (G_l^T C G_l')_ab; H_j[l, l'] = pack over (a, b) of it.
    Gt = np.swapaxes(Gw, 1, 2).reshape(m * N_FEATURES, 6)
    Z = (Gt @ C @ Gt.T).reshape(m, N_FEATURES, m, N_FEATURES).transpose(1, 3, 0, 2)
    H = np.moveaxis(_pack(np.moveaxis(Z, (0, 1), (2, 3))), 2, 0)  # (91, m, m)
    H = np.ascontiguousarray(H[QUADRATIC])
    a0, A1 = G0[1] - G0[3], np.ascontiguousarray((Gw[:, 1] - Gw[:, 3]).T)
    for x in (k0, K1, H, a0, A1):
        x.flags.writeable = False  # shared by every objective built from the cache
    return _UnitCoefficients(k0, K1, H, a0, A1)


# MomentObjective keeps kappa with the QUADRATIC entries first, so that their second-order terms
# are the trailing block of its coordinates a (see MomentObjective).
_ORDER = np.concatenate([QUADRATIC, np.setdiff1d(np.arange(N_PRODUCTS), QUADRATIC)])
_NQ = len(QUADRATIC)
# Coefficient n of a product of two polynomials in t with coefficient rows i, j is the sum over
# i + j = n of their products F_ij: along a curved path (rows 0-4), f's nine coefficients (highest
# power first) are F.ravel() @ this.
_ANTI_SUM_8 = 0.5 * (np.add.outer(np.arange(5), np.arange(5)).ravel()[:, None] == np.arange(8, -1, -1))


class _Point:
    """MomentObjective at one w, shared by derivatives(), acceleration() and along(): the
    coordinates a = [1, w, q(w)], H_j w, f, y = R^T W r (= M a, from the residuals r = R a), the
    gradient and the Gauss-Newton J^T J of the per-sample residuals."""

    __slots__ = ("key", "a", "Hw", "f", "y", "g", "HGN")

    def __init__(self, key, a, Hw, f, y, g, HGN):
        self.key = key  # w.tobytes()
        self.a, self.Hw, self.f, self.y, self.g, self.HGN = a, Hw, f, y, g, HGN


class MomentObjective:
    """f(w) = 0.5 [kappa^T S_c kappa + W (kappa . v_mean - c)^2 + ws^2 a^T P a] / scale, exactly
    the per-sample 0.5 sum_i (u_i^2 (I1_i - c)^2 + ws^2 s_i^2) / scale (ws = 0: plain TI), with
    its exact gradient and Hessian in the free coordinates w (z = z0 + B w).

    The calibrated columns are g_i = G(w) phi_i with G affine in w, so kappa(w) = packed
    0.5 G^T C G is an exact quadratic, k0 + K1 w + 0.5 [w^T H_j w]_j, c(w) = c0 + dc . w and
    ti-sym's B_yx - B_xy = (a0 + A1 w) . phi_i (only the 28 QUADRATIC kappa_j have a Hessian
    H_j). The coefficients for unit feature scales are cached per (d13, d24, B) and scaled per
    data set. Every residual r = [kappa, sqrt(W)(kappa . v - c), s] is therefore linear in the
    coordinates a = [1, w, q], q_j = 0.5 w^T H_j w (na = 1 + m + 28), r = R a, and f = 0.5 r^T W r,
    W = diag(S_c, 1, P). The curvature terms use M = R^T W R (na x na, formed once per data set):
    J^T J = (da/dw)^T M (da/dw), and f along a line w + t d (or a curved path w + t d + t^2 h)
    has the coefficients A_i M A_j of the rows A of a's polynomial in t. f and the gradient (and
    the line's two lowest coefficients) come from r and W r instead: at the minimum they are
    small differences of M's large terms (a^T M a lost 5e-9 of f there; r^T W r keeps 1e-12). At
    this size numpy's per-call overhead, not arithmetic, is what an evaluation costs; none of it
    depends on N (docs/design-notes.md, 'ti-newton's solve phase').
    scale: any positive number (the minimiser is the same); the TI estimators use
    RESIDUAL_SCALE^2 so that f equals their sample-form cost.
    """

    def __init__(self, mom: TIMoments, d13: float, d24: float, z0: np.ndarray, B: np.ndarray,
                 sym_weight: float = 0.0, scale: float = 1.0):
        m = B.shape[1]
        self.m = m
        # The coefficients for unit feature scales depend only on (d13, d24, B): cached. The
        # features' scales sigma multiply entry (a, b) of every 13 x 13 form by sigma_a sigma_b.
        unit = _unit_coefficients(1 / d13, 1 / d24, np.ascontiguousarray(B, dtype=float).tobytes(), B.shape)
        s = (mom.sigma[_IU[0]] * mom.sigma[_IU[1]])[_ORDER]  # (91,)
        k0, K1 = unit.k0[_ORDER] * s, unit.K1[_ORDER] * s[:, None]  # (91,), (91, m)
        Ha = (unit.H * s[:_NQ, None, None]).reshape(_NQ * m, m)
        self._Ha = Ha  # rows (j, l): H_j w is (Ha @ w).reshape(28, m)
        self._Hb = Ha.reshape(_NQ, m * m)
        self.c0, self.dc = float(z0[24] * SCALES[24]), SCALES[24] * B[24]
        S = mom.S_c.take(_ORDER, 0).take(_ORDER, 1) / scale  # (np.ix_ costs 5x more)
        v, sW = mom.v_mean[_ORDER], np.sqrt(mom.W / scale)
        self.ws = float(sym_weight)
        nk = N_PRODUCTS
        self._nr = nr = nk + 1 + (N_FEATURES if self.ws else 0)  # residuals: kappa, r2, s
        self._sW = sW
        if self.ws:
            self.a0 = unit.a0 * mom.sigma
            A1 = unit.A1 * mom.sigma[:, None]  # (13, m)
            self.P = mom.P * (self.ws**2 / scale)
        self._k0, self._K1, self._A1 = k0, K1, (A1 if self.ws else None)
        self._Sv = np.vstack([S, sW * v])  # [S; sW v]: the kappa and r2 rows of W times kappa
        # r = R a, a = [1, w, q]; W = diag(S, 1, P) (nr x nr) and M = R^T W R (made exactly symmetric).
        na = 1 + m + _NQ
        R = np.zeros((nr, na))
        R[:nk, 0], R[:nk, 1:1 + m] = k0, K1
        R[np.arange(_NQ), 1 + m + np.arange(_NQ)] = 1.0
        R[nk] = self._Sv[nk] @ R[:nk]
        R[nk, 0] -= sW * self.c0
        R[nk, 1:1 + m] -= sW * self.dc
        W = np.zeros((nr, nr))
        W[:nk, :nk], W[nk, nk] = S, 1.0
        if self.ws:
            R[nk + 1:, 0], R[nk + 1:, 1:1 + m] = self.a0, A1
            W[nk + 1:, nk + 1:] = self.P
        # M by blocks: R's kappa rows are [k0, K1 | the identity on the QUADRATIC entries], so
        # S R needs only S [k0, K1] (a quarter of the flops of R^T (W R)); then r2's and s's rows.
        X = R[:nk, :1 + m]
        SX = S @ X
        M = np.empty((na, na))
        M[:1 + m, :1 + m] = X.T @ SX
        M[1 + m:, :1 + m] = SX[:_NQ]
        M[:1 + m, 1 + m:] = SX[:_NQ].T
        M[1 + m:, 1 + m:] = S[:_NQ, :_NQ]
        M += np.outer(R[nk], R[nk])
        if self.ws:
            M += R[nk + 1:].T @ (self.P @ R[nk + 1:])
        M = 0.5 * (M + M.T)
        self._R, self._W = R, W
        self._M1 = np.ascontiguousarray(M[1:, 1:])  # acting on [w-part, q-part]
        self._M1w = np.ascontiguousarray(M[1:, 1:1 + m])
        self._M1q = np.ascontiguousarray(M[1:, 1 + m:])
        self._a0 = np.zeros(na)
        self._a0[0] = 1.0
        self._at: _Point | None = None
        self._res = None  # (w.tobytes(), r, J) of the last residuals(w)
        self._residual_form = None  # residuals()' tables, made at its first call
        self._dir = None  # (d.tobytes(), H_j d (28, m), 0.5 d^T H_j d (28,)) of the last step direction

    def value(self, w) -> float:
        return self._point(w).f

    def _point(self, w) -> _Point:
        w = np.asarray(w, dtype=float)
        key = w.tobytes()
        if self._at is not None and self._at.key == key:
            return self._at
        m = self.m
        # ndarray.dot, not @: the same BLAS calls, ~0.3 us less overhead each (13 a point)
        Hw = self._Ha.dot(w).reshape(_NQ, m)
        a = self._a0.copy()
        a[1:1 + m] = w
        a[1 + m:] = Hw.dot(0.5 * w)
        r = self._R.dot(a)
        Wr = self._W.dot(r)
        y = Wr.dot(self._R)  # R^T W r: d f / d a
        g = y[1 + m:].dot(Hw)
        g += y[1:1 + m]
        MJ = self._M1q.dot(Hw)  # M (da/dw) without its first row
        MJ += self._M1w
        HGN = Hw.T.dot(MJ[m:])
        HGN += MJ[:m]
        self._at = _Point(key, a, Hw, 0.5 * float(r.dot(Wr)), y, g, HGN)
        return self._at

    def derivatives(self, w, gauss_newton: bool = False):
        """(f, gradient (m,), Hessian (m, m)); gauss_newton: J^T J of the per-sample residuals
        instead of the exact Hessian (its eigenvalues are the squared singular values of the
        per-sample Jacobian: the identifiability)."""
        p = self._point(w)
        if gauss_newton:
            H = p.HGN.copy()
        else:  # + sum_j (d f / d q_j) H_j
            H = (p.y[1 + self.m:] @ self._Hb).reshape(self.m, self.m)
            H += p.HGN
        return p.f, p.g.copy(), H

    def residuals(self, w) -> tuple[np.ndarray, np.ndarray]:
        """r = [kappa, r2, s] (nr,) and its Jacobian (nr, m) at w, in the objective's order
        (QUADRATIC kappa first): f = 0.5 r^T diag(S_c, 1, P) r / scale."""
        w = np.asarray(w, dtype=float)
        key = w.tobytes()
        if self._res is not None and self._res[0] == key:
            return self._res[1:]
        if self._residual_form is None:
            self._residual_form = self._residual_tables()
        lin, r0, J0, Jr2, Svq = self._residual_form
        nk, nq = N_PRODUCTS, _NQ * self.m
        x = lin @ w  # [H_j w rows, K1 w, dc . w, A1 w]
        Hw = x[:nq].reshape(_NQ, self.m)
        r = x[nq:] + r0
        r[:_NQ] += 0.5 * (Hw @ w)
        r[nk] = (self._Sv @ r[:nk])[nk] - self._sW * r[nk]  # r2
        J = J0.copy()
        J[:_NQ] += Hw
        J[nk] = Jr2 + (Svq @ Hw)[nk]  # the r2 row
        self._res = (key, r, J)
        return r, J

    def _residual_tables(self):
        """residuals()' tables: [Ha; K1; dc; A1], which one product with w turns into every
        linear piece, r at w = 0 (its r2 slot holding c until r2 replaces it), J at w = 0 but
        for the H_j w terms, the r2 row of J there, and [S; sW v]'s QUADRATIC columns."""
        m, nk, nr, sW = self.m, N_PRODUCTS, self._nr, self._sW
        J0 = np.empty((nr, m))
        J0[:nk] = self._K1
        Jr2 = (self._Sv @ self._K1)[nk] - sW * self.dc  # sW (v . J - dc)
        J0[nk] = Jr2
        rows = [self._Ha, self._K1, self.dc[None, :]]
        if self.ws:
            rows.append(self._A1)
            J0[nk + 1:] = self._A1
        r0 = np.concatenate([self._k0, [self.c0]] + ([self.a0] if self.ws else []))
        return (np.ascontiguousarray(np.vstack(rows)), r0, J0, Jr2, np.ascontiguousarray(self._Sv[:, :_NQ]))

    def _direction(self, d):
        """H_j d (28, m) and b = 0.5 d^T H_j d (28,): q(w + t d) = q + t (H_j w) . d + t^2 b."""
        d = np.asarray(d, dtype=float)
        key = d.tobytes()
        if self._dir is None or self._dir[0] != key:
            Hd = self._Ha.dot(d).reshape(_NQ, self.m)
            self._dir = (key, Hd, Hd.dot(0.5 * d))
        return self._dir[1:]

    def acceleration(self, w, d):
        """The geodesic acceleration (Transtrum & Sethna 2012) of the step d at w: acc with
        J^T J acc = -J^T r''(d, d), r the per-sample residuals, so that along w + t d + t^2/2 acc
        they change linearly to second order in t: the path bends with a curved valley instead
        of leaving it along its tangent. Here r'' = R [0, 0, 2 b] (q's second derivative; c and
        ti-sym's s are linear in w). None when J^T J is not positive definite."""
        p = self._point(w)
        b = self._direction(d)[1]
        Mb = self._M1q @ b  # M [0, 0, b] without its first row
        rhs = 2.0 * (Mb[:self.m] + Mb[self.m:] @ p.Hw)  # J^T W r''(d, d)
        U, info = lapack.dpotrf(p.HGN, lower=0, clean=0)
        if info != 0:
            return None
        return -lapack.dpotrs(U, rhs, lower=0)[0]

    def along(self, w, d, acc=None):
        """f along the line w + t d as a quartic in t, (c4, c3, c2, c1, c0); with acc, along the
        path w + t d + t^2/2 acc, a polynomial of degree 8 (c8, ..., c0).

        a is a polynomial in t along the path: its coefficient rows are A_0 = a, A_1 = (da/dw) d,
        A_2 = (da/dw) h + [0, 0, b] and, for h = acc / 2, the t^3 and t^4 terms of q,
        [0, 0, (H_j d) . h] and [0, 0, 0.5 h^T H_j h]. Then f(t) = 0.5 sum_ij F_ij t^(i+j),
        F_ij = A_i . M A_j, with F_0j = A_j . y and F_00 = 2 f from the residuals (A_i have no
        constant entry, so M's first row and column are not needed).
        """
        p = self._point(w)
        Hd, b = self._direction(d)
        m = self.m
        A = np.zeros((2 if acc is None else 4, m + _NQ))  # A_1, A_2, ... without their (zero) first entry
        A[0, :m] = d
        np.matmul(p.Hw, d, out=A[0, m:])
        A[1, m:] = b
        if acc is None:  # the quartic, from F_01, F_02 and the 2 x 2 F_ij, i, j >= 1
            f01, f02 = A.dot(p.y[1:]).tolist()
            (f11, f12), (f21, f22) = A.dot(self._M1).dot(A.T).tolist()
            return 0.5 * f22, 0.5 * (f12 + f21), 0.5 * f11 + f02, f01, p.f
        h = 0.5 * np.asarray(acc, dtype=float)
        A[1, :m] = h
        A[1, m:] += p.Hw @ h
        np.matmul(Hd, h, out=A[2, m:])
        np.matmul((self._Ha @ h).reshape(_NQ, m), 0.5 * h, out=A[3, m:])
        n = 5
        F = np.empty((n, n))
        F[0, 0] = 2.0 * p.f
        F[0, 1:] = F[1:, 0] = A @ p.y[1:]
        F[1:, 1:] = A @ (self._M1 @ A.T)
        return tuple((F.ravel() @ _ANTI_SUM_8).tolist())


class MomentResiduals:
    """ti-casadi's moment-form pseudo-residuals (nlp_functions) in numpy, for least-squares
    solvers: rho(w) = [L kappa, sqrt(W) (kappa . v_mean - c)] / sqrt(scale) (92,), L =
    TIMoments.factor() (L^T L = S_c), and their exact Jacobian (92, m). 0.5 |rho|^2 equals
    MomentObjective.value(w), hence the per-sample cost 0.5 sum_i r_i^2 / scale, for any N.
    The interface of ti_model.NumpyResidual (z, residual, jacobian, nfev, njev, B); plain TI
    only (no ti-sym weight)."""

    def __init__(self, mom: TIMoments, d13: float, d24: float, z0: np.ndarray, B: np.ndarray, scale: float = 1.0):
        self.objective = MomentObjective(mom, d13, d24, z0, B, scale=scale)
        self._L = np.ascontiguousarray(mom.factor()[:, _ORDER]) / np.sqrt(scale)  # acts on kappa in our order
        self.z0, self.B = np.asarray(z0, dtype=float), B
        self.nfev = self.njev = 0

    z = NumpyResidual.z  # z0 + B w

    def residual(self, w) -> np.ndarray:
        self.nfev += 1
        r = self.objective.residuals(w)[0]
        return np.append(self._L @ r[:N_PRODUCTS], r[N_PRODUCTS])

    def jacobian(self, w) -> np.ndarray:
        self.njev += 1
        J = self.objective.residuals(w)[1]
        return np.vstack([self._L @ J[:N_PRODUCTS], J[N_PRODUCTS]])
