"""Streams at a shifted time: attitudes, positions and their rates between samples.

A recording's attitude (and position) stream and its readings need not be simultaneous: the
reading at time t is modelled with the attitude at t + tau (tau in s; tau < 0 when the readings
lag the attitudes). Attitudes are interpolated on the geodesic between samples
(scipy.spatial.transform.Slerp), positions linearly; outside the recorded span both are held at
the end values. Within one sample interval the body turns at the constant rate
omega = rotvec(R_i^T R_i+1) / dt (body axes, rad/s) and moves at (p_i+1 - p_i) / dt (m/s):
the exact derivatives of the interpolants, which the time-offset fits use as the Jacobian
column of tau. A shifted time that falls in a gap of the stream (an interval longer than GAP
times the median sample interval: dropped rows, a held-out block) is flagged, not trusted.

A model of the recorded motion (pure functions of the streams' numbers), so it lives in models/:
attitude_model, the simulator (delayed), the attitude fits and the per-sensor trial all read
streams through it. The fit of tau between two attitude streams is analysis/streams.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from . import kernels

GAP = 2.0  # an interval longer than GAP median sample intervals is a gap in the stream
CONTINUOUS_STEP_RAD = 0.1  # rad: a stream turning more between samples is too coarse to shift in time


@dataclass(frozen=True)
class Shifted:
    """The streams at t + tau: attitudes (Rotation, sensor-to-world), omega (N, 3) rad/s body
    axes, and, where there is a trajectory, positions (N, 3) m and velocity (N, 3) m/s; in_gap
    (N,) True where t + tau lies in a gap of the stream or outside it."""

    attitudes: Rotation
    omega: np.ndarray
    positions: np.ndarray | None
    velocity: np.ndarray | None
    in_gap: np.ndarray


class Streams:
    """Interpolants of one recording's attitude stream (and trajectory) on its time axis t (s)."""

    def __init__(self, t: np.ndarray, attitudes: Rotation, trajectory: np.ndarray | None = None):
        self.t = np.asarray(t, dtype=float)
        self._attitudes = attitudes
        self._slerp = None  # made at the first at(): the time-offset fit needs only quaternions_at
        self._quat = None
        dt = np.diff(self.t)
        # per interval: the body rate (body axes) and the velocity that the interpolants follow
        self._omega = (attitudes[:-1].inv() * attitudes[1:]).as_rotvec() / dt[:, None]
        self._traj = None if trajectory is None else np.asarray(trajectory, dtype=float)
        self._vel = None if trajectory is None else np.diff(self._traj, axis=0) / dt[:, None]
        self._gap = dt > GAP * np.median(dt)

    def _locate(self, tau: float, t: np.ndarray | None):
        """The shifted times t + tau held inside the recorded span, the interval i each falls in,
        and in_gap (outside the span or in a gap of the stream)."""
        tq = (self.t if t is None else np.asarray(t, dtype=float)) + tau
        outside = (tq < self.t[0]) | (tq > self.t[-1])
        tq = np.clip(tq, self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        return tq, i, outside | self._gap[i]

    def quaternions_at(self, tau: float, t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The attitudes at t + tau as unit quaternions (N, 4), scalar last, and in_gap (N,):
        what at() gives, on the same geodesic q_i exp(omega_i (t + tau - t_i)), without
        scipy's Rotation objects (their composition costs ~0.8 us a rotation, ~50x numpy's)."""
        tq, i, in_gap = self._locate(tau, t)
        q = self._quaternions()
        return quat_multiply(q[i], quat_from_rotvec(self._omega[i] * (tq - self.t[i])[:, None])), in_gap

    def offset_products(self, lib, tau: float, t: np.ndarray, F: np.ndarray):
        """Through the compiled kernel kinematics.c (lib): (S, K, in_gap), S the attitudes at
        t + tau as quaternions_at gives them, K (4, 4) = sum_i P_i P_i^T with P_i = F_i S_i^-1 (F
        (N, 4) unit quaternions, scalar last), whose top eigenvector is the mean of the P_i
        (scipy's Rotation.mean)."""
        tq, i, in_gap = self._locate(tau, t)
        n = len(tq)
        S, K = np.empty((n, 4)), np.empty((4, 4))
        (F,) = kernels.checked(F=(F, (n, 4)))
        kernels.call(lib, "kin_shifted", n, self._quaternions(), self._omega, self.t, i.astype(np.longlong),
                     np.ascontiguousarray(tq), F, S, K)
        return S, K, in_gap

    def _quaternions(self) -> np.ndarray:
        """The recorded attitudes as quaternions (N, 4), scalar last (Slerp's at its knots, to
        round-off), taken once."""
        if self._quat is None:
            self._quat = np.ascontiguousarray(self._attitudes.as_quat())
        return self._quat

    def at(self, tau: float, t: np.ndarray | None = None) -> Shifted:
        """The streams at the times t + tau (t defaults to the recording's own)."""
        tq, i, in_gap = self._locate(tau, t)
        pos = vel = None
        if self._traj is not None:
            pos = np.column_stack([np.interp(tq, self.t, self._traj[:, a]) for a in range(3)])
            vel = self._vel[i]
        if self._slerp is None:
            self._slerp = Slerp(self.t, self._attitudes)
        return Shifted(self._slerp(tq), self._omega[i], pos, vel, in_gap)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The Hamilton products p q of quaternion arrays (..., 4), scalar last: the rotation p
    after q, as scipy's Rotation p * q (the same numbers to round-off)."""
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    # pw qv + qw pv + pv x qv and pw qw - pv . qv, component by component (np.cross and
    # np.concatenate made the call 2.4x slower at N = 1080)
    out[..., 0] = (pw * qx + qw * px) + (py * qz - pz * qy)
    out[..., 1] = (pw * qy + qw * py) + (pz * qx - px * qz)
    out[..., 2] = (pw * qz + qw * pz) + (px * qy - py * qx)
    out[..., 3] = pw * qw - ((px * qx + py * qy) + pz * qz)
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse of unit quaternions (..., 4), scalar last."""
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), scalar last, of rotation vectors phi (..., 3) rad:
    [sin(a/2) phi/a, cos(a/2)], a = |phi|, with the series of sin(a/2)/a below a = 1e-3."""
    a = np.linalg.norm(phi, axis=-1, keepdims=True)
    small = a < 1e-3
    a2 = a * a
    k = np.where(small, 0.5 - a2 / 48 + a2 * a2 / 3840, np.sin(0.5 * a) / np.where(small, 1.0, a))
    return np.concatenate([k * phi, np.cos(0.5 * a)], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) rad, angle in [0, pi], of unit quaternions (..., 4), scalar
    last: a v/sin(a/2) with a = 2 atan2(|v|, |w|) (q and -q are one rotation), with the series of
    a/sin(a/2) below a = 1e-3."""
    v = np.where(q[..., 3:] < 0, -q[..., :3], q[..., :3])
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    a = 2 * np.arctan2(n, np.abs(q[..., 3:]))
    small = a < 1e-3
    a2 = a * a
    k = np.where(small, 2 + a2 / 12 + 7 * a2 * a2 / 2880, a / np.where(small, 1.0, np.sin(0.5 * a)))
    return k * v


def offset_rotvecs(lib, F: np.ndarray, Q: np.ndarray, S: np.ndarray, in_gap: np.ndarray) -> np.ndarray:
    """The rotation vectors (N, 3) rad of F_i^-1 Q S_i (unit quaternions, scalar last; Q (4,)),
    zero where in_gap, through the compiled kernel kinematics.c (lib): quat_to_rotvec of
    quat_multiply(quat_multiply(quat_conjugate(F), Q), S) to round-off."""
    n = len(F)
    F, Q, S = kernels.checked(F=(F, (n, 4)), Q=(Q, (4,)), S=(S, (n, 4)))
    r = np.empty((n, 3))
    kernels.call(lib, "kin_residual", n, F, Q, S, np.ascontiguousarray(in_gap, dtype=np.uint8), r)
    return r


def tau_grid(t: np.ndarray, bound_s: float) -> np.ndarray:
    """Trial offsets (s): multiples of the median sample interval of t over [-bound_s, bound_s],
    the starting grid of the time-offset fits (their objectives have other minima in tau)."""
    dt = float(np.median(np.diff(t)))
    n = np.floor(bound_s / dt)
    return np.arange(-n, n + 1) * dt


def is_continuous(attitudes: Rotation) -> bool:
    """True when the median turn between successive attitudes is at most CONTINUOUS_STEP_RAD:
    a stream that can be interpolated in time (not independent random attitudes)."""
    if len(attitudes) <= 2:
        return False
    # The turn between unit quaternions p, q (sign-aligned) is 4 atan2(|p - q|, |p + q|): the same
    # angles as (p^-1 q).magnitude() to 1e-15 rad, without composing (54 -> 12 ms at 10^5).
    q = attitudes.as_quat()
    p, q = q[:-1], q[1:] * np.where(np.einsum("ij,ij->i", q[:-1], q[1:]) < 0, -1.0, 1.0)[:, None]
    turn = 4 * np.arctan2(np.linalg.norm(p - q, axis=1), np.linalg.norm(p + q, axis=1))
    return float(np.median(turn)) <= CONTINUOUS_STEP_RAD


def delayed(attitudes: Rotation, t: np.ndarray, delay_s: float) -> Rotation:
    """The attitude stream as a recorder with a lag delay_s (s) reports it: at t, the true
    attitude at t - delay_s (held at the first one before the start)."""
    return Streams(t, attitudes).at(-delay_s).attitudes
