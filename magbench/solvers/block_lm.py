"""Block Levenberg-Marquardt for block-arrow least squares (ml-joint's solver): the damped
normal equations (DampedSystem) and the iteration with its damping rule (minimize).

The unknowns are ng global ones and, per sample, 3 local ones (an attitude) that couple only to
the globals: J^T J has a dense ng x ng block Hgg, a 3 x 3 block Hll_i per sample and the
couplings Hlg_i (3 x ng). The local blocks are eliminated by their Schur complements (3 x 3
inverses, O(N)); the ng x ng reduced system is solved and the locals back-substituted.
"""

from __future__ import annotations

import numpy as np

from .callback import STOPPED, Monitor

CHUNK = 2048  # samples per block of the Schur complement sum (ml_joint.CHUNK)
# Marquardt damping: start at LAM0 times the diagonal; after an accepted step divide by LAM_DOWN
# if the linear model predicted the decrease well (gain ratio > RHO_GOOD) and the first lam
# tried was accepted, else by LAM_DOWN_POOR; multiply by LAM_UP after a rejected step
# (measurements: docs/design-notes.md, 'Measurements behind the code's defaults').
LAM0, LAM_DOWN, LAM_UP = 1e-3, 100.0, 4.0
RHO_GOOD, LAM_DOWN_POOR = 0.75, 3.0
# Geodesic acceleration (Transtrum & Sethna, arXiv:1201.5885): the second-order correction a of
# the LM step v, (J^T J + lam D) a = -J^T m''(v, v), with m'' from central differences of the
# model at +-ACCEL_H v; the step becomes v + a/2 if |a| <= ACCEL_ALPHA |v| / 2 (D-norms), else
# stays v; two more model evaluations a step (measurements: docs/design-notes.md, 'Measurements
# behind the code's defaults').
ACCEL_H, ACCEL_ALPHA = 0.1, 0.75


class DampedSystem:
    """The normal equations of one linearisation, (J^T J + lam D) d = J^T w, with the attitude
    blocks eliminated per sample by their Schur complements (Marquardt scaling: D the diagonal
    of J^T J), for any lam and right-hand side."""

    def __init__(self, Hgg, Hll, Hlg, chunk: int = CHUNK):
        self.Hgg, self.Hll, self.Hlg, self.chunk = Hgg, Hll, Hlg, chunk
        self.Dg = np.diag(Hgg).copy()
        self.Dg[self.Dg == 0] = 1.0
        if Hll is not None:
            self.Dl = np.einsum("naa->na", Hll).copy()
            self.Dl[self.Dl == 0] = 1.0

    def dnorm2(self, dg, dl) -> float:
        """d^T D d."""
        return float((dg * dg) @ self.Dg) + (float(np.sum(dl * dl * self.Dl)) if dl is not None else 0.0)

    def predicted(self, lam: float, dg, dl, gg, gl) -> float:
        """The cost decrease (nT^2) the linear model predicts for the step d solving the system
        with right-hand side g: 0.5 d^T (g + lam D d)."""
        return 0.5 * (float(dg @ gg) + (float(np.sum(dl * gl)) if dl is not None else 0.0) + lam * self.dnorm2(dg, dl))

    def solver(self, lam: float):
        """(gg, gl) -> (dg, dl) for this lam; the factorisation is shared by every right-hand side."""
        d = np.sqrt(self.Dg)
        if self.Hll is None:
            S = (self.Hgg + lam * np.diag(self.Dg)) / np.outer(d, d)
            return lambda gg, gl: (np.linalg.solve(S, gg / d) / d, None)
        inv = np.linalg.inv(self.Hll + lam * np.einsum("na,ab->nab", self.Dl, np.eye(3)))
        Hlg = self.Hlg
        ng = Hlg.shape[2]
        # S = Hgg + lam Dg - sum_i Hlg_i^T inv_i Hlg_i, by blocks of `chunk` samples: inv_i Hlg_i
        # for all samples at once was a 3N x ng array (170 MB at N = 10^5) written and read
        # again for every lam, at 3x the per-sample cost of N = 1080; one block is bit-identical.
        S = self.Hgg + lam * np.diag(self.Dg)
        c = self.chunk
        for s in range(0, len(Hlg), c):
            H = Hlg[s:s + c]
            S -= H.reshape(-1, ng).T @ (inv[s:s + c] @ H).reshape(-1, ng)
        S /= np.outer(d, d)

        def solve(gg, gl):
            b = gg - Hlg.reshape(-1, ng).T @ (inv @ gl[:, :, None]).reshape(-1)
            dg = np.linalg.solve(S, b / d) / d
            return dg, (inv @ (gl - Hlg @ dg)[:, :, None])[:, :, 0]
        return solve


