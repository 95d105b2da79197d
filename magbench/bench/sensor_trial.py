"""One trial of the 'sensor' problem kind: per-sensor calibration of a one-sensor recording
(real) or simulation, or of each sensor of an array other than the 4-sensor cross.

Real recordings have no truth, so every estimator is scored by what the physics demands of a
good calibration, on the samples it was fitted to and on held-out blocks of the same recording
(over-fitting shows as a gap between the two):

- mag_rms: RMS of |B_cal| - reference (nT). Reference: the scalar magnetometer where the data
  has one, else the magnitude of the estimator's world field (|b0 + G (p - p_mean)|, or the
  field_nT it fixed), else the mean |B_cal| of the fitted samples.
- world_rms (data with attitudes): RMS over samples and axes of R_k B_cal,k - b_w,k (nT), the
  calibrated field turned into the world frame against the estimator's world field: its own
  model where it has one (attitudes read at t + tau, b_w = b0 + G (p - p_mean) at the recorded
  position; attitude-fit), else one constant vector (the mean over the fitted samples). A
  calibration blind to rotation (determines_rotation False) is first turned by the constant
  rotation that best fits its fitted samples to one world vector (metrics.align_to_world).
The raw readings are scored the same way (the _raw columns). Simulated data add truth:
field_rmse (nT, after the best rotation for estimators that cannot fix it), err_offset
(|o - o_true|, nT), err_soft_iron (||M - M_true||_F / ||M_true|| in %, M_true = A^-1, after the
best rotation for rotation-blind estimators), err_gyro_bias (rad/s) and err_time_offset (ms,
against motion.attitude_delay_s) where the estimator reports them.
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis import registry
from ..analysis.crlb import magnitude_crlb
from ..analysis.metrics import align_to_world, field_rmse, magnitude_rms, soft_iron_error, stream_fields, world_rms
from ..models.kinematics import Streams
from ..sim.simulate import simulate
from .options import RunOptions
from .trial import label, make_and_fit, result_fields

KIND = "sensor"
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


def _scores(B_fit, B_hold, ref_fit, ref_hold, world) -> dict:
    """mag_rms and world_rms of one sensor's fields on the fit and hold-out samples; world:
    (attitudes fit, attitudes hold-out, b_w fit, b_w hold-out) or None without attitudes."""
    out = {"mag_rms_fit": magnitude_rms(B_fit, ref_fit),
           "mag_rms_holdout": magnitude_rms(B_hold, ref_hold) if len(B_hold) else NAN,
           "world_rms_fit": NAN, "world_rms_holdout": NAN}
    if world is not None:
        att_fit, att_hold, b_fit, b_hold = world
        out["world_rms_fit"] = world_rms(B_fit, att_fit, b_fit)
        if len(B_hold):
            out["world_rms_holdout"] = world_rms(B_hold, att_hold, b_hold)
    return out


def world_model(data, fit_idx, hold_idx, res, k: int):
    """The world in which sensor k's calibrated field is scored: (attitudes fit, hold-out,
    b_w fit, hold-out), from the estimator's own time offset and world field (res.time_offsets,
    res.world_fields: b0 + G (p - p_mean)), else the recorded attitudes at t and b_w None (the
    mean over the fitted samples). None without attitudes; res None: no model of the estimator."""
    if data.attitudes is None:
        return None
    offset = res.time_offsets[k] if res is not None and res.time_offsets else None
    world = res.world_fields[k] if res is not None and res.world_fields else None
    tau = None if offset is None else offset.tau_s
    b0 = None if world is None else world.b0_nT
    G = None if world is None else world.gradient_nT_per_m
    if tau is None and G is None:
        att = data.attitudes
        b = None if b0 is None else np.broadcast_to(np.asarray(b0, dtype=float), (data.n_samples, 3))
    else:
        s = Streams(data.t, data.attitudes, data.trajectory).at(tau or 0.0)
        att, b = s.attitudes, np.broadcast_to(np.asarray(b0, dtype=float), (data.n_samples, 3))
        if G is not None:
            b = b + (s.positions - np.asarray(world.trajectory_mean_m)) @ np.asarray(G).T
    return (att[fit_idx], att[hold_idx] if len(hold_idx) else None,
            None if b is None else b[fit_idx], None if b is None else b[hold_idx])


def _world_estimates(worlds) -> dict:
    """estimates.json's field_nT (and b_world_nT where fitted) per sensor, from the result's
    world fields."""
    if not worlds or any(w is None for w in worlds):
        return {}
    out = {"field_nT": [w.field_nT for w in worlds]}
    if any(w.b0_nT is not None for w in worlds):
        out["b_world_nT"] = [None if w.b0_nT is None else w.b0_nT.tolist() for w in worlds]
    return out


def _evaluate(B_all, data, fit_idx, hold_idx, fixed_F, res=None, align: bool = False) -> dict:
    """Scores over all sensors (RMS across sensors). B_all: (N, K, 3) nT calibrated (or raw).
    fixed_F: per-sensor magnitude the estimator fixed, or None; res: the estimator's result
    (its world model, see world_model), or None. align: turn each sensor's calibrated
    frame by the rotation that best fits the fitted samples to one world vector (for
    calibrations blind to rotation) before the world scores."""
    per = []
    for k in range(B_all.shape[1]):
        Bf, Bh = B_all[fit_idx, k], B_all[hold_idx, k]
        world = world_model(data, fit_idx, hold_idx, res, k)
        if align and world is not None:
            Q, _ = align_to_world(Bf, world[0])
            Bf, Bh = Q.apply(Bf), (Q.apply(Bh) if len(Bh) else Bh)
        if data.scalar is not None:
            rf, rh = data.scalar[fit_idx], data.scalar[hold_idx]
        elif world is not None and world[2] is not None:  # the estimator's own world field, |b_w,k|
            rf, rh = np.linalg.norm(world[2], axis=1), np.linalg.norm(world[3], axis=1)
        else:
            F = fixed_F[k] if fixed_F is not None else float(np.mean(np.linalg.norm(Bf, axis=1)))
            rf = rh = F
        if world is not None and world[2] is None:
            b = world[0].apply(Bf).mean(axis=0)
            world = (world[0], world[1], b, b)
        per.append(_scores(Bf, Bh, rf, rh, world))
    return {key: _rms([p[key] for p in per]) for key in per[0]}


def _truth_scores(B_all, data, align: bool) -> dict:
    if data.truth is None or data.truth.B_true is None:
        return {"field_rmse": NAN}
    return {"field_rmse": _rms([field_rmse(B_all[:, k], data.truth.B_true[:, k], align)
                                for k in range(data.n_sensors)])}


def _truth_errors(res, truth, blind: bool) -> dict:
    """Errors against a simulation's truth: hard iron (nT), soft iron (%), gyro bias (rad/s),
    RMS over sensors where there are several (the time offset's: metrics.stream_fields)."""
    out = {"err_offset": _rms([np.linalg.norm(s.o - truth.o[k]) for k, s in enumerate(res.sensors)]),
           "err_soft_iron": _rms([100 * soft_iron_error(s.M, np.linalg.inv(truth.A[k]), blind)
                                  for k, s in enumerate(res.sensors)])}
    bias = res.gyro_bias_rad_s
    if bias is not None and truth.gyro_bias is not None:
        out["err_gyro_bias"] = float(np.linalg.norm(np.asarray(bias, dtype=float) - truth.gyro_bias))  # one gyro
    return out


def _magnitude_bound(data, noise_nT: float) -> float:
    """The hard-iron CRLB (nT, RMS over sensors) of the magnitude model (sphere-fit's, |B0|
    known) at a simulation's truth; NaN for recordings or noise-free data."""
    t = data.truth
    if t is None or t.B_true is None or not noise_nT > 0:
        return NAN
    return _rms([magnitude_crlb(t.B_true[:, k], t.A[k], t.o[k], noise_nT).o_nT for k in range(data.n_sensors)])


def _series(data, B_all) -> np.ndarray:
    step = max(1, data.n_samples // SERIES_POINTS)
    return np.linalg.norm(B_all[::step, 0], axis=1)


def run_sensor_trial(scn, specs, seed: int, keep_series: bool = False, options: RunOptions | None = None):
    """All estimators on one trial of a one-sensor scenario -> (rows, estimates, series)."""
    options = options or RunOptions()
    data = simulate(scn, seed, options.data_dir)
    rec = scn.recording
    if rec is not None:
        fit_idx, hold_idx = holdout_split(data.t, rec.holdout_block_s, rec.holdout_every, seed - scn.seed)
    else:
        fit_idx, hold_idx = np.arange(data.n_samples), np.arange(0)
    fit, hold = data.take(fit_idx), data.take(hold_idx)
    raw = _evaluate(data.measurements, data, fit_idx, hold_idx, None)
    ref = {k.replace("_fit", "_raw_fit").replace("_holdout", "_raw_holdout"): v for k, v in raw.items()}
    ref["field_rmse_raw"] = _truth_scores(data.measurements, data, False)["field_rmse"]
    noise_nT = scn.sensor_errors.noise_rms_nT if rec is None else NAN  # a recording has no simulated noise
    ref["crlb_offset_magnitude"] = _magnitude_bound(data, noise_nT)
    ref["dropped_rows"] = data.meta.get("dropped_rows", 0)
    # Simulation: the scenario's noise; a recording: estimated from first differences.
    simulated = rec is None and getattr(scn.motion, "protocol", None) != "recorded"
    # Simulated data: the scenario's white noise; recorded data: estimated from the readings.
    ref["noise_floor"] = noise_nT if simulated else noise_floor(data.measurements)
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
        where = f"{scn.name}, seed {seed}, {name}"
        est, res, failed = make_and_fit(spec, fit, where, options)
        rows.append(row)  # filled in below
        if failed is not None:
            row.update(failed)
            continue
        fields = result_fields(res, where)
        finite, status = res.finite(), fields["status"]
        row.update(fields)
        row.update(stream_fields(res, data.truth if finite else None))
        worlds = res.world_fields or ()
        if finite:
            B_all = res.calibrated(data)
            blind = not est.determines_rotation
            fixed_F = [w.field_nT for w in worlds] if worlds and all(w is not None for w in worlds) else None
            row.update(_evaluate(B_all, data, fit_idx, hold_idx, fixed_F, None if blind else res, align=blind))
            row.update(_truth_scores(B_all, data, blind))
            if data.truth is not None:
                row.update(_truth_errors(res, data.truth, blind))
            row.update(registry.computed(KIND, res, data))
            if keep_series and status != "failed":
                series[name] = _series(data, B_all)
        estimates.append({"estimator": name, "seed": seed, "status": status,
                          "sensors": [s.as_dict() for s in res.sensors or ()], **_world_estimates(worlds)})
    return rows, estimates, series
