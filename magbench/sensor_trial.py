"""One trial of per-sensor calibration: a one-sensor recording (real) or simulation.

Real recordings have no truth, so every estimator is scored by what the physics demands of a
good calibration, on the samples it was fitted to and on held-out blocks of the same recording
(over-fitting shows as a gap between the two):

- mag_rms: RMS of |B_cal| - reference (nT). Reference: the scalar magnetometer where the data
  has one, else the magnitude the estimator fixed (its field_nT), else the mean |B_cal| of the
  fitted samples.
- world_rms (data with attitudes): RMS over samples and axes of R_k B_cal,k - b_w (nT), the
  calibrated field turned into the world frame against one constant vector b_w (the
  estimator's own, else the mean over the fitted samples). A calibration blind to rotation
  (determines_rotation False) is first turned by the constant rotation that best fits its
  fitted samples to one world vector (metrics.align_to_world).
The raw readings are scored the same way (the _raw columns). Simulated data add truth:
field_rmse (nT, after the best rotation for estimators that cannot fix it) and err_offset
(|o - o_true|, nT).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import MagbenchInputError
from .estimators import make_estimator
from .metrics import align_to_world, field_rmse, magnitude_rms, world_rms

NAN = math.nan
SERIES_POINTS = 2000  # |B| along the recording, decimated for the figure and the journal


def holdout_split(t: np.ndarray, block_s: float, every: int, fold: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit, holdout) sample indices: blocks of block_s seconds, block i held out when
    i % every == fold; every == 0: all samples fitted, none held out."""
    n = len(t)
    if every == 0:
        return np.arange(n), np.arange(0)
    block = np.floor((t - t[0]) / block_s).astype(int)
    held = block % every == fold % every
    return np.flatnonzero(~held), np.flatnonzero(held)


def noise_floor(B: np.ndarray) -> float:
    """White-noise level per axis (nT) from first differences, sqrt(mean(dB^2) / 2): no
    calibration can score below it. An upper bound where the field changes between samples."""
    return float(np.sqrt(np.mean(np.diff(B, axis=0) ** 2) / 2)) if len(B) > 1 else NAN


def _rms(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(v ** 2))) if v.size else NAN


def _scores(B_fit, B_hold, fit, hold, ref_fit, ref_hold, b_world) -> dict:
    """mag_rms and world_rms of one sensor's fields on the fit and hold-out samples."""
    out = {"mag_rms_fit": magnitude_rms(B_fit, ref_fit),
           "mag_rms_holdout": magnitude_rms(B_hold, ref_hold) if hold.n_samples else NAN,
           "world_rms_fit": NAN, "world_rms_holdout": NAN}
    if fit.attitudes is not None:
        out["world_rms_fit"] = world_rms(B_fit, fit.attitudes, b_world)
        if hold.n_samples:
            out["world_rms_holdout"] = world_rms(B_hold, hold.attitudes, b_world)
    return out


def _evaluate(B_fit_all, B_hold_all, fit, hold, fixed_F, fixed_b, align: bool = False) -> dict:
    """Scores over all sensors (RMS across sensors). B_*_all: (N, K, 3) nT calibrated (or raw).
    fixed_F / fixed_b: per-sensor magnitude / world vector the estimator fixed, or None.
    align: turn each sensor's calibrated frame by the rotation that best fits the fitted
    samples to one world vector (for calibrations blind to rotation) before the world scores."""
    per = []
    for k in range(B_fit_all.shape[1]):
        Bf, Bh = B_fit_all[:, k], B_hold_all[:, k]
        if align and fit.attitudes is not None:
            Q, _ = align_to_world(Bf, fit.attitudes)
            Bf, Bh = Q.apply(Bf), (Q.apply(Bh) if len(Bh) else Bh)
        if fit.scalar is not None:
            rf, rh = fit.scalar, hold.scalar
        else:
            F = fixed_F[k] if fixed_F is not None else float(np.mean(np.linalg.norm(Bf, axis=1)))
            rf = rh = F
        b = None
        if fit.attitudes is not None:
            b = np.asarray(fixed_b[k]) if fixed_b is not None else fit.attitudes.apply(Bf).mean(axis=0)
        per.append(_scores(Bf, Bh, fit, hold, rf, rh, b))
    return {key: _rms([p[key] for p in per]) for key in per[0]}


