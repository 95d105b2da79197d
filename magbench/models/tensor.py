"""Gradient tensor from a cross array and its invariants (the paper's eq. 13-18).

Conventions: G[i, j] = dB_i / dx_j in nT/m, body frame. The x pair (Mag1, Mag3) measures the
column dB/dx = (B_xx, B_yx, B_zx), the y pair (Mag2, Mag4) the column dB/dy = (B_xy, B_yy, B_zy).
The rest follows from a source-free field (curl- and divergence-free): G is symmetric and
traceless, so B_xz = B_zx, B_yz = B_zy, B_zz = -(B_xx + B_yy). B_xy is measured twice (B_yx by the
x pair, B_xy by the y pair); by default the two are averaged, which is what reproduces the paper's
theoretical C_T of 221.025 nT/m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import pair_baselines

BXY_CHOICES = ("mean", "x-pair", "y-pair")


@dataclass(frozen=True)
class RelativeCalibration:
    """The paper's 24 calibration numbers (eq. 13-14).

    Sensor 3 (4) is mapped into the frame of reference sensor 1 (2): B_m1 ~ T13 B_m3 + E13 in a
    uniform field. T13, T24: 3x3, dimensionless; E13, E24: 3-vectors in nT.
    """

    T13: np.ndarray
    E13: np.ndarray
    T24: np.ndarray
    E24: np.ndarray

    @classmethod
    def identity(cls) -> "RelativeCalibration":
        """No calibration: the raw differences."""
        return cls(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3))

    def as_vector(self) -> np.ndarray:
        """(24,) = T13 row-major, E13, T24 row-major, E24."""
        return np.concatenate([self.T13.ravel(), self.E13, self.T24.ravel(), self.E24])

    @classmethod
    def from_sensors(cls, A: np.ndarray, o: np.ndarray) -> "RelativeCalibration":
        """The paper's eq. (13)-(15) from the four sensors' models B_m = A_k B + o_k:
        T13 = A1 A3^-1, E13 = o1 - T13 o3 (nT), T24 = A2 A4^-1, E24 = o2 - T24 o4 (nT)."""
        if np.shape(A)[0] != 4:
            raise ValueError("T13/E13/T24/E24 are defined for a 4-sensor cross")
        T13 = A[0] @ np.linalg.inv(A[2])
        T24 = A[1] @ np.linalg.inv(A[3])
        return cls(T13, o[0] - T13 @ o[2], T24, o[1] - T24 @ o[3])

    @classmethod
    def from_vector(cls, x) -> "RelativeCalibration":
        x = np.asarray(x, dtype=float)
        return cls(x[0:9].reshape(3, 3), x[9:12].copy(), x[12:21].reshape(3, 3), x[21:24].copy())

    def as_dict(self) -> dict[str, list]:
        return {"T13": self.T13.tolist(), "E13": self.E13.tolist(),
                "T24": self.T24.tolist(), "E24": self.E24.tolist()}


def gradient_columns(measurements: np.ndarray, cal: RelativeCalibration, d13_m: float,
                     d24_m: float) -> tuple[np.ndarray, np.ndarray]:
    """dB/dx and dB/dy columns (N, 3) nT/m from readings (N, 4, 3) nT, eq. (13)-(14)."""
    m = measurements
    dBdx = (m[:, 0] - m[:, 2] @ cal.T13.T - cal.E13) / d13_m
    dBdy = (m[:, 1] - m[:, 3] @ cal.T24.T - cal.E24) / d24_m
    return dBdx, dBdy


def full_tensor(dBdx: np.ndarray, dBdy: np.ndarray, bxy: str = "mean") -> np.ndarray:
    """Symmetric, traceless G (N, 3, 3) nT/m from the two measured columns."""
    if bxy == "mean":
        b_xy = 0.5 * (dBdx[:, 1] + dBdy[:, 0])
    elif bxy == "x-pair":
        b_xy = dBdx[:, 1]
    elif bxy == "y-pair":
        b_xy = dBdy[:, 0]
    else:
        raise ValueError(f"bxy must be one of {BXY_CHOICES}, got {bxy!r}")
    G = np.empty((dBdx.shape[0], 3, 3))
    G[:, 0, 0] = dBdx[:, 0]
    G[:, 1, 1] = dBdy[:, 1]
    G[:, 2, 2] = -(dBdx[:, 0] + dBdy[:, 1])
    G[:, 0, 1] = G[:, 1, 0] = b_xy
    G[:, 0, 2] = G[:, 2, 0] = dBdx[:, 2]
    G[:, 1, 2] = G[:, 2, 1] = dBdy[:, 2]
    return G


def array_tensor(measurements: np.ndarray, positions_m: np.ndarray,
                 cal: RelativeCalibration | None = None, bxy: str = "mean") -> np.ndarray:
    """The calibrated tensor G (N, 3, 3) nT/m of a cross array; cal=None gives the raw tensor."""
    d13, d24 = pair_baselines(positions_m)
    return full_tensor(*gradient_columns(measurements, cal or RelativeCalibration.identity(), d13, d24), bxy)


def invariants(G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """I0 = tr G, I1 = sum of the principal 2x2 minors, I2 = det G, eq. (16)-(17).

    For a symmetric tensor I1 = Bxx Byy + Byy Bzz + Bzz Bxx - Bxy^2 - Byz^2 - Bzx^2 (nT^2/m^2).
    """
    I0 = np.trace(G, axis1=1, axis2=2)
    I1 = (G[:, 0, 0] * G[:, 1, 1] + G[:, 1, 1] * G[:, 2, 2] + G[:, 2, 2] * G[:, 0, 0]
          - G[:, 0, 1] * G[:, 1, 0] - G[:, 1, 2] * G[:, 2, 1] - G[:, 2, 0] * G[:, 0, 2])
    I2 = np.linalg.det(G)
    return I0, I1, I2


def c_t(G: np.ndarray) -> np.ndarray:
    """C_T = sqrt(sum_ij G_ij^2) in nT/m, eq. (18); equals sqrt(-2 I1) for symmetric traceless G."""
    return np.sqrt(np.einsum("nij,nij->n", G, G))


def ct_stats(ct: np.ndarray) -> tuple[float, float]:
    """(mean, RMS about the mean) of a C_T series, nT/m: the paper's Table 3 statistics."""
    mean = float(np.mean(ct))
    return mean, float(np.sqrt(np.mean((ct - mean) ** 2)))
