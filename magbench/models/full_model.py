"""The full measurement model of a turned array, with its Jacobians: shared by the CRLB and ml-joint.

Sensor k at body position p_k (m), sample i with body-to-world attitude R_i about the array
centre (world frame ENU):

    m_ki = A_k R_i^T B(R_i p_k) + o_k          (nT)

with the field about the centre as a Taylor series of a source-free field,

    B(r) = b0 + sum_{n=1..order} T_n[r, ..., r] / n!,

T_n the (n+1)-rank tensor of n-th derivatives: fully symmetric and traceless (curl- and
divergence-free), 2n+1 independent numbers (5 for the gradient G, 7 for the second order, 9 for
the third). |b0| = F is known (a scalar channel or the geomagnetic model), so b0 moves only in
its two tangent directions (in rad, times F).

Global unknowns, in this order, for K sensors: A_k row-major (9K), o_k (3K, nT), b0 tangent
(2), the field coefficients (5 + 7 + 9 up to `order`); the paper's cross has K = 4 (36 + 12).
The offsets of these blocks are `layout(K)`. Local unknowns per sample (when the attitudes are
unknown): a body-side rotation increment, R_i -> R_i (I + [phi]x) (3, rad).
"""

from __future__ import annotations

import itertools
import math
from functools import cached_property, lru_cache

import numpy as np
from scipy.linalg import null_space

from . import kernels