def minimize(state, y, model, cost_of, linearise, update, *, max_iter: int, ftol: float, acceleration: bool,
             monitor: Monitor | None = None, vector=None):
    """Block LM from `state` on readings y: -> (state, cost, r, iterations, nfev, status, message).

    model(state) -> the model's readings (shape of y); cost_of(state) -> (0.5 |y - model|^2, the
    residuals y - model); linearise(state, r) -> (DampedSystem, J^T r as (gg, gl), w -> J^T w);
    update(state, dg, dl, scale=1.0) -> the state moved by scale times the step. Stops when no
    damping gives a decrease of ftol of the cost (converged), the cost falls by less than ftol
    (converged), after max_iter iterations (not_converged), or when monitor (called with
    (vector(state), cost) at the start and after every accepted step) asks to (not_converged).
    """
    monitor = monitor or Monitor()
    cost, r = cost_of(state)
    # Start damped: undamped Gauss-Newton from A = I (lam = 1e-9) took 6 iterations on
    # dipole.yaml but fell into a local minimum (residual 0.22 nT instead of
    # the noise's 0.087 nT) on seed 2 of dipole-random.
    lam, nfev, it, status, message = LAM0, 1, 0, "not_converged", "iteration limit reached"
    if monitor and monitor(vector(state), cost):
        return state, cost, r, it, nfev, "not_converged", STOPPED
    for it in range(1, max_iter + 1):  # noqa: B007 -- the count is returned after the loop
        system, gg, gl, jt = linearise(state, r)
        accepted, lam_tried = False, lam
        while lam < 1e12:
            solve = system.solver(lam)
            dg, dl = solve(gg, gl)
            predicted = system.predicted(lam, dg, dl, gg, gl)
            if predicted <= ftol * cost:  # even the model's decrease is below ftol
                break
            if acceleration:
                h = ACCEL_H
                ahead, behind = (model(update(state, dg, dl, c)) for c in (h, -h))
                m2 = (ahead - 2 * (y - r) + behind) / h**2
                nfev += 2
                ag, al = solve(*jt(-m2))  # (J^T J + lam D) a = -J^T m''(v, v)
                if 2 * np.sqrt(system.dnorm2(ag, al) / system.dnorm2(dg, dl)) <= ACCEL_ALPHA:
                    dg, dl = dg + 0.5 * ag, None if dl is None else dl + 0.5 * al
            cand = update(state, dg, dl)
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
        rho = (cost - c_new) / predicted  # gain ratio: actual over predicted decrease (of v)
        state = cand
        cost, r = c_new, r_new
        fast = rho > RHO_GOOD and lam == lam_tried  # well predicted, and no rejection this time
        lam = max(lam / (LAM_DOWN if fast else LAM_DOWN_POOR), 1e-12)
        if monitor and monitor(vector(state), cost):
            status, message = "not_converged", STOPPED
            break
        if drop < ftol:
            status, message = "converged", f"relative cost decrease {drop:.2g} < ftol"
            break
    return state, cost, r, it, nfev, status, message
