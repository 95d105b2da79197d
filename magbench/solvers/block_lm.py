"""Block Levenberg-Marquardt for block-arrow least squares (ml-joint's solver): the damped
normal equations (ReducedSystem) and the iteration with its damping rule (minimize).

The unknowns are ng global ones and, per sample, 3 local ones (an attitude) that couple only to
the globals: J^T J has a dense ng x ng block Hgg, a 3 x 3 block Hll_i per sample and the
couplings Hlg_i (3 x ng). The local blocks are eliminated by their Schur complements (3 x 3
inverses, O(N)); the ng x ng reduced system is solved and the locals back-substituted.
"""

from __future__ import annotations

import numpy as np

from .callback import STOPPED, Monitor

# Marquardt damping: start at LAM0 times the diagonal; after an accepted step divide by LAM_DOWN
# if the linear model predicted the decrease well (gain ratio > RHO_GOOD) and the first lam
# tried was accepted, else by LAM_DOWN_POOR; multiply by LAM_UP after a rejected step
# (measurements: docs/design-notes.md, 'Measurements behind the code's defaults').
LAM0, LAM_DOWN, LAM_UP = 1e-3, 100.0, 4.0
LAM_MIN = 1e-12  # the damping's floor
RHO_GOOD, LAM_DOWN_POOR = 0.75, 3.0
# Geodesic acceleration (Transtrum & Sethna, arXiv:1201.5885): the second-order correction a of
# the LM step v, (J^T J + lam D) a = -J^T m''(v, v), with m'' from central differences of the
# model at +-ACCEL_H v; the step becomes v + a/2 if |a| <= ACCEL_ALPHA |v| / 2 (D-norms), else
# stays v; two more model evaluations a step (measurements: docs/design-notes.md, 'Measurements
# behind the code's defaults').
ACCEL_H, ACCEL_ALPHA = 0.1, 0.75
# A linearisation is likely the last when the relative cost decrease its step should bring,
# extrapolated from the last two accepted steps' as d_k^2 / d_(k-1) (the tail converges
# linearly), is below LAST_MARGIN x ftol (docs/design-notes.md, 'The identifiability from the
# last linearisation', 'ml-joint from coarse to fine'). A pass marked early costs ~20 % of a pass.
LAST_MARGIN = 1e4


def cholesky_inverse3(M):
    """Ci (n, 3, 3), the inverse of the Cholesky factor of each 3 x 3 block of M (n, 3, 3)
    (lower triangular, Ci^T Ci = M^-1), and M^-1 = Ci^T Ci, in closed form on the blocks'
    components: 8x faster than np.linalg.cholesky and inv on stacks of 3 x 3 (design-notes,
    issue 30). A block that is not positive definite raises LinAlgError, as numpy's does."""
    m = M.reshape(-1, 9).T  # [component, sample]
    c00 = np.sqrt(m[0])
    c10, c20 = m[3] / c00, m[6] / c00
    c11 = np.sqrt(m[4] - c10 * c10)
    c21 = (m[7] - c20 * c10) / c11
    c22 = np.sqrt(m[8] - c20 * c20 - c21 * c21)
    if not np.all(np.isfinite(c22) & (c00 > 0) & (c11 > 0) & (c22 > 0)):
        raise np.linalg.LinAlgError("Matrix is not positive definite")
    i00, i11, i22 = 1.0 / c00, 1.0 / c11, 1.0 / c22
    i10 = -c10 * i00 * i11
    i21 = -c21 * i11 * i22
    i20 = -(c20 * i00 + c21 * i10) * i22
    Ci = np.zeros((9, len(c00)))
    Ci[0], Ci[3], Ci[4], Ci[6], Ci[7], Ci[8] = i00, i10, i11, i20, i21, i22
    inv = np.empty((9, len(c00)))
    inv[0] = i00 * i00 + i10 * i10 + i20 * i20
    inv[1] = inv[3] = i10 * i11 + i20 * i21
    inv[2] = inv[6] = i20 * i22
    inv[4] = i11 * i11 + i21 * i21
    inv[5] = inv[7] = i21 * i22
    inv[8] = i22 * i22
    return np.ascontiguousarray(Ci.T).reshape(-1, 3, 3), np.ascontiguousarray(inv.T).reshape(-1, 3, 3)


# pseudo_factor3: a block with det / trace^3 above this times rtol has lambda_min / lambda_max above
# it (det <= lambda_min lambda_max^2, trace >= lambda_max), so its pseudo-inverse is its inverse.
WELL_CONDITIONED_MARGIN = 1e3


