"""The time offset between a recorded attitude stream and attitudes estimated from the readings.

ml-joint estimates every sample's attitude from the readings alone; how far in time the
recorded stream lies from them (tau, s, with its standard error) is a comparison of its output
with the recording, scored against a simulation's delay (err_time_offset_ms). It is here, not in
models/kinematics.py, because it is an estimate with an uncertainty (a fit and stats.cluster_se)
rather than a model equation, and estimators/ holds estimators only; estimators may import
analysis, while models and sim may not.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from ..models import kernels
from ..models.kinematics import Streams, offset_rotvecs, quat_conjugate, quat_multiply, quat_to_rotvec, tau_grid
from .stats import cluster_se


def stream_offset(t: np.ndarray, recorded: Rotation, fitted: Rotation, bound_s: float,
                  block_s: float = 1.0) -> tuple[float, float]:
    """(tau, its standard error) in s: the shift that best lays a recorded attitude stream onto
    attitudes estimated from the readings (ml-joint's), fitted[k] ~ Q recorded(t_k + tau) with
    one constant world rotation Q (the two world gauges may differ). Least squares on the
    rotation vectors of fitted[k]^-1 Q recorded(t_k + tau): a grid of one median sample interval
    over |tau| <= bound_s, then a bounded scalar minimisation in the best cell; the standard
    error cluster-robust over blocks of block_s seconds (stats.cluster_se)."""
    streams = Streams(t, recorded)
    F = fitted.as_quat()
    F_inv = quat_conjugate(F)
    lib = kernels.library("kinematics")  # None: the numpy code

    def residual(tau: float) -> np.ndarray:  # quaternion arrays: Rotation's products cost 50x (kinematics)
        if lib is not None:  # the same residual in two compiled passes (~20x faster at N = 1080)
            S, K, in_gap = streams.offset_products(lib, tau, t, F)
            Q = np.linalg.eigh(K)[1][:, -1]  # the mean of F S^-1, as Rotation.mean takes it
            return offset_rotvecs(lib, F, Q, S, in_gap).ravel()
        S, in_gap = streams.quaternions_at(tau, t)
        Q = Rotation.from_quat(quat_multiply(F, quat_conjugate(S))).mean().as_quat()
        r = quat_to_rotvec(quat_multiply(quat_multiply(F_inv, Q), S))
        r[in_gap] = 0.0
        return r.ravel()

    def cost(tau: float) -> float:
        return float(np.sum(residual(tau) ** 2))

    dt = float(np.median(np.diff(t)))
    grid = tau_grid(t, bound_s)
    best = grid[int(np.argmin([cost(x) for x in grid]))]
    lo, hi = max(best - dt, -bound_s), min(best + dt, bound_s)
    tau = float(minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * dt}).x)
    h = 1e-3 * dt
    J = ((residual(tau + h) - residual(tau - h)) / (2 * h))[:, None]
    return tau, float(cluster_se(J, residual(tau), t, block_s)[0])
