"""Array geometry in the body frame (metres, relative to the array centre): pure functions."""

from __future__ import annotations

import numpy as np


def cross_positions(baseline_m: float) -> np.ndarray:
    """The paper's cross (Fig. 2), counter-clockwise: Mag1 +x, Mag2 +y, Mag3 -x, Mag4 -y.

    Each pair (Mag1, Mag3) and (Mag2, Mag4) is `baseline_m` apart, so a sensor sits d/2 from
    the centre. Returns (4, 3) m.
    """
    h = baseline_m / 2.0
    return np.array([[h, 0, 0], [0, h, 0], [-h, 0, 0], [0, -h, 0]], dtype=float)


def pair_baselines(positions_m: np.ndarray) -> tuple[float, float]:
    """(d13, d24) in m: x-separation of Mag1-Mag3 and y-separation of Mag2-Mag4.

    Raises ValueError unless the four sensors form an x pair and a y pair (a cross).
    """
    p = np.asarray(positions_m, dtype=float)
    if p.shape != (4, 3):
        raise ValueError(f"the gradient tensor needs a 4-sensor cross, got {p.shape[0]} sensors")
    d13, d24 = p[0] - p[2], p[1] - p[3]
    # Off-axis separations up to 1e-8 m count as zero (np.allclose's atol, ~25x cheaper here).
    off_axis = np.abs(np.array([d13[1], d13[2], d24[0], d24[2]]))
    if not (d13[0] > 0 and d24[1] > 0 and np.all(off_axis <= 1e-8)):
        raise ValueError("Mag1-Mag3 must be separated along +x and Mag2-Mag4 along +y")
    return float(d13[0]), float(d24[1])
