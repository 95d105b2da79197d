"""attitude-fit: one sensor calibrated with recorded attitudes (motion capture, an IMU).

Model (attitude_model.py): B_m,k = A R(t_k + tau)^T (b0 + G (p(t_k + tau) - p_mean)) + o, R the
recorded sensor-to-world rotation, p the recorded position. With the attitudes, A is identified
completely, misalignment to the attitude frame included; only the scale is shared between A and
|b0|, fixed at |b0| = F (option field_nT, else the mean of the data's scalar reference; with
neither, the unit-gain gauge det(A) = 1). Unknowns: A (9), o (3, nT), the inclination and
declination of b0 (2), and where asked for: the time offset tau (s) between the attitude stream
and the readings, and the world gradient G (5, nT/m, symmetric traceless) where the data carry
positions. Start: tau on a grid of one sample interval over |tau| <= max_time_offset_s (the
linear fit's residual), then linear least squares for A b0^T and o split by its rank-one
factorisation; refinement: Levenberg-Marquardt on the measurement residuals (nT), all unknowns
together, with a CasADi Jacobian; a sample whose shifted time lies within one sample interval
of a gap in the streams (at the start's tau) is left out. Standard errors of tau and G are cluster-robust over 1 s
blocks: model errors make the residuals of neighbouring samples alike.
"""

from __future__ import annotations

import numpy as np

from ..analysis.stats import cluster_se
from ..models.attitude_model import I_GRADIENT, I_TAU, N_UNKNOWNS, TimeShiftedProblem, gradient_matrix
from ..models.kinematics import Streams, is_continuous, tau_grid
from ..models.sensor_model import O_SCALE, angles_of, attitude_start, reference_magnitude, unit_gain, world_field
from .base import SensorCalibration, SensorEstimator, StreamOffset, WorldField, sensor_solve
from .options import FIELD_NT, MAX_NFEV, MAX_TIME_OFFSET_S, TIME_OFFSET, Option

GRADIENTS = ("auto", "none", "linear")
SE_BLOCK_S = 1.0  # s: the blocks of the cluster-robust standard errors
GRID_SAMPLES = 20000  # the tau grid scores at most this many samples (evenly strided)


def _linear_cost(B_m: np.ndarray, R: np.ndarray) -> float:
    """Residual sum of squares (nT^2) of the linear start B_m ~ W vec(R^T) + o."""
    X = np.column_stack([np.transpose(R, (0, 2, 1)).reshape(len(R), 9), np.ones(len(R))])
    coef, *_ = np.linalg.lstsq(X, B_m, rcond=None)
    return float(np.sum((B_m - X @ coef) ** 2))


