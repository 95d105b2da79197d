"""Scores of a calibration on the survey line (the paper's Fig. 11): its C_T profile, the
position error of the profile's peak, a peak-to-background ratio and the tensor error along the
line. Scoring is analysis (sim/survey.py only makes the line's readings), so it may use metrics.
"""

from __future__ import annotations

import math

import numpy as np

from ..io.data import ArrayData
from ..models.tensor import array_tensor, c_t
from ..sim.survey import target_coordinate
from .metrics import tensor_rmse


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