def _truth_scores(B_all, data, align: bool) -> dict:
    if data.truth is None or data.truth.B_true is None:
        return {"field_rmse": NAN}
    return {"field_rmse": _rms([field_rmse(B_all[:, k], data.truth.B_true[:, k], align)
                                for k in range(data.n_sensors)])}


def _series(data, B_all) -> np.ndarray:
    step = max(1, data.n_samples // SERIES_POINTS)
    return np.linalg.norm(B_all[::step, 0], axis=1)


def run_sensor_trial(scn, specs, seed: int, keep_series: bool = False):
    """All estimators on one trial of a one-sensor scenario -> (rows, estimates, series)."""
    from .runner import ACCURACY_COLUMNS, failed_fields, label, result_fields
    from .simulate import simulate

    data = simulate(scn, seed)
    rec = scn.recording
    if rec is not None:
        fit_idx, hold_idx = holdout_split(data.t, rec.holdout_block_s, rec.holdout_every, seed - scn.seed)
    else:
        fit_idx, hold_idx = np.arange(data.n_samples), np.arange(0)
    fit, hold = data.take(fit_idx), data.take(hold_idx)
    raw = _evaluate(fit.measurements, hold.measurements, fit, hold, None, None)
    ref = {k.replace("_fit", "_raw_fit").replace("_holdout", "_raw_holdout"): v for k, v in raw.items()}
    ref["field_rmse_raw"] = _truth_scores(data.measurements, data, False)["field_rmse"]
    ref["dropped_rows"] = data.meta.get("dropped_rows", 0)
    # Simulation: the scenario's noise; a recording: estimated from first differences.
    simulated = rec is None and getattr(scn.motion, "protocol", None) != "recorded"
    # Simulated data: the scenario's white noise; recorded data: estimated from the readings.
    ref["noise_floor"] = scn.sensor_errors.noise_rms_nT if simulated else noise_floor(data.measurements)
    base = {"scenario": scn.name, "seed": seed, "n_samples": data.n_samples, "n_fit": fit.n_samples,
            "n_holdout": hold.n_samples, **ref}
    series = None
    if keep_series:
        step = max(1, data.n_samples // SERIES_POINTS)
        series = {"t": data.t[::step], "raw": _series(data, data.measurements)}
        if data.truth is not None and data.truth.B_true is not None:
            series["theory"] = _series(data, data.truth.B_true)
        if data.scalar is not None:
            series["scalar reference"] = data.scalar[::step]
        series["holdout"] = np.isin(np.arange(data.n_samples), hold_idx)[::step].astype(float)
    rows, estimates = [], []
    for spec in specs:
        name = label(spec)
        row = dict(base, estimator=name)
        try:
            est = make_estimator(spec.name, spec.options, spec.where or name)
            if est.kind != "sensor":
                raise MagbenchInputError(f"{name}: calibrates a 4-sensor cross (T13/E13/T24/E24); this scenario has "
                                         f"{data.n_sensors} sensor(s): use a per-sensor estimator (sphere-fit, "
                                         "attitude-fit, scalar-fit)")
            res = est.fit(fit)
            fields = result_fields(res, f"{scn.name}, seed {seed}, {name}")
            finite, status = res.finite(), fields["status"]
            row.update(fields, c=NAN, **{k: NAN for k in ACCURACY_COLUMNS})
            if finite:
                B_all = res.calibrated(data)
                blind = not getattr(est, "determines_rotation", False)
                row.update(_evaluate(B_all[fit_idx], B_all[hold_idx], fit, hold, res.extra.get("field_nT"),
                                     None if blind else res.extra.get("b_world_nT"), align=blind))
                row.update(_truth_scores(B_all, data, blind))
                if data.truth is not None:
                    row["err_offset"] = _rms([np.linalg.norm(s.o - data.truth.o[k])
                                              for k, s in enumerate(res.sensors)])
                if keep_series and status != "failed":
                    series[name] = _series(data, B_all)
            estimates.append({"estimator": name, "seed": seed, "status": status,
                              "sensors": [s.as_dict() for s in res.sensors or ()],
                              **{k: res.extra[k] for k in ("field_nT", "b_world_nT") if k in res.extra}})
        except Exception as exc:  # one failing estimator must not end the run
            row.update(failed_fields(exc, f"{scn.name}, seed {seed}, {name}"))
        rows.append(row)
    return rows, estimates, series