def tau_grid_start(B_m, t, streams: Streams, bound_s: float) -> float:
    """The tau (s) of kinematics.tau_grid with the lowest linear-start residual: the start of
    the joint fit."""
    step = max(1, len(t) // GRID_SAMPLES)
    grid = tau_grid(t, bound_s)
    costs = []
    for tau in grid:
        s = streams.at(tau, t[::step])
        keep = ~s.in_gap
        costs.append(_linear_cost(B_m[::step][keep], s.attitudes.as_matrix()[keep]) / max(np.sum(keep), 1))
    return float(grid[int(np.argmin(costs))])


class AttitudeFit(SensorEstimator):
    """Attitude-aided fit of one sensor."""

    name = "attitude-fit"
    model_summary = 'per sensor: B_m = A R(t+τ)^T b(p) + o'
    algorithm = 'Levenberg-Marquardt (MINPACK lmder)'
    library = 'SciPy least_squares; Jacobian from CasADi'
    uses = ('attitudes (time offset τ fitted)', 'positions where recorded (linear field gradient; else uniform '
            'field assumed)', '‖B0‖ (field_nT or scalar reference; else unit gain)')
    n_unknowns = 14
    determines_rotation = True
    needs_attitudes = True
    options = (FIELD_NT, MAX_NFEV, TIME_OFFSET,
               MAX_TIME_OFFSET_S.but(doc="bound on |τ|: the start grid covers it and a fit beyond it is not "
                                     "converged"),
               Option("gradient", str, "auto", "the world field model: 'none' uniform, 'linear' b0 + G (p - p_mean) "
                      "with G symmetric and traceless (needs positions), 'auto' linear where the data carry "
                      "positions", allowed=GRADIENTS))

    def __init__(self, field_nT: float | None = None, max_nfev: int | None = None, time_offset: bool = True,
                 max_time_offset_s: float = 0.2, gradient: str = "auto"):
        self.field_nT = field_nT
        self.max_nfev = max_nfev
        self.time_offset = time_offset
        self.max_time_offset_s = max_time_offset_s
        self.gradient = gradient

    @classmethod
    def uses_given(cls, options: dict) -> tuple[str, ...]:
        attitudes = cls.uses[0] if options.get("time_offset", True) is not False else "attitudes"
        world = cls.uses[1] if options.get("gradient", "auto") != "none" else "uniform field (assumed)"
        return (attitudes, world, cls.uses[2])

    def _prepare_sensor(self, B_m, data, k):
        """The streams, the start (tau on its grid, then the linear start) and the problem."""
        F, free = reference_magnitude(data, self.field_nT)
        if self.gradient == "linear" and data.trajectory is None:
            raise ValueError("attitude-fit: gradient 'linear' needs positions (columns px, py, pz)")
        with_G = data.trajectory is not None and self.gradient != "none"
        with_tau = self.time_offset and is_continuous(data.attitudes)
        streams = Streams(data.t, data.attitudes, data.trajectory)
        p_mean = data.trajectory.mean(axis=0) if with_G else np.zeros(3)
        tau0 = tau_grid_start(B_m, data.t, streams, self.max_time_offset_s) if with_tau else 0.0
        weight = None  # without tau every sample is read at its own time: none is left out
        if with_tau:  # samples whose shifted time lies within a sample interval of a gap are left out
            dt = float(np.median(np.diff(data.t)))
            near_gap = np.any([streams.at(tau0 + h, data.t).in_gap for h in (-dt, 0.0, dt)], axis=0)
            weight = (~near_gap).astype(float)
        problem = TimeShiftedProblem(B_m, data.t, streams, p_mean, F, weight=weight)
        A0, o0, b0 = attitude_start(B_m, streams.at(tau0, data.t).attitudes.as_matrix(), F)
        x0 = np.zeros(N_UNKNOWNS)
        x0[:9], x0[9:12], x0[12:14], x0[I_TAU] = A0.ravel(), o0 / O_SCALE, angles_of(b0), tau0
        free_cols = list(range(14)) + (list(range(14, 19)) if with_G else []) + ([I_TAU] if with_tau else [])
        return F, free, with_G, with_tau, p_mean, problem, x0, free_cols

    def _solve_sensor(self, B_m, data, k, prepared, monitor):
        F, free, with_G, with_tau, p_mean, problem, x0, free_cols = prepared
        S = np.eye(N_UNKNOWNS)[:, free_cols]
        x, info = sensor_solve(problem, x0, max_nfev=self.max_nfev, basis=S, monitor=monitor)
        A = x[:9].reshape(3, 3)
        b0 = world_field(F, x[12], x[13])
        G = gradient_matrix(x[I_GRADIENT])
        tau = float(x[I_TAU])
        se = cluster_se(problem.jacobian(x) @ S, problem.residual(x), data.t, SE_BLOCK_S)
        se_of = dict(zip(free_cols, se, strict=True))
        if with_tau and abs(tau) > self.max_time_offset_s and info["status"] == "converged":
            info["status"] = "not_converged"
            info["message"] = (f"time offset {tau * 1e3:.1f} ms beyond max_time_offset_s "
                               f"{self.max_time_offset_s * 1e3:g} ms")
        if free and np.linalg.det(A) > 0:
            s = unit_gain(A)
            A, b0, G, F = A / s, b0 * s, G * s, F * s
            se_of = {c: v * s if c in range(14, 19) else v for c, v in se_of.items()}
        world = WorldField(F, np.asarray(b0, dtype=float), G if with_G else None,
                           np.array([float(se_of[c]) for c in range(14, 19)]) if with_G else None,
                           p_mean if with_G else None)
        info.update(world=world, time_offset=StreamOffset(tau, float(se_of[I_TAU])) if with_tau else None)
        return SensorCalibration(np.linalg.inv(A), x[9:12] * O_SCALE), info