def pseudo_factor3(M, rtol: float):
    """C (n, 3, 3) with C^T C = pinv(M), and pinv(M), for symmetric positive semi-definite 3 x 3
    blocks M (n, 3, 3), eigenvalues at or below rtol x the largest counted as zero (numpy's pinv
    with hermitian=True). Closed form (cholesky_inverse3) where det(M) / tr(M)^3 > rtol x
    WELL_CONDITIONED_MARGIN, from eigh elsewhere: a symmetric product C^T C (ml-joint's undamped
    Schur terms as W^T W: 0.9 ms a chunk of 1024 samples, against 3.3 ms with numpy's pinv of
    every block and a general product; design-notes, issue 30)."""
    tr = np.einsum("nii->n", M)
    ok = np.linalg.det(M) > rtol * WELL_CONDITIONED_MARGIN * tr**3
    if ok.all():
        return cholesky_inverse3(M)
    C, inv = np.empty((len(M), 3, 3)), np.empty((len(M), 3, 3))
    if ok.any():
        C[ok], inv[ok] = cholesky_inverse3(M[ok])
    bad = ~ok
    w, V = np.linalg.eigh(M[bad])
    keep = w > rtol * np.abs(w).max(axis=1, keepdims=True)
    scale = np.where(keep, 1.0 / np.sqrt(np.where(keep, w, 1.0)), 0.0)
    C[bad] = scale[:, :, None] * np.swapaxes(V, 1, 2)  # rows: the kept eigenvectors over sqrt(w)
    inv[bad] = np.swapaxes(C[bad], 1, 2) @ C[bad]
    return C, inv


class ReducedSystem:
    """The normal equations of one linearisation, (J^T J + lam D) d = J^T w, with the attitude
    blocks eliminated per sample by their Schur complements (Marquardt scaling: D the diagonal
    of J^T J), for any lam and right-hand side, from the model's operators instead of stored
    blocks (nothing of size N x ng is kept):

    Hgg (ng, ng), gg (ng,): J^T J and J^T r of the globals; gl (n, 3), Dl (n, 3): J^T r of the
    attitudes and the diagonals of their 3 x 3 blocks (None without attitudes); schur(lam, Dl)
    -> (inv (n, 3, 3), terms, bc): the inverses of the damped attitude blocks, the Schur terms
    Hlg^T inv Hlg per chunk of samples (a list of (ng, ng), subtracted in order) and
    sum Hlg^T inv gl; jt(w) -> Jg^T w, lt(w) -> Jl^T w (n, 3), lmul(y) -> Jl y, jg(dg) -> Jg dg
    for readings-shaped w (n, 3K). first: (lam, schur(lam, Dl)) already formed with the
    linearisation (the usual case: one lam an iteration)."""

    def __init__(self, Hgg, gg, gl=None, Dl=None, *, schur=None, jt=None, lt=None, lmul=None, jg=None,
                 first=None):
        self.Hgg, self.gg, self.gl = Hgg, gg, gl
        self.jt, self.lt, self.lmul, self.jg, self.schur = jt, lt, lmul, jg, schur
        self.first = first
        self.Dg = np.diag(Hgg).copy()
        self.Dg[self.Dg == 0] = 1.0
        self.Dl = None
        if Dl is not None:
            self.Dl = Dl.copy()
            self.Dl[self.Dl == 0] = 1.0

    def dnorm2(self, dg, dl) -> float:
        """d^T D d."""
        return float((dg * dg) @ self.Dg) + (float(np.sum(dl * dl * self.Dl)) if dl is not None else 0.0)

    def predicted(self, lam: float, dg, dl) -> float:
        """The cost decrease (nT^2) the linear model predicts for the step d solving the system
        with right-hand side J^T r: 0.5 d^T (J^T r + lam D d)."""
        return 0.5 * (float(dg @ self.gg) + (float(np.sum(dl * self.gl)) if dl is not None else 0.0)
                      + lam * self.dnorm2(dg, dl))

    def solver(self, lam: float):
        """w -> (dg, dl) solving with right-hand side J^T w (w None: J^T r) for this lam; the
        factorisation is shared by every right-hand side."""
        d = np.sqrt(self.Dg)
        S = self.Hgg + lam * np.diag(self.Dg)
        if self.gl is None:
            S /= np.outer(d, d)
            return lambda w=None: (np.linalg.solve(S, (self.gg if w is None else self.jt(w)) / d) / d, None)
        inv, terms, bc = self.first[1] if self.first is not None and self.first[0] == lam else self.schur(lam, self.Dl)
        for t in terms:  # in the order of the chunks (as when Hlg was kept: the same sums)
            S -= t
        S /= np.outer(d, d)

        def solve(w=None):
            if w is None:
                b, gl = self.gg - bc, self.gl
            else:  # gw - sum Hlg^T inv Jl^T w = Jg^T (w - Jl inv Jl^T w)
                gl = self.lt(w)
                x = self.lmul((inv @ gl[:, :, None])[:, :, 0])
                b = self.jt(np.subtract(w, x, out=x))  # in place: one readings-sized array fewer
            dg = np.linalg.solve(S, b / d) / d
            return dg, (inv @ (gl - self.lt(self.jg(dg)))[:, :, None])[:, :, 0]  # Hlg dg = Jl^T Jg dg
        return solve


