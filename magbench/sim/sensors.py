"""Error model of one 3-axis fluxgate in the array: the paper's eq. (1)-(10).

A sensor k measures, in its own axes,

    B_m = R M_s M_o M_f (B_t + b) + h  =  A B_t + o,      A = R M_s M_o M_f,  o = A b + h

with B_t the true field in the array (body) frame, all fields in nT:

- M_f = diag(1+s_x, 1+s_y, 1+s_z)          scale factor, eq. (1)
- M_o = Rz(alpha) Ry(beta) Rx(gamma)       "non-orthogonality" as the paper writes it, eq. (3)
- b                                       zero offset (nT), added before M, eq. (5)
- M_s = I + S                             soft iron, eq. (7)
- h                                       hard iron (nT), added after M, eq. (8)
- R                                       misalignment of the sensor in the array, eq. (9)-(10)

The paper's eq. (3) is a product of three rotations, so its M_o is orthogonal: it turns the
sensor axes rather than shearing them. We keep the paper's model (it is what the reference
numbers were made with); a shear would only change A, which every estimator treats as a general
3x3 matrix anyway. The paper's eq. (9) is not a rotation as printed; R here is the proper
rotation Rz(eps_z) Ry(eps_y) Rx(eps_x) (its first-order form is the one in paper.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..io.error_terms import ERROR_TERMS


@dataclass(frozen=True)
class SensorErrors:
    """The error terms of K sensors, in the units of ERROR_TERMS (%, deg, nT).

    Each array has shape (K, *term.shape); a term that is off is all zeros.
    """

    scale: np.ndarray
    nonorthogonality: np.ndarray
    offset: np.ndarray
    soft_iron: np.ndarray
    hard_iron: np.ndarray
    misalignment: np.ndarray

    @property
    def n_sensors(self) -> int:
        return self.scale.shape[0]

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Composed model of every sensor: A (K, 3, 3) dimensionless and o (K, 3) nT."""
        A = np.empty((self.n_sensors, 3, 3))
        o = np.empty((self.n_sensors, 3))
        for k in range(self.n_sensors):
            A[k], o[k] = compose(
                scale=self.scale[k],
                nonorthogonality_deg=self.nonorthogonality[k],
                offset_nT=self.offset[k],
                soft_iron=self.soft_iron[k],
                hard_iron_nT=self.hard_iron[k],
                misalignment_deg=self.misalignment[k],
            )
        return A, o

    def as_dict(self) -> dict[str, list]:
        return {name: getattr(self, name).tolist() for name in ERROR_TERMS}


def rotation_zyx(angles_deg) -> np.ndarray:
    """Rz(a_z) Ry(a_y) Rx(a_x) for angles (a_x, a_y, a_z) in degrees (active rotations)."""
    ax, ay, az = np.deg2rad(np.asarray(angles_deg, dtype=float))
    # Intrinsic Z-Y-X Euler angles give exactly the product Rz Ry Rx.
    return Rotation.from_euler("ZYX", [az, ay, ax]).as_matrix()


def compose(
    *,
    scale=(0.0, 0.0, 0.0),
    nonorthogonality_deg=(0.0, 0.0, 0.0),
    offset_nT=(0.0, 0.0, 0.0),
    soft_iron=((0.0, 0.0, 0.0),) * 3,
    hard_iron_nT=(0.0, 0.0, 0.0),
    misalignment_deg=(0.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """A and o of eq. (10) for one sensor, B_m = A B_t + o.

    scale: (s_x, s_y, s_z) in percent; nonorthogonality_deg: (alpha, beta, gamma) of M_o in
    degrees, alpha about z, beta about y, gamma about x; offset_nT: b in nT; soft_iron: S (3x3)
    in percent, M_s = I + S/100; hard_iron_nT: h in nT; misalignment_deg: (eps_x, eps_y, eps_z)
    in degrees.
    """
    M_f = np.diag(1.0 + np.asarray(scale, dtype=float) / 100.0)
    alpha, beta, gamma = np.asarray(nonorthogonality_deg, dtype=float)
    M_o = rotation_zyx([gamma, beta, alpha])
    M_s = np.eye(3) + np.asarray(soft_iron, dtype=float) / 100.0
    R = rotation_zyx(misalignment_deg)
    A = R @ M_s @ M_o @ M_f
    o = A @ np.asarray(offset_nT, dtype=float) + np.asarray(hard_iron_nT, dtype=float)
    return A, o


def measure(A: np.ndarray, o: np.ndarray, B_true: np.ndarray) -> np.ndarray:
    """Noise-free readings B_m = A_k B_t + o_k.

    A: (K, 3, 3); o: (K, 3) nT; B_true: (N, K, 3) nT in the body frame -> (N, K, 3) nT.
    """
    return np.einsum("kij,nkj->nki", A, B_true) + o[None, :, :]
