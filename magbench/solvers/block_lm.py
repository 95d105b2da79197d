"""The damped normal equations of a block-arrow least-squares problem, as ml-joint's block
Levenberg-Marquardt solves them (estimators/ml_joint.py holds the iteration and damping rule).

The unknowns are ng global ones and, per sample, 3 local ones (an attitude) that couple only to
the globals: J^T J has a dense ng x ng block Hgg, a 3 x 3 block Hll_i per sample and the
couplings Hlg_i (3 x ng). The local blocks are eliminated by their Schur complements (3 x 3
inverses, O(N)); the ng x ng reduced system is solved and the locals back-substituted.
"""

from __future__ import annotations

import numpy as np

CHUNK = 2048  # samples per block of the Schur complement sum (ml_joint.CHUNK)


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