def minimize(state, y, model, cost_of, linearise, update, *, max_iter: int, ftol: float, acceleration: bool,
             monitor: Monitor | None = None, vector=None, refine=None, lam0: float = LAM0):
    """Block LM from `state` on readings y: -> (state, cost, r, iterations, nfev, status, message).

    model(state) -> the model's readings (shape of y); cost_of(state) -> (0.5 |y - model|^2, the
    residuals y - model); linearise(state, r, lam, likely_last) -> a ReducedSystem (lam: the
    damping it will be solved with first, so that its Schur complement is formed in the same
    pass; likely_last: the extrapolated decrease says this pass is probably the last, see
    LAST_MARGIN); update(state, dg, dl, scale=1.0) -> the state moved by scale times the step;
    refine(state) -> a state of no higher cost, applied to every candidate step before its cost
    is taken (None: none; ml-joint's move along its world-rotation gauge); lam0: the first damping
    (LAM0 from a cold start; smaller from a start near the minimum). Stops when no
    damping gives a decrease of ftol of the cost (converged), the cost falls by less than ftol
    (converged), after max_iter iterations (not_converged), or when monitor (called with
    (vector(state), cost) at the start and after every accepted step) asks to (not_converged).
    """
    monitor = monitor or Monitor()
    cost, r = cost_of(state)
    # Start damped: undamped Gauss-Newton from A = I (lam = 1e-9) took 6 iterations on
    # dipole.yaml but fell into a local minimum (residual 0.22 nT instead of
    # the noise's 0.087 nT) on seed 2 of dipole-random.
    lam, nfev, it, status, message = lam0, 1, 0, "not_converged", "iteration limit reached"
    drops = []  # the accepted steps' relative cost decreases
    if monitor and monitor(vector(state), cost):
        return state, cost, r, it, nfev, "not_converged", STOPPED
    for it in range(1, max_iter + 1):  # noqa: B007 -- the count is returned after the loop
        # The previous linearisation dropped first: its per-sample arrays (and the acceleration's
        # below) would otherwise live on through the next pass (~40 MB of ml-joint's peak at N = 10^5).
        system = solve = None
        system = linearise(state, r, lam, len(drops) >= 2 and drops[-1] ** 2 < LAST_MARGIN * ftol * drops[-2])
        accepted, lam_tried = False, lam
        while lam < 1e12:
            solve = system.solver(lam)
            dg, dl = solve()
            predicted = system.predicted(lam, dg, dl)
            if predicted <= ftol * cost:  # even the model's decrease is below ftol
                break
            if acceleration:
                h = ACCEL_H
                ahead, behind = (model(update(state, dg, dl, c)) for c in (h, -h))
                m2 = (ahead - 2 * (y - r) + behind) / h**2
                del ahead, behind
                nfev += 2
                ag, al = solve(np.negative(m2, out=m2))  # (J^T J + lam D) a = -J^T m''(v, v)
                del m2
                if 2 * np.sqrt(system.dnorm2(ag, al) / system.dnorm2(dg, dl)) <= ACCEL_ALPHA:
                    dg, dl = dg + 0.5 * ag, None if dl is None else dl + 0.5 * al
            cand = update(state, dg, dl)
            if refine is not None:
                cand = refine(cand)
            c_new, r_new = cost_of(cand)
            nfev += 1
            if c_new < cost:
                accepted = True
                break
            lam *= LAM_UP
        if not accepted:
            status, message = "converged", "no step lowers the cost by ftol (at the noise floor)"
            break
        drop = (cost - c_new) / max(cost, 1e-300)
        drops.append(drop)
        rho = (cost - c_new) / predicted  # gain ratio: actual over predicted decrease (of v)
        state = cand
        cost, r = c_new, r_new
        fast = rho > RHO_GOOD and lam == lam_tried  # well predicted, and no rejection this time
        lam = max(lam / (LAM_DOWN if fast else LAM_DOWN_POOR), LAM_MIN)
        if monitor and monitor(vector(state), cost):
            status, message = "not_converged", STOPPED
            break
        if drop < ftol:
            status, message = "converged", f"relative cost decrease {drop:.2g} < ftol"
            break
    return state, cost, r, it, nfev, status, message
