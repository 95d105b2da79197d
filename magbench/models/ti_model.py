"""The TI residual of eq. (19)-(20), written once in CasADi and shared by every TI solver.

Unknowns (25): T13 (9, row-major), E13 (3, nT), T24 (9), E24 (3, nT), c (nT^2/m^2). For one
sample with readings m1..m4 (nT), the calibrated columns are

    dB/dx = (m1 - T13 m3 - E13) / d13,   dB/dy = (m2 - T24 m4 - E24) / d24      (eq. 13-14)

the symmetric, traceless tensor is built from them with B_xy averaged, and the residual is
r = (I1 - c) / RESIDUAL_SCALE. Scaling: the solvers see E in units of E_SCALE nT and c in units
of C_SCALE nT^2/m^2, so that the Jacobian columns are within a few decades of each other.

Gauge. With B_xy averaged, I1 depends on E13_y and E24_x only through E13_y/d13 + E24_x/d24;
the other combination, E13_y/d13 - E24_x/d24 (nT/m), is invisible to TI. The same holds, up to
terms in (m3 - m4), for the rows T13[1, :] and T24[0, :]. We hold these combinations at their
start values by solving in the null space of those rows, z = z0 + B w with Q B = 0 and B
orthonormal (see gauge_rows, free_basis), so that the solution is unique and reproducible; TI
cannot tell how the B_xy calibration splits between the two pairs, and the report says so.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .tensor import RelativeCalibration, gradient_columns

N_UNKNOWNS = 25
E_SCALE = 100.0  # nT per internal unit
C_SCALE = 1.0e4  # nT^2/m^2 per internal unit
RESIDUAL_SCALE = 1.0e4  # nT^2/m^2 per residual unit

# Internal vector z = x_phys / SCALES (elementwise).
SCALES = np.concatenate([np.ones(9), np.full(3, E_SCALE), np.ones(9), np.full(3, E_SCALE), [C_SCALE]])


def to_physical(z) -> tuple[RelativeCalibration, float]:
    x = np.asarray(z, dtype=float) * SCALES
    return RelativeCalibration.from_vector(x[:24]), float(x[24])


def to_internal(cal: RelativeCalibration, c: float) -> np.ndarray:
    return np.concatenate([cal.as_vector(), [c]]) / SCALES


GAUGES = ("bxy-split", "exact")
INITS = ("vmf", "identity")



def gauge_rows(d13: float, d24: float, gauge: str) -> np.ndarray:
    """Rows Q (k, 25) such that Q z holds the gauge combinations fixed during the fit.

    'exact': E13_y/d13 - E24_x/d24 only (nT/m), the one direction I1 cannot see at all.
    'bxy-split': also T13[1, :]/d13 - T24[0, :]/d24, the split between the two pairs of the
    calibration of B_xy. These three enter I1 only through (m3 - m4), which is small next to
    the field, so TI determines them from noise-level effects (flat valleys, several minima).
    """
    if gauge not in GAUGES:
        raise ValueError(f"gauge must be one of {GAUGES}, got {gauge!r}")
    x_rows = []
    pairs = [(10, 21, E_SCALE)] + ([(3 + j, 12 + j, 1.0) for j in range(3)] if gauge == "bxy-split" else [])
    for i13, i24, scale in pairs:
        row = np.zeros(N_UNKNOWNS)
        row[i13] = scale / d13
        row[i24] = -scale / d24
        x_rows.append(row)
    return np.array(x_rows)


@lru_cache(maxsize=32)
def free_basis(d13: float, d24: float, gauge: str) -> np.ndarray:
    """Orthonormal B (25, 25 - k) spanning the directions the fit may move in: Q B = 0.
    Cached (the SVD costs ~0.1 ms a trial) and read-only: every trial of an array shares it."""
    from scipy.linalg import null_space

    B = null_space(gauge_rows(d13, d24, gauge))
    B.flags.writeable = False
    return B


def data_matrix(measurements: np.ndarray) -> np.ndarray:
    """(12, N) column per sample: m1, m2, m3, m4 stacked (nT), the layout the maps expect."""
    return np.ascontiguousarray(measurements.reshape(measurements.shape[0], 12).T)


def _I1_of_columns(gx, gy):
    """I1 (eq. 17) of the symmetric, traceless tensor built from the columns dB/dx, dB/dy."""
    bxx, byy = gx[0], gy[1]
    bzz = -(bxx + byy)
    bxy = 0.5 * (gx[1] + gy[0])
    return bxx * byy + byy * bzz + bzz * bxx - bxy**2 - gx[2] ** 2 - gy[2] ** 2


@lru_cache(maxsize=None)
def I1_hessian() -> np.ndarray:
    """C (6, 6) = d2 I1 / dg2 for g = [dB/dx, dB/dy] (I1 is quadratic in g: I1 = g^T C g / 2)."""
    g = ca.SX.sym("g", 6)
    return np.array(ca.DM(ca.evalf(ca.hessian(_I1_of_columns(g[0:3], g[3:6]), g)[0])))


@lru_cache(maxsize=None)
def sample_functions() -> tuple[ca.Function, ca.Function]:
    """Per-sample SX functions: r(z, m, q) and (r, dr/dz)(z, m, q); q = (1/d13, 1/d24) in 1/m."""
    z = ca.SX.sym("z", N_UNKNOWNS)
    m = ca.SX.sym("m", 12)
    q = ca.SX.sym("q", 2)
    x = z * ca.DM(SCALES)
    T13 = ca.reshape(x[0:9], 3, 3).T  # row-major -> matrix
    E13 = x[9:12]
    T24 = ca.reshape(x[12:21], 3, 3).T
    E24 = x[21:24]
    gx = (m[0:3] - ca.mtimes(T13, m[6:9]) - E13) * q[0]
    gy = (m[3:6] - ca.mtimes(T24, m[9:12]) - E24) * q[1]
    r = (_I1_of_columns(gx, gy) - x[24]) / RESIDUAL_SCALE
    f_r = ca.Function("ti_r", [z, m, q], [r], ["z", "m", "q"], ["r"])
    f_rj = ca.Function("ti_rj", [z, m, q], [r, ca.jacobian(r, z)], ["z", "m", "q"], ["r", "J"])
    return f_r, f_rj


@lru_cache(maxsize=None)
def sample_hessian() -> ca.Function:
    """Per-sample Hessian of 0.5 r^2 in z, (25, 25): J^T J + r d2r/dz2. A reference for tests;
    the solvers use the structured form of curvature_map."""
    f_r, _ = sample_functions()
    z, m, q = ca.SX.sym("z", N_UNKNOWNS), ca.SX.sym("m", 12), ca.SX.sym("q", 2)
    H, _ = ca.hessian(0.5 * f_r(z, m, q) ** 2, z)
    return ca.Function("ti_h", [z, m, q], [H], ["z", "m", "q"], ["H"])


def features(measurements: np.ndarray) -> np.ndarray:
    """(N, 8) = [m3, 1, m4, 1] per sample (nT, 1): the data the curvature term depends on."""
    n = measurements.shape[0]
    one = np.ones((n, 1))
    return np.hstack([measurements[:, 2], one, measurements[:, 3], one])


def curvature_map(d13: float, d24: float) -> np.ndarray:
    """L (625, 64) with vec(sum_i r_i d2r_i/dz2) = L vec(M), M = U^T diag(r) U, U = features.

    r_i = (I1(g_i) - c)/RESIDUAL_SCALE with g_i = (dB/dx, dB/dy) affine in z, so its Hessian is
    B_i^T C B_i / RESIDUAL_SCALE with C = d2 I1/dg2 constant and dg/dz built from [m3, 1] and
    [m4, 1]. Summed over samples it needs only the 8 x 8 weighted moment M: O(N) work with
    BLAS instead of N per-sample 25 x 25 Hessians.
    """
    C = I1_hessian()

    def dgdz(pair: int, comp: int, j: int) -> tuple[int, float]:
        """(index in z, coefficient of feature j) of d g_(pair, comp) / dz."""
        if pair == 0:
            idx = 3 * comp + j if j < 3 else 9 + comp
            return idx, -SCALES[idx] / d13
        idx = 12 + 3 * comp + j if j < 3 else 21 + comp
        return idx, -SCALES[idx] / d24

    L = np.zeros((N_UNKNOWNS, N_UNKNOWNS, 8, 8))
    for k in range(6):
        for kk in range(6):
            if C[k, kk] == 0:
                continue
            P, a = divmod(k, 3)
            Q, b = divmod(kk, 3)
            for j in range(4):
                p_idx, p_coef = dgdz(P, a, j)
                for jj in range(4):
                    q_idx, q_coef = dgdz(Q, b, jj)
                    L[p_idx, q_idx, 4 * P + j, 4 * Q + jj] += C[k, kk] * p_coef * q_coef / RESIDUAL_SCALE
    # Column-major vec on both sides, as casadi's vec/reshape use.
    return L.transpose(1, 0, 3, 2).reshape(N_UNKNOWNS * N_UNKNOWNS, 64)


def pair_least_squares(ref: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Least squares for ref ~ T other + E (eq. 15, one pair in a uniform field); ref, other:
    (N, 3) nT. Returns T, E (nT), the design's rank."""
    X = np.hstack([other, np.ones((other.shape[0], 1))])
    sol, _, rank, _ = np.linalg.lstsq(X, ref, rcond=None)
    return sol[:3].T, sol[3], int(rank)


