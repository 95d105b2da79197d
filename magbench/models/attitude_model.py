"""The attitude model of one sensor with a time offset and a field that varies in space.

    B_m,k = A R(t_k + tau)^T b(p(t_k + tau)) + o,     b(p) = b0 + G (p - p_mean)

R: the recorded sensor-to-world attitude, p: the recorded position (m, world), both read at the
reading's time shifted by tau (s; kinematics.Streams); b0: the world field at the mean position,
|b0| = F (nT) fixed, its inclination and declination fitted; G (nT/m): the world gradient,
symmetric and traceless (no currents and no sources in the volume: 5 numbers). Unknowns
x (20) = [A row-major (9), o / O_SCALE (3), inclination, declination (rad), g (5) nT/m, tau (s)];
which of them move is a basis (sensor_model.solve), so one CasADi function serves every variant.

The streams are re-read at the current tau before each evaluation (TimeShiftedProblem), and the
function is exact there; tau enters it only through its first-order term
d(R^T b)/dtau = -omega x (R^T b) + R^T G v (omega the body rate, v the velocity), the exact
derivative of the interpolants, for the Jacobian.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .kinematics import Streams
from .sensor_model import O_SCALE, LeastSquares, world_field

N_UNKNOWNS = 20
I_GRADIENT, I_TAU = slice(14, 19), 19
# d (24) per sample: B_m (3) nT, R row-major (9), omega (3) rad/s body, p - p_mean (3) m,
# v (3) m/s, F nT, the tau the row was read at (s), and a weight (1, or 0 for a padded row).
N_DATA = 24


def gradient_matrix(g):
    """The symmetric traceless 3 x 3 gradient (nT/m) of its 5 numbers [Gxx, Gxy, Gxz, Gyy, Gyz]."""
    a, b, c, d, e = (g[i] for i in range(5))
    if isinstance(g, (ca.SX, ca.MX)):
        return ca.vertcat(ca.horzcat(a, b, c), ca.horzcat(b, d, e), ca.horzcat(c, e, -a - d))
    return np.array([[a, b, c], [b, d, e], [c, e, -a - d]], dtype=float)


@lru_cache(maxsize=None)
def shifted_attitude_function() -> ca.Function:
    """(x (20), d (24)) -> (r (3) nT, dr/dx (3, 20)) for one sample."""
    x, d = ca.SX.sym("x", N_UNKNOWNS), ca.SX.sym("d", N_DATA)
    A = ca.reshape(x[:9], 3, 3).T  # row-major
    R = ca.reshape(d[3:12], 3, 3).T
    omega, p, v = d[12:15], d[15:18], d[18:21]
    G = gradient_matrix(x[I_GRADIENT])
    b_world = world_field(d[21], x[12], x[13]) + G @ p
    u = R.T @ b_world
    u = u + (x[I_TAU] - d[22]) * (-ca.cross(omega, u) + R.T @ (G @ v))
    r = d[23] * (A @ u + O_SCALE * x[9:12] - d[:3])
    return ca.Function("shifted_attitude_rj", [x, d], [r, ca.densify(ca.jacobian(r, x))])


class TimeShiftedProblem(LeastSquares):
    """LeastSquares on the shifted attitude model, re-reading the streams whenever tau moves.

    B_m: (N, 3) nT readings at times t (s); streams: the recording's attitudes (and trajectory);
    p_mean (3,) m; F nT; weight (N,): 1, or 0 for a sample left out (its shifted time near a gap
    of the streams). The weights stay fixed while tau moves: a sample that drops out as tau
    crosses a sample time would make the cost jump and stop the solver there.
    """

    def __init__(self, B_m, t, streams: Streams, p_mean, F: float, weight=None):
        self._t, self._streams, self._p_mean = np.asarray(t, dtype=float), streams, np.asarray(p_mean, dtype=float)
        N = len(self._t)
        D = np.zeros((N_DATA, N))
        D[:3] = np.asarray(B_m, dtype=float).T
        D[21] = F
        D[23] = 1.0 if weight is None else weight
        self._tau = None
        super().__init__(shifted_attitude_function(), D)
        self._view = self._D.reshape(N, N_DATA).T  # CasADi's buffer, one column a sample
        self._read(0.0)

    def _read(self, tau: float) -> None:
        s = self._streams.at(tau, self._t)
        self._view[3:12] = s.attitudes.as_matrix().reshape(-1, 9).T
        self._view[12:15] = s.omega.T
        if s.positions is not None:
            self._view[15:18] = (s.positions - self._p_mean).T
            self._view[18:21] = s.velocity.T
        self._view[22] = tau
        self._tau = tau
        self._at = None

    def _eval(self, x) -> None:
        tau = float(np.asarray(x)[I_TAU])
        if tau != self._tau:
            self._read(tau)
        super()._eval(x)
