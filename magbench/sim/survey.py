"""Survey line (the paper's Fig. 11): what a calibration buys when looking for a target.

The calibrated array (the same sensors, i.e. the same A_k, o_k as in the calibration trial) is
walked along a straight line over the survey's targets, with a sway of its attitude. Each
estimator's calibration is applied to the survey readings, and we report the C_T profile, the
position error of its peak, a peak-to-background ratio and the tensor error along the line.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..analysis.metrics import tensor_rmse
from ..io.data import ArrayData, Truth
from ..models.tensor import array_tensor, c_t
from .fields import Field, geomagnetic_of
from .sensors import measure

_STREAM_SURVEY_NOISE = 4


def along_line(spec) -> tuple[np.ndarray, np.ndarray]:
    """Array-centre positions (N, 3) m and their along-line coordinate s (N,) m from the start."""
    s = np.linspace(0.0, float(np.linalg.norm(spec.end - spec.start)), spec.samples)
    u = (spec.end - spec.start) / np.linalg.norm(spec.end - spec.start)
    return spec.start + np.outer(s, u), s


def attitudes(spec, s: np.ndarray) -> Rotation:
    """Roll, pitch, yaw sways of amplitude sway_deg with periods 1, 1.3, 1.7 x sway_period_m."""
    a = np.deg2rad(spec.sway_deg)
    k = 2 * np.pi / spec.sway_period_m
    roll, pitch, yaw = a * np.sin(k * s), a * np.sin(k * s / 1.3 + 1.0), a * np.sin(k * s / 1.7 + 2.0)
    return Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))


def simulate_survey(scn, truth: Truth, seed: int) -> tuple[ArrayData, np.ndarray]:
    """Survey readings of the trial's sensors (truth.A, truth.o) -> (ArrayData, s in m)."""
    spec = scn.survey
    centers, s = along_line(spec)
    att = attitudes(spec, s)
    R = att.as_matrix()
    field = Field(geomagnetic_of(scn.field.geomagnetic), spec.targets)
    pos_world = centers[:, None, :] + np.einsum("nij,kj->nki", R, scn.array.positions)
    B_true = np.einsum("nji,nkj->nki", R, field.B(pos_world))
    G_true = np.stack([R[i].T @ field.gradient(centers[i]) @ R[i] for i in range(len(s))])
    noise = scn.sensor_errors.noise_rms_nT * np.random.default_rng([seed, _STREAM_SURVEY_NOISE]).standard_normal(
        B_true.shape)
    meas = measure(truth.A, truth.o, B_true) + noise
    data = ArrayData(meas, scn.array.positions.copy(), s.copy(), att, Truth(truth.A, truth.o, B_true, G_true),
                     name=f"{scn.name}-survey", seed=seed)
    return data, s


def target_coordinate(spec) -> float:
    """Along-line coordinate (m) of the first target's foot point on the line."""
    u = (spec.end - spec.start) / np.linalg.norm(spec.end - spec.start)
    return float((spec.targets[0].position - spec.start) @ u)


def profile_metrics(ct: np.ndarray, s: np.ndarray, s_target: float, beyond_m: float) -> dict[str, float]:
    """Peak position error (m) and peak-to-background ratio of a C_T profile (nT/m).

    Background: samples farther than beyond_m from the target; its level is the median and its
    spread 1.4826 x the median absolute deviation (a robust standard deviation). The ratio is
    (peak - background level) / spread: how many noise levels the target stands out by.
    """
    bg = np.abs(s - s_target) > beyond_m
    level = float(np.median(ct[bg])) if bg.any() else math.nan
    spread = float(1.4826 * np.median(np.abs(ct[bg] - level))) if bg.any() else math.nan
    near = ~bg
    i = int(np.flatnonzero(near)[np.argmax(ct[near])]) if near.any() else int(np.argmax(ct))
    # The peak over the whole line: a target hidden in the background shows as a far-off peak.
    j = int(np.argmax(ct - level))
    return {"peak_err_m": float(abs(s[j] - s_target)),
            "pbr": float((ct[i] - level) / spread) if spread and spread > 0 else math.nan}


def evaluate_survey(result, data: ArrayData, s: np.ndarray, spec) -> tuple[dict, np.ndarray]:
    """Survey metrics of one calibration (None: raw) and its C_T profile."""
    G = array_tensor(data.measurements, data.positions, None if result is None else result.params)
    ct = c_t(G)
    m = profile_metrics(ct, s, target_coordinate(spec), spec.background_beyond_m)
    return {"survey_peak_err_m": m["peak_err_m"], "survey_pbr": m["pbr"],
            "survey_tensor_rmse": tensor_rmse(G, data.truth.G_true)}, ct
