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
from scipy.linalg import blas

from .ti_model import N_UNKNOWNS, RESIDUAL_SCALE, SCALES, _I1_of_columns, to_physical

N_FEATURES = 13
_IU = np.triu_indices(N_FEATURES)  # the 91 pairs a <= b
N_PRODUCTS = len(_IU[0])
CHUNK = 100_000  # samples per block while accumulating S_c (bounds memory to ~75 MB)


@dataclass(frozen=True)
class TIMoments:
    """Sufficient statistics of one data set for the TI objective about the start point z0."""

    S_c: np.ndarray  # (91, 91)
    v_mean: np.ndarray  # (91,)
    n: int
    sigma: np.ndarray  # (13,) RMS of each feature (nT, or 1 for the constant)

    def factor(self) -> np.ndarray:
        """L (91, 91) with L^T L = S_c, so kappa^T S_c kappa = ||L kappa||^2."""
        lam, U = np.linalg.eigh(self.S_c)
        return np.sqrt(np.clip(lam, 0, None))[:, None] * U.T


def _features(measurements: np.ndarray, z0: np.ndarray) -> np.ndarray:
    cal, _ = to_physical(z0)
    m = measurements
    e13 = m[:, 0] - m[:, 2] @ cal.T13.T - cal.E13
    e24 = m[:, 1] - m[:, 3] @ cal.T24.T - cal.E24
    return np.hstack([e13, m[:, 2], e24, m[:, 3], np.ones((m.shape[0], 1))])


def moments(measurements: np.ndarray, z0: np.ndarray) -> TIMoments:
    """S_c, v_mean and N for readings (N, 4, 3) nT about the internal start vector z0.

    One pass over blocks of CHUNK samples (bounded memory). The cross products are taken about
    the first block's mean s, S_c = sum (v - s)(v - s)^T - N (v_mean - s)(v_mean - s)^T, which is
    as accurate as exact centring when s is close to v_mean. The feature scale sigma (RMS of
    each feature) also comes from the first block: any fixed scale gives the same objective.
    """
    n = measurements.shape[0]
    first = _features(measurements[:CHUNK], z0)
    sigma = np.sqrt(np.mean(first**2, axis=0))
    sigma[sigma == 0] = 1.0
    shift = None
    v_sum = np.zeros(N_PRODUCTS)
    S = np.zeros((N_PRODUCTS, N_PRODUCTS), order="F")
    for start in range(0, n, CHUNK):
        phi = (first if start == 0 else _features(measurements[start:start + CHUNK], z0)) / sigma
        V = phi[:, _IU[0]] * phi[:, _IU[1]]
        if shift is None:
            shift = V.mean(axis=0)
        V -= shift
        v_sum += V.sum(axis=0)
        # Symmetric rank-k update: half the flops of V.T @ V; fills the upper triangle.
        S = blas.dsyrk(1.0, V.T, beta=1.0, c=S, trans=0, lower=0, overwrite_c=1)
    S = np.triu(S) + np.triu(S, 1).T
    dv = v_sum / n
    return TIMoments(S - n * np.outer(dv, dv), shift + dv, n, sigma)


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


def kappa_and_c(z, z0, sigma, q):
    """kappa (91): I1_i = kappa . v_i for the scaled products v_i; c (nT^2/m^2)."""
    x = z * ca.DM(SCALES)
    dx = (z - z0) * ca.DM(SCALES)
    dT13 = ca.reshape(dx[0:9], 3, 3).T
    dT24 = ca.reshape(dx[12:21], 3, 3).T
    zero3 = ca.SX.zeros(3, 3) if isinstance(z, ca.SX) else ca.MX.zeros(3, 3)
    eye3 = ca.SX.eye(3) if isinstance(z, ca.SX) else ca.MX.eye(3)
    rows_x = ca.horzcat(eye3, -dT13, zero3, zero3, -dx[9:12]) * q[0]
    rows_y = ca.horzcat(zero3, zero3, eye3, -dT24, -dx[21:24]) * q[1]
    G = ca.mtimes(ca.vertcat(rows_x, rows_y), ca.diag(sigma))  # g = G phi_scaled
    g = ca.SX.sym("g", 6)
    C = ca.DM(ca.evalf(ca.hessian(_I1_of_columns(g[0:3], g[3:6]), g)[0]))
    K = 0.5 * ca.mtimes([G.T, C, G])  # I1 = phi^T K phi
    kappa = ca.vertcat(*[K[a, b] * (1 if a == b else 2) for a, b in zip(*_IU)])
    return kappa, x[24]


def parameters(mom: TIMoments, d13: float, d24: float, z0: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.concatenate([mom.factor().ravel(order="F"), mom.v_mean, [np.sqrt(mom.n)], mom.sigma,
                           [1 / d13, 1 / d24], z0, B.ravel(order="F")])


@lru_cache(maxsize=None)
def jacobian_function(n_free: int) -> ca.Function:
    """J_rho(w, p) (92 x n_free): J_rho^T J_rho equals sum_i grad r_i grad r_i^T of the per-sample
    form exactly, so its singular values are those of the per-sample Jacobian."""
    w, p, _, _, _ = nlp_functions(n_free, "gauss-newton")
    L = ca.reshape(p[:N_PRODUCTS * N_PRODUCTS], N_PRODUCTS, N_PRODUCTS)
    o = N_PRODUCTS * N_PRODUCTS
    v_mean, sqrt_n = p[o:o + N_PRODUCTS], p[o + N_PRODUCTS]
    o += N_PRODUCTS + 1
    sigma, q = p[o:o + N_FEATURES], p[o + N_FEATURES:o + N_FEATURES + 2]
    o += N_FEATURES + 2
    z0, B = p[o:o + N_UNKNOWNS], ca.reshape(p[o + N_UNKNOWNS:], N_UNKNOWNS, n_free)
    kappa, J, c, dc = kappa_function(n_free)[0](w, sigma, q, z0, B)
    J1 = ca.mtimes(L, J) / RESIDUAL_SCALE
    j2 = sqrt_n * (ca.mtimes(J.T, v_mean) - dc) / RESIDUAL_SCALE
    return ca.Function("ti_moment_jac", [w, p], [ca.vertcat(J1, j2.T)], ["w", "p"], ["J"])
