"""Identifiability of a model's unknowns: numerical rank and condition number of its Jacobian.

A property of the measurement model at a point (which parameter combinations move the
residuals, and how strongly), not a score of a result: estimators report it with their fit,
ti_moments and sensor_model compute it, and analysis/crlb.py uses the same rank rule.
"""

from __future__ import annotations

import math

import numpy as np

# Singular values below RANK_RTOL x the largest count as zero. Exact null directions sit at
# round-off, but noise lifts them (measurements: docs/design-notes.md, 'Measurements behind the code's defaults').
RANK_RTOL = 1e-6


def identifiability(jacobian: np.ndarray) -> dict[str, float]:
    """Numerical rank and condition number of an estimator's Jacobian (or design matrix).

    A rank below the number of columns means some parameter combinations do not change the
    residuals at all (e.g. a turn about one axis only); a large condition number means they
    change them only weakly (the paper's three turns give ~1e5 for TI).
    """
    J = np.asarray(jacobian, dtype=float)
    sv = np.linalg.svd(J, compute_uv=False)
    if sv.size < J.shape[1]:  # fewer rows than columns: the missing singular values are zero
        sv = np.concatenate([sv, np.zeros(J.shape[1] - sv.size)])
    return _rank_and_cond(sv)


def identifiability_gram(gram: np.ndarray) -> dict[str, float]:
    """identifiability() from J^T J (n, n) instead of J: the singular values are the square
    roots of its eigenvalues. Round-off in J^T J is ~1e-16 of the largest eigenvalue, so
    singular values down to ~1e-8 of the largest are resolved: below RANK_RTOL, as needed."""
    ev = np.linalg.eigvalsh(np.asarray(gram, dtype=float))[::-1]
    return _rank_and_cond(np.sqrt(np.clip(ev, 0.0, None)))


def _rank_and_cond(sv: np.ndarray) -> dict[str, float]:
    if sv.size == 0 or sv[0] == 0:
        return {"jac_rank": 0, "jac_cond": math.inf, "n_free": int(sv.size)}
    rank = int(np.sum(sv > RANK_RTOL * sv[0]))
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    return {"jac_rank": rank, "jac_cond": cond, "n_free": int(sv.size)}