def start_point(data, init: str, d13: float, d24: float, slopes: bool = False):
    """Internal start vector z0 for init 'vmf' or 'identity' (the gauge is held at z0);
    slopes: also return dI1/dg (N, 6) nT/m per sample at the start calibration (the noise
    weights of ti-sym need it: one pass over the readings instead of two)."""
    if init == "vmf":
        m = data.measurements
        (T13, E13, _), (T24, E24, _) = pair_least_squares(m[:, 0], m[:, 2]), pair_least_squares(m[:, 1], m[:, 3])
        cal = RelativeCalibration(T13, E13, T24, E24)
    elif init == "identity":
        cal = RelativeCalibration.identity()
    else:
        raise ValueError(f"init must be 'vmf' or 'identity', got {init!r}")
    g = np.hstack(gradient_columns(data.measurements, cal, d13, d24))
    dI = g @ I1_hessian()  # I1 = g^T C g / 2 is quadratic: dI1/dg = C g (C symmetric)
    z0 = to_internal(cal, 0.5 * float(np.mean(np.sum(dI * g, axis=1))))
    return (z0, dI) if slopes else z0


class NumpyResidual:
    """r(w) and J(w) as numpy arrays for one data set (SciPy solvers), z = z0 + B w.

    CasADi writes straight into numpy memory through Function.buffer(): converting a DM of
    25 N numbers to numpy costs ~65 ns per number, more than evaluating it.
    """

    def __init__(self, data, d13: float, d24: float, z0: np.ndarray, gauge: str):
        f_r, f_rj = sample_functions()
        n = data.n_samples
        self._n = n
        self.z0 = np.asarray(z0, dtype=float)
        self.B = free_basis(d13, d24, gauge)
        # Inputs and outputs live as long as this object: the buffers point into them.
        self._z = np.zeros(N_UNKNOWNS)
        self._D = np.asfortranarray(data_matrix(data.measurements)).ravel(order="F")
        self._q = np.array([1.0 / d13, 1.0 / d24])
        self._r = np.zeros(n)
        self._J = np.zeros(N_UNKNOWNS * n)
        self._bufs = []
        # Wrap the maps so that z and q enter once, not repeated N times.
        zs, Ds, qs = ca.MX.sym("z", N_UNKNOWNS), ca.MX.sym("D", 12, n), ca.MX.sym("q", 2)
        F_r = ca.Function("ti_r_map", [zs, Ds, qs], [f_r.map(n)(zs, Ds, qs)])
        F_rj = ca.Function("ti_rj_map", [zs, Ds, qs], list(f_rj.map(n)(zs, Ds, qs)))
        for f, outs in ((F_r, (self._r,)), (F_rj, (self._r, self._J))):
            buf, trigger = f.buffer()
            for i, a in enumerate((self._z, self._D, self._q)):
                buf.set_arg(i, memoryview(a))
            for i, a in enumerate(outs):
                buf.set_res(i, memoryview(a))
            self._bufs.append((buf, trigger))
        self.nfev = 0
        self.njev = 0

    def z(self, w) -> np.ndarray:
        return self.z0 + self.B @ w

    def residual(self, w) -> np.ndarray:
        self.nfev += 1
        self._z[:] = self.z(w)
        self._bufs[0][1]()
        return self._r.copy()

    def jacobian(self, w) -> np.ndarray:
        self.njev += 1
        self._z[:] = self.z(w)
        self._bufs[1][1]()
        # The map concatenates the per-sample 1 x 25 rows horizontally.
        return self._J.reshape(self._n, N_UNKNOWNS) @ self.B