class Scratch:
    """Work arrays reused from call to call by name, for the chunked passes of ml-joint: a fresh
    array of a few MB costs its page faults (~1 us per 4 kB page) every time, which was a third
    of a chunk's linearisation (docs/design-notes.md, "Work arrays reused across chunks").

    ``scratch(name, shape)`` is a view of the name's buffer, valid until the next request of that
    name: a caller keeps what it needs by copying. One Scratch per fit (never shared between
    threads); None in the functions below means fresh arrays.
    """

    def __init__(self):
        self._buffers: dict[str, np.ndarray] = {}

    def __call__(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        size = math.prod(shape)
        buf = self._buffers.get(name)
        if buf is None or buf.size < size:
            buf = self._buffers[name] = np.empty(size)
        return buf[:size].reshape(shape)


def work_array(scratch: Scratch | None, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """scratch(name, shape), or a fresh array without a scratch."""
    return np.empty(shape) if scratch is None else scratch(name, shape)


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x (..., 3, 3): [v]x w = v x w."""
    v = np.asarray(v)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


@lru_cache(maxsize=None)
def harmonic_basis(order: int) -> np.ndarray:
    """(2 order + 3, 3, ..., 3): an orthonormal basis of the fully symmetric, traceless tensors of
    rank order + 1, the order-th derivatives of a source-free field (order 1: the gradient)."""
    rank = order + 1
    units = []
    for idx in itertools.combinations_with_replacement(range(3), rank):
        T = np.zeros((3,) * rank)
        for p in set(itertools.permutations(idx)):
            T[p] = 1.0
        units.append(T.ravel())
    U = np.array(units).T  # (3^rank, n_sym)
    # Trace over the first pair (full symmetry makes every pair's trace the same).
    trace = np.array([np.einsum("ii...->...", u.reshape((3,) * rank)).ravel() for u in U.T]).T
    coeffs = null_space(trace)
    q, _ = np.linalg.qr(U @ coeffs)
    return np.ascontiguousarray(q.T.reshape((-1,) + (3,) * rank))


def n_field(order: int) -> int:
    return 2 + sum(2 * n + 3 for n in range(1, order + 1))


def n_global(order: int, K: int = 4) -> int:
    """The global unknowns of K sensors and a field of this order: 12 K + n_field(order)."""
    return 12 * K + n_field(order)


def layout(K: int) -> tuple[int, int]:
    """(start of the o_k block, start of the field block) in the global vector: (9K, 12K)."""
    return 9 * K, 12 * K


def tangent(b0: np.ndarray) -> np.ndarray:
    """(2, 3): b0's tangent directions, nT per rad (|b0| times two orthonormal vectors normal to
    b0). Closed form: the axis least aligned with b0, made normal to it, and b0 x that (scipy's
    null_space cost 0.3 ms a call, ~26 calls an ml-joint fit)."""
    F = float(np.linalg.norm(b0))
    b = b0 / F
    e = np.zeros(3)
    e[int(np.argmin(np.abs(b)))] = 1.0
    t1 = e - (e @ b) * b
    t1 /= np.linalg.norm(t1)
    t2 = [b[1] * t1[2] - b[2] * t1[1], b[2] * t1[0] - b[0] * t1[2], b[0] * t1[1] - b[1] * t1[0]]  # b x t1
    return np.array([t1, t2]) * F  # (np.cross, the same products, was half the call's 0.1 ms)


def field_tensors(coeffs: np.ndarray, order: int) -> list[np.ndarray]:
    """The T_n (n = 1..order) from their basis coefficients (the field part after b0's two)."""
    out, at = [], 0
    for n in range(1, order + 1):
        basis = harmonic_basis(n)
        out.append(np.tensordot(coeffs[at:at + len(basis)], basis, axes=1))
        at += len(basis)
    return out


def project_tensors(tensors: list[np.ndarray]) -> np.ndarray:
    """Basis coefficients of [T_1, ..., T_order] (each projected onto its source-free part)."""
    return np.concatenate([np.tensordot(harmonic_basis(n), T, axes=T.ndim)
                           for n, T in enumerate(tensors, start=1)])


def rotate_field(b0: np.ndarray, coeffs: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The field turned by the rotation Q (3, 3), B'(r) = Q B(Q^T r): (Q b0 (nT), the basis
    coefficients of every T_n with Q on each of its indices). The source-free tensors of each
    degree are closed under rotation, so this is exact. With every attitude turned too
    (R_i -> Q R_i) no reading changes: the world frame's gauge."""
    order = _order_of(len(coeffs))
    turned = []
    for T in field_tensors(coeffs, order):
        for axis in range(T.ndim):  # Q on index `axis`, moved back into place
            T = np.moveaxis(np.tensordot(Q, T, axes=([1], [axis])), 0, axis)
        turned.append(T)
    return Q @ b0, (project_tensors(turned) if turned else np.zeros(0))


@lru_cache(maxsize=None)
def _monomials(order: int):
    """The monomials of degree 0..order in (x, y, z) (the distinct entries of r x r x ... ):
    per degree n, (parent, axis) index tuples such that monomial j of degree n is monomial
    parent[j] of degree n - 1 times r[axis[j]], and the (3^n, n_mono) 0/1 matrix that sums the
    entries of the flattened tensor power r^(x n) belonging to each monomial."""
    out = []
    for n in range(order + 1):
        monos = list(itertools.combinations_with_replacement(range(3), n))
        prev = {m: j for j, m in enumerate(itertools.combinations_with_replacement(range(3), max(n - 1, 0)))}
        parent = tuple(prev[m[:-1]] for m in monos) if n else ()
        axis = tuple(m[-1] for m in monos) if n else ()
        index = {m: j for j, m in enumerate(monos)}
        fold = np.zeros((3**n, len(monos)))
        for flat, idx in enumerate(itertools.product(range(3), repeat=n)):
            fold[flat, index[tuple(sorted(idx))]] = 1.0
        out.append((parent, axis, fold))
    return out


@lru_cache(maxsize=None)
def _design_matrices(order: int):
    """The field's Taylor terms as matrix products on the monomials of r (10 of degree 3
    instead of the 27 entries of r x r x r), all orders at once:

    D (1 + n_mono(1..order), 3 (2 + nf)): [1, monomials] @ D gives, per world component i, the
    columns (2 tangent numbers, then the nf basis functions) of dB_i / d(b0 tangent, coeffs);
    its first row (the constant monomial) is where the tangent columns go (zero here, set per
    b0). G (nf, 9, n_mono(0..order - 1)): the gradient dB_i/dr_j of basis function f on the
    monomials of degree < order.
    """
    monos = _monomials(order)
    sizes = [fold.shape[1] for _, _, fold in monos]  # monomials per degree
    start = np.concatenate([[0], np.cumsum(sizes)])
    nf = n_field(order) - 2
    D = np.zeros((start[-1], 3, 2 + nf))
    G = np.zeros((nf, 9, start[-2]))
    at = 0
    for n in range(1, order + 1):
        b = harmonic_basis(n)
        nb = len(b)
        Bn = b.reshape(nb, 3, 3**n) / math.factorial(n)  # B_i = sum_f c_f Bn[f, i] . r^(x n)
        D[start[n]:start[n + 1], :, 2 + at:2 + at + nb] = np.einsum("fit,tm->mif", Bn, monos[n][2])
        G[at:at + nb, :, start[n - 1]:start[n]] = (b.reshape(nb, 9, 3 ** (n - 1)) @ monos[n - 1][2]
                                                   / math.factorial(n - 1))
        at += nb
    return D.reshape(start[-1], -1), G


@lru_cache(maxsize=None)
def _design_blocks(order: int):
    """D's nonzero blocks (_design_matrices): per degree n, (monomial rows, field columns, the
    contiguous block (n_mono(n), 3 x (2 n + 3))); a third of D's products (design-notes, issue 30)."""
    D = _design_matrices(order)[0]
    D3 = D.reshape(len(D), 3, -1)
    out, row, col = [], 1, 2
    for n in range(1, order + 1):
        rows, cols = (row, row + (n + 1) * (n + 2) // 2), (col, col + 2 * n + 3)
        block = D3[rows[0]:rows[1], :, cols[0]:cols[1]]
        out.append((rows, cols, np.ascontiguousarray(block).reshape(len(block), -1)))
        row, col = rows[1], cols[1]
    rest = D3.copy()
    for (r0, r1), (c0, c1), _ in out:
        rest[r0:r1, :, c0:c1] = 0.0
    if rest[:, :, 2:].any():
        raise RuntimeError("the field design is not block-diagonal by degree")
    return tuple(out)


ORDER_RTOL = 1e-6  # the field design's singular values below this x the largest count as zero


def field_design(R, P, order: int) -> np.ndarray:
    """(3 n K, 3 + nf): the world field B(R_i p_k) as a linear function of b0 (all three
    components, nT) and the order's basis coefficients, one row per sample, sensor and world
    component; R (n, 3, 3) body-to-world attitudes, P (K, 3) m."""
    nf = n_field(order) - 2
    M = _monomial_rows(R, P, order).T  # (n K, 1 + n_mono)
    D = _design_matrices(order)[0]
    coef = M[:, 1:] @ D[1:].reshape(-1, 3 * (2 + nf))  # (n K, 3 (2 + nf))
    cols = np.concatenate([np.broadcast_to(np.eye(3), (len(M), 3, 3)), coef.reshape(-1, 3, 2 + nf)[:, :, 2:]],
                          axis=2)
    return cols.reshape(-1, 3 + nf)


def resolvable_order(R, P, max_order: int) -> int:
    """The highest Taylor order n <= max_order whose field the sensors' world positions
    R_i p_k resolve: field_design(R, P, n) (b0 and every coefficient to order n, at the places
    the sensors visit over the samples) of full column rank, its column-scaled singular values
    above ORDER_RTOL x the largest (0 if not even b0's). A necessary condition (the A_k could
    still absorb a field term; the fit's identifiability reports the rank of the whole model).
    Positions are scaled to unit radius first, so the rule does not depend on the array's size."""
    P = np.asarray(P, dtype=float)
    scale = float(np.max(np.linalg.norm(P, axis=1))) or 1.0
    for order in range(max_order, 0, -1):
        X = field_design(R, P / scale, order)
        X = X / np.maximum(np.linalg.norm(X, axis=0), 1e-300)
        ev = np.linalg.eigvalsh(X.T @ X)
        if ev[0] > (ORDER_RTOL**2) * ev[-1]:
            return order
    return 0


def centre_gradient(coeffs, R) -> np.ndarray:
    """The body-frame gradient at the array centre R_i^T T_1 R_i (n, 3, 3) nT/m."""
    T1 = np.tensordot(coeffs[:5], harmonic_basis(1), axes=1) if len(coeffs) else np.zeros((3, 3))
    return np.swapaxes(R, 1, 2) @ T1 @ R


def evaluate(A, o, b0, coeffs, R, P, *, local: bool, jacobians: bool = True, scratch: Scratch | None = None):
    """Model readings and Jacobians for samples with attitudes R (n, 3, 3).

    A (K, 3, 3), o (K, 3) nT, b0 (3,) nT, coeffs: the field's basis coefficients (after b0's
    two tangent numbers), P (K, 3) m. Returns m (n, 3K) nT, Jg (n, 3K, n_global) and Jl
    (n, 3K, 3) or None. Jg is dense; evaluate_pieces gives its nonzero blocks (what ml-joint's
    normal equations use).
    """
    n, K = len(R), len(P)
    m, u, F, L = evaluate_pieces(A, o, b0, coeffs, R, P, local=local, jacobians=jacobians, scratch=scratch)
    if not jacobians:
        return m.reshape(n, 3 * K), None, None
    io, fld = layout(K)
    Jg = np.zeros((n, K, 3, fld + F.shape[3]))
    for k in range(K):
        for a in range(3):  # d m_k[a] / d A_k[a, b] = u_k[b]
            Jg[:, k, a, 9 * k + 3 * a:9 * k + 3 * a + 3] = u[:, k]
        Jg[:, k, :, io + 3 * k:io + 3 + 3 * k] = np.eye(3)
    Jg[..., fld:] = F
    Jl = None if L is None else L.reshape(n, 3 * K, 3)
    return m.reshape(n, 3 * K), Jg.reshape(n, 3 * K, Jg.shape[3]), Jl


def evaluate_pieces(A, o, b0, coeffs, R, P, *, local: bool, jacobians: bool = True, field: bool = True,
                    scratch: Scratch | None = None):
    """The model and the nonzero blocks of its Jacobian, per sample i and sensor k:

    m (n, K, 3) nT; u (n, K, 3) nT, the body-frame field R_i^T B(R_i p_k), which is
    d m_k[a] / d A_k[a, :] (the o_k columns are the identity); F (n, K, 3, 2 + nf), the field
    columns d m_k / d(b0 tangent, coeffs); L (n, K, 3, 3), d m_k / d(attitude increment), or
    None unless local. F and L are None without jacobians; F is None without field (the attitude
    Jacobian alone costs a third of a linearisation's pieces). With a scratch, F and L are its
    work arrays (overwritten by the next call).
    """
    order = _order_of(len(coeffs))
    n, K = len(R), len(P)
    nf = len(coeffs)
    D, G = _design_matrices(order)
    M = _monomial_rows(R, P, order, scratch).T
    B = b0 + M[:, 1:] @ (D[1:].reshape(-1, 3, 2 + nf)[:, :, 2:] @ coeffs)  # (2x faster than from design)
    if jacobians and field:  # world dB / d(b0 tangent, coeffs): the constant monomial carries b0's tangent
        design = work_array(scratch, "design", (n * K, 3, 2 + nf))
        design[:, :, :2] = tangent(b0).T
        for (m0, m1), (c0, c1), Dn in _design_blocks(order):  # degree n's monomials -> order n's columns
            block = np.matmul(M[:, m0:m1], Dn, out=work_array(scratch, "design block", (n * K, Dn.shape[1])))
            design[:, :, c0:c1] = block.reshape(n * K, 3, c1 - c0)
    B = B.reshape(n, K, 3)
    u = B @ R  # body-frame field at each sensor, R^T B as rows (n, K, 3)
    m = np.empty((n, K, 3))
    for k in range(K):  # A_k u_k, one GEMM per sensor (5x faster than the batched product)
        np.matmul(u[:, k], A[k].T, out=m[:, k])
    m += o
    if not jacobians:
        return m, u, None, None
    F = L = None
    if field:
        # A_k R_i^T (n, K, 3, 3) as one matrix product, (A_k R_i^T)[a, w] = sum_b A_k[a, b] R_i[w, b],
        # made contiguous: the batched products below were 10x slower on the transposed view.
        AR = np.matmul(A.reshape(3 * K, 3), R.reshape(3 * n, 3).T, out=work_array(scratch, "AR^T", (3 * K, 3 * n)))
        AR = _copy(AR.reshape(K, 3, n, 3).transpose(2, 0, 1, 3), scratch, "AR")
        F = np.matmul(AR, design.reshape(n, K, 3, 2 + nf),  # field columns A_k R_i^T dB/d(b0 tangent, coeffs)
                      out=work_array(scratch, "F", (n, K, 3, 2 + nf)))
    if local:  # the gradient at the sensors enters only the attitude Jacobian
        grad = np.matmul(M[:, :G.shape[2]], np.tensordot(coeffs, G, axes=1).T,  # (nK, 9), world
                         out=work_array(scratch, "grad", (n * K, 9)))
        L = _attitude_jacobian(A, u, grad.reshape(n, K, 3, 3), R, P, scratch)
    return m, u, F, L


def _mm3(X, Y, out, tmp):
    """out[a, c] = sum_b X[a, b] Y[b, c] for stacks of 3 x 3 matrices stored component-first
    (X[a, b] an array over the samples, or broadcast to them): 27 products of contiguous
    arrays, 4-7x faster than numpy's batched matmul of (..., 3, 3) (design-notes, issue 30)."""
    for a in range(3):
        for c in range(3):
            o = out[a, c]
            np.multiply(X[a][0], Y[0][c], out=o)
            np.multiply(X[a][1], Y[1][c], out=tmp)
            o += tmp
            np.multiply(X[a][2], Y[2][c], out=tmp)
            o += tmp
    return out


def _copy(x, scratch, name):
    """x as a contiguous array (a work array of the scratch's, or fresh)."""
    out = work_array(scratch, name, x.shape)
    np.copyto(out, x)
    return out


def _attitude_jacobian(A, u, grad, R, P, scratch=None):
    """L (n, K, 3, 3) = A_k ([u_k]x - R_i^T grad_ik R_i [p_k]x), d m_k / d(attitude increment),
    from u (n, K, 3) and the world gradient at the sensors grad (n, K, 3, 3); computed on
    component-first copies (3, 3, K, n) (_mm3)."""
    n, K = len(R), len(P)
    gS = _copy(grad.transpose(2, 3, 1, 0), scratch, "gS")  # [w, v, k, i]
    RS = np.ascontiguousarray(R.transpose(1, 2, 0))  # [w, b, i]
    uS = np.ascontiguousarray(u.transpose(2, 1, 0))  # [b, k, i]
    tmp = np.empty((K, n))
    T = _mm3(gS, RS, work_array(scratch, "T", (3, 3, K, n)), tmp)  # grad R
    Gb = _mm3(RS.transpose(1, 0, 2), T, gS, tmp)  # R^T grad R (body frame), into gS's memory
    p = [P[:, j, None] for j in range(3)]  # (K, 1) each
    X = T  # [u]x - Gb [p]x, row a of Gb [p]x being Gb[a] x p
    for a in range(3):
        g0, g1, g2 = Gb[a]
        np.multiply(g1, p[2], out=X[a, 0])
        X[a, 0] -= g2 * p[1]
        np.multiply(g2, p[0], out=X[a, 1])
        X[a, 1] -= g0 * p[2]
        np.multiply(g0, p[1], out=X[a, 2])
        X[a, 2] -= g1 * p[0]
        np.negative(X[a], out=X[a])
    X[0, 1] -= uS[2]
    X[0, 2] += uS[1]
    X[1, 0] += uS[2]
    X[1, 2] -= uS[0]
    X[2, 0] -= uS[1]
    X[2, 1] += uS[0]
    AS = A.transpose(1, 2, 0)[..., None]  # [a, b, k, 1]
    LS = _mm3(AS, X, work_array(scratch, "L components", (3, 3, K, n)), tmp)
    return _copy(LS.transpose(3, 2, 0, 1), scratch, "L")


def _monomial_rows(R, P, order: int, scratch: Scratch | None = None) -> np.ndarray:
    """[1, the monomials of the sensors' world offsets R_i p_k of degree 1..order] as rows
    (1 + n_mono, n K), degree by degree, one row at a time (contiguous; 20x faster than
    gathering columns)."""
    n, K = len(R), len(P)
    # [axis, (i, k)] m; R_i p_k as one GEMM (the batched product of (n, 3, 3) by (3, K) took 3x as long)
    rT = np.ascontiguousarray((R.reshape(3 * n, 3) @ P.T).reshape(n, 3, K).transpose(1, 0, 2).reshape(3, n * K))
    MT = work_array(scratch, "monomials", (_design_matrices(order)[0].shape[0], n * K))
    MT[0] = 1.0
    prev, at = 0, 1
    for parent, axis, _ in _monomials(order)[1:]:
        for j, (p, a) in enumerate(zip(parent, axis, strict=True)):
            np.multiply(MT[prev + p], rT[a], out=MT[at + j])
        prev, at = at, at + len(parent)
    return MT


def global_product(A, b0, n_coeffs: int, R, P, u, dg, scratch: Scratch | None = None, lib=None) -> np.ndarray:
    """Jg dg (n, K, 3) nT, the readings' change along a step dg of the globals, without the
    Jacobian: dA_k u_k + do_k + A_k R_i^T dB(R_i p_k), dB the field of b0's tangent step and
    the coefficient step (the model is linear in both). u (n, K, 3) from evaluate_pieces; lib:
    the compiled kernel (Fused), or None for numpy."""
    K = len(P)
    io, fld = layout(K)
    db0 = tangent(b0).T @ dg[fld:fld + 2]
    dc = dg[fld + 2:fld + 2 + n_coeffs]
    if lib is not None:
        out = Fused(lib, db0, dc).readings(A, np.zeros((K, 3)), R, P)
    else:
        out = evaluate_pieces(A, np.zeros((K, 3)), db0, dc, R, P, local=False, jacobians=False, scratch=scratch)[0]
    dA = dg[:io].reshape(K, 3, 3)
    for k in range(K):  # one GEMM per sensor (as in evaluate_pieces)
        out[:, k] += u[:, k] @ dA[k].T
    out += dg[io:fld].reshape(K, 3)
    return out


def transpose_readings(A, b0, n_coeffs: int, R, P, u, w, scratch: Scratch | None = None, lib=None) -> np.ndarray:
    """Jg^T w (n_global,) for readings-shaped w (n, K, 3) nT, without the Jacobian: the field
    columns as D^T (M^T v), v_ik = R_i A_k^T w_ik the readings pulled back to the world frame
    (a GEMM over the monomials instead of the (n, K, 3, n_field) blocks). lib: the compiled
    kernel (fm_transpose), or None for numpy."""
    n, K, _ = w.shape
    order = _order_of(n_coeffs)
    D = _design_matrices(order)[0]
    io, fld = layout(K)
    g = np.empty(fld + 2 + n_coeffs)
    if lib is not None:
        MV = np.empty((len(D), 3))
        gA, go = g[:io], g[io:fld]
        A, R, P, u, w = kernels.checked(A=(A, (K, 3, 3)), R=(R, (n, 3, 3)), P=(P, (K, 3)), u=(u, (n, K, 3)),
                                        w=(w, (n, K, 3)))
        kernels.call(lib, "fm_transpose", n, K, len(D), *_kernel_tables(order)[:2], A, R, P, u, w, gA, go, MV)
    else:
        for k in range(K):
            g[9 * k:9 * k + 9] = (w[:, k].T @ u[:, k]).ravel()
            g[io + 3 * k:io + 3 + 3 * k] = w[:, k].sum(axis=0)
        wb = np.stack([w[:, k] @ A[k] for k in range(K)], axis=1)  # A_k^T w: body frame (n, K, 3)
        v = (wb @ np.swapaxes(R, 1, 2)).reshape(n * K, 3)  # R_i A_k^T w, world
        MV = _monomial_rows(R, P, order, scratch) @ v  # (1 + n_mono, 3)
    g[fld:fld + 2] = tangent(b0) @ MV[0]
    g[fld + 2:] = np.einsum("mi,mif->f", MV[1:], D[1:].reshape(-1, 3, 2 + n_coeffs)[:, :, 2:])
    return g


def normal_equations(u, F, L, r, out=None, scratch: Scratch | None = None):
    """J^T J and J^T r of the globals, and the attitude blocks, from evaluate_pieces' blocks and
    the residuals r (n, K, 3) nT, without forming the dense Jacobian (n, 3K, n_global):

    Hgg (ng, ng), gg (ng,); with L: Hll (n, 3, 3), Hlg (n, 3, ng), gl (n, 3) (else None),
    written into out = (Hll, Hlg, gl) when given (slices of arrays for all samples).
    Equal to Jg^T Jg etc. of evaluate's dense Jacobians (a test checks it). At N = 1080: 2.3 ms,
    against ~4 ms for the products of the dense Jacobian and ~2 ms to assemble its 7 MB.
    """
    n, K, _, nF = F.shape
    io0, f0 = layout(K)
    ng = f0 + nF
    H = np.zeros((ng, ng))
    g = np.empty(ng)
    g[f0:] = 0.0
    fld = slice(f0, ng)
    # Per sensor, the rows [u_b (3), 1, r_a (3)] over the samples times themselves and times the
    # field columns: U, the sums, J^T r of A_k and o_k, and u^T F, sum F, r^T F in two GEMMs
    # (one pass over F instead of three; design-notes, issue 30).
    ue = work_array(scratch, "ue", (K, 7, n))
    ue[:, :3] = u.transpose(1, 2, 0)
    ue[:, 3] = 1.0
    ue[:, 4:] = r.transpose(1, 2, 0)
    for k in range(K):
        Y = ue[k] @ ue[k].T
        X = (ue[k] @ F[:, k].reshape(n, 3 * nF)).reshape(7, 3, nF)
        U, su, UF, sF = Y[:3, :3], Y[:3, 3], X[:3], X[3]  # UF[b, a, f] = sum_i u_b F_af
        g[9 * k:9 * k + 9] = Y[4:, :3].ravel()  # [a, b] = sum_i r_a u_b: row-major A_k
        g[io0 + 3 * k:io0 + 3 + 3 * k] = Y[4:, 3]
        g[f0:] += np.einsum("aaf->f", X[4:])
        for a in range(3):
            ia, io = slice(9 * k + 3 * a, 9 * k + 3 * a + 3), io0 + 3 * k + a
            H[ia, ia] = U
            H[ia, io] = H[io, ia] = su
            H[ia, fld] = UF[:, a]
            H[fld, ia] = UF[:, a].T
        io = slice(io0 + 3 * k, io0 + 3 + 3 * k)
        H[io, io] = n * np.eye(3)
        H[io, fld] = sF
        H[fld, io] = sF.T
    Ff = F.reshape(-1, nF)
    H[fld, fld] = Ff.T @ Ff
    if L is None:
        return H, g, None, None, None
    Hll, Hlg, gl = out if out is not None else (np.empty((n, 3, 3)), np.empty((n, 3, ng)), np.empty((n, 3)))
    # The attitude blocks from component-first copies [a, l, k, i] (contiguous over the samples:
    # 3-7x faster than the batched products and broadcasts of (..., 3) rows; design-notes, issue 30).
    LS = _copy(L.transpose(2, 3, 1, 0), scratch, "LS")  # [a, l, k, i] = d m_k[a] / d phi_l
    uS = np.ascontiguousarray(u.transpose(2, 1, 0))  # [b, k, i]
    rS = np.ascontiguousarray(r.transpose(2, 1, 0))
    HA = work_array(scratch, "HA", (3, K, 3, 3, n))  # [l, k, a, b, i] = L_k[a, l] u_k[b]
    for l_ in range(3):
        for a in range(3):
            for b in range(3):
                np.multiply(LS[a, l_], uS[b], out=HA[l_, :, a, b])
    Hlg[:, :, :io0] = HA.reshape(3, io0, n).transpose(2, 0, 1)
    Lt = L.transpose(0, 3, 1, 2)  # [i, l, k, a]
    Hlg[:, :, io0:f0] = Lt.reshape(n, 3, 3 * K)
    LfT = np.swapaxes(L.reshape(n, 3 * K, 3), 1, 2)
    np.matmul(LfT, F.reshape(n, 3 * K, nF), out=Hlg[:, :, f0:])
    prod = np.empty((3, K, n))
    for l_ in range(3):
        np.multiply(LS[:, l_], rS, out=prod)
        gl[:, l_] = prod.sum(axis=(0, 1))
        for l2 in range(l_, 3):
            np.multiply(LS[:, l_], LS[:, l2], out=prod)
            Hll[:, l_, l2] = Hll[:, l2, l_] = prod.sum(axis=(0, 1))
    return H, g, Hll, Hlg, gl


def turn(R, phi, lib=None) -> np.ndarray:
    """R_i exp([phi_i]x) (n, 3, 3): each body-to-world attitude R (n, 3, 3) turned by its body-side
    rotation vector phi (n, 3) rad; lib: the compiled kernel (fm_turn), or None for scipy's
    Rotation (the same numbers to round-off)."""
    if lib is None:
        from scipy.spatial.transform import Rotation

        return R @ Rotation.from_rotvec(phi).as_matrix()
    n = len(R)
    R, phi = kernels.checked(R=(R, (n, 3, 3)), phi=(phi, (n, 3)))
    out = np.empty((n, 3, 3))
    kernels.call(lib, "fm_turn", n, R, phi, out)
    return out


def schur_pieces(lib, Hll, Hlg, gl, D, lam: float, scratch: Scratch | None = None):
    """(inv, W, c) of the damped attitude blocks M = Hll + lam diag(D) (lam > 0; Hll (n, 3, 3),
    Hlg (n, 3, ng), gl (n, 3), D (n, 3)) through the compiled kernel (fm_schur): inv = M^-1, W =
    C^-1 Hlg and c = C^-1 gl, C M's Cholesky factor (so Hlg^T inv Hlg = W^T W); LinAlgError when a
    block is not positive definite, as block_lm.cholesky_inverse3. W is the scratch's "W"."""
    n, ng = Hlg.shape[0], Hlg.shape[2]
    Hll, Hlg, gl, D = kernels.checked(Hll=(Hll, (n, 3, 3)), Hlg=(Hlg, (n, 3, ng)), gl=(gl, (n, 3)), D=(D, (n, 3)))
    inv, W, c = np.empty((n, 3, 3)), work_array(scratch, "W", (n, 3, ng)), np.empty((n, 3))
    if kernels.call(lib, "fm_schur", n, ng, Hll, Hlg, gl, D, float(lam), inv, W, c) == 2:
        raise np.linalg.LinAlgError("Matrix is not positive definite")
    return inv, W, c


@lru_cache(maxsize=None)
def _kernel_tables(order: int):
    """The field's design for the compiled kernel (full_model.c): the monomials' absolute parent
    and axis indices, D (n_mono, 3, 2 + nf) with its per-monomial nonzero column range (c0, c1)
    (the constant monomial: b0's two tangent columns), and G (nf, 9, nmg)."""
    D, G = _design_matrices(order)
    parent, axis, prev, at = [0], [0], 0, 1
    for par, ax, _ in _monomials(order)[1:]:
        parent += [prev + p for p in par]
        axis += list(ax)
        prev, at = at, at + len(par)
    c0, c1 = [0], [2]
    for (m0, m1), (a, b), _ in _design_blocks(order):
        c0 += [a] * (m1 - m0)
        c1 += [b] * (m1 - m0)
    D3 = D.reshape(len(D), 3, -1)
    ints = [np.array(x, dtype=np.intc) for x in (parent, axis, c0, c1)]
    return (*ints, D3, G)


class Fused:
    """The model at one field point (b0 (3,) nT, coeffs) through the compiled kernel full_model.c
    (models.kernels): the readings, and a linearisation's per-sample pieces, in one C call a
    chunk instead of ~150 numpy calls (docs/design-notes.md, "A compiled kernel for ml-joint").
    The same numbers as evaluate_pieces and normal_equations to round-off (tests/test_kernels.py).
    lib: kernels.library("full_model")."""

    def __init__(self, lib, b0: np.ndarray, coeffs: np.ndarray):
        self.lib, self.b0, self.coeffs = lib, np.asarray(b0, dtype=float), np.asarray(coeffs, dtype=float)
        self.parent, self.axis, self.c0, self.c1, self.D3, self.G = _kernel_tables(_order_of(len(coeffs)))
        self.Bc = np.empty((len(self.D3), 3))  # B = sum_m M_m Bc[m]
        self.Bc[0] = b0
        self.Bc[1:] = self.D3[1:, :, 2:] @ self.coeffs

    def readings(self, A, o, R, P, u: np.ndarray | None = None) -> np.ndarray:
        """m (n, K, 3) nT, A_k R_i^T B(R_i p_k) + o_k; u (n, K, 3) nT, the body-frame fields, filled
        when given."""
        n, K = len(R), len(P)
        A, o, R, P = kernels.checked(A=(A, (K, 3, 3)), o=(o, (K, 3)), R=(R, (n, 3, 3)), P=(P, (K, 3)))
        if u is not None:
            kernels.checked(u=(u, (n, K, 3)))
        m = np.empty((n, K, 3))
        kernels.call(self.lib, "fm_model", n, K, len(self.Bc), self.parent, self.axis, self.Bc, A, o, R, P, m, u)
        return m

    def pieces(self, A, R, P, r, hold_first: bool, out=None, scratch: Scratch | None = None):
        """(u, F, L, Hll, Hlg, gl) as evaluate_pieces(..., local=True) and normal_equations give
        them, for residuals r (n, 3K) nT; hold_first: sample 0's L is zero (the held attitude).
        out: (Hll, Hlg, gl) to fill (contiguous); u, F, L are the scratch's work arrays."""
        n, K = len(R), len(P)
        nF = self.D3.shape[2]
        ng = layout(K)[1] + nF
        A, R, P, r = kernels.checked(A=(A, (K, 3, 3)), R=(R, (n, 3, 3)), P=(P, (K, 3)), r=(r, (n, 3 * K)))
        D, Gc = self._jacobian_tables
        shapes = ((n, 3, 3), (n, 3, ng), (n, 3))
        Hll, Hlg, gl = (kernels.checked(Hll=(out[0], shapes[0]), Hlg=(out[1], shapes[1]), gl=(out[2], shapes[2]))
                        if out is not None else [np.empty(s) for s in shapes])
        u, F, L = (work_array(scratch, name, shape) for name, shape in
                   (("u", (n, K, 3)), ("F", (n, K, 3, nF)), ("L", (n, K, 3, 3))))
        kernels.call(self.lib, "fm_linearise", n, K, len(self.Bc), self.parent, self.axis, self.Bc, nF, D, self.c0,
                     self.c1, len(Gc), Gc, A, R, P, r, int(hold_first), u, F, L, Hll, Hlg, gl)
        return u, F, L, Hll, Hlg, gl

    @cached_property
    def _jacobian_tables(self):
        """(D with b0's tangent columns in its constant row, Gc (nmg, 9) the world gradient per
        monomial): the point's, made once for every chunk's pieces()."""
        D = self.D3.copy()
        D[0, :, :2] = tangent(self.b0).T
        return D, np.ascontiguousarray(np.tensordot(self.coeffs, self.G, axes=1).T)


def _order_of(n_coeffs: int) -> int:
    for order in range(0, 6):
        if n_field(order) - 2 == n_coeffs:
            return order
    raise ValueError(f"{n_coeffs} field coefficients match no Taylor order")


def taylor(field, center: np.ndarray, order: int = 2, step_m: float = 0.01):
    """b0 (3,) nT and the basis coefficients of [T_1 .. T_order] of a field about `center`: T_1
    from the field's own gradient, higher orders by central differences of the gradient (step
    1 cm), each projected onto its source-free part."""
    b0 = field.B(center[None])[0]
    tensors = [field.gradient(center)]
    if order >= 2:
        # T_n[i, j, k...] = d^(n-1) G_ij / dx_k ...: differences of G on a small stencil.
        def dG(point, depth):
            if depth == 0:
                return field.gradient(point)
            out = []
            for k in range(3):
                e = np.zeros(3)
                e[k] = step_m
                out.append((dG(point + e, depth - 1) - dG(point - e, depth - 1)) / (2 * step_m))
            return np.stack(out, axis=-1)
        for n_ord in range(2, order + 1):
            tensors.append(dG(center, n_ord - 1))
    return b0, project_tensors(tensors)
