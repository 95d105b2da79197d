"""Real recordings (BROAD, MagNav) read from the data directory, and what calibration does to them.

Bounds are the measured values (CasADi 3.8.2, SciPy 1.17, this machine) with the margin
stated at each; the physics bounds are the raw scores and the readings' noise floor.
"""

import numpy as np
from scipy.io import loadmat

from magbench.bench import runner
from magbench.io import recordings, scenario

BROAD01 = "broad/01_undisturbed_slow_rotation_A.mat"


def recording_scenario(rec: dict, estimators, trials: int = 1):
    return scenario.from_dict({"name": "real", "trials": trials, "recording": rec, "estimators": estimators})


def row(result, estimator):
    t = result.trials
    return t[t.estimator == estimator].iloc[0]


def test_broad_loader_units_rows_and_time(real_data):
    raw = loadmat(real_data / BROAD01)
    nan_rows = int(np.sum(np.any(np.isnan(raw["opt_quat"]), axis=1)))
    data = recordings.load("broad", real_data / BROAD01)
    assert data.n_sensors == 1 and data.attitudes is not None and data.scalar is None
    assert data.meta["dropped_rows"] == nan_rows == 162
    assert data.n_samples + nan_rows == len(raw["imu_mag"])
    # µT -> nT: an Earth field indoors, 43.2 µT mean here; anything outside 20-70 µT is a unit error.
    assert 20_000 < np.mean(np.linalg.norm(data.measurements[:, 0], axis=1)) < 70_000
    assert np.allclose(np.diff(data.t).min(), 1 / 285.7142857142857)
    moving = recordings.load("broad", real_data / BROAD01, movement_only=True)
    mask = np.ravel(raw["movement"]) > 0
    assert moving.n_samples == int(np.sum(mask & ~np.any(np.isnan(raw["opt_quat"]), axis=1)))


def test_broad_quaternions_are_sensor_to_world(real_data):
    """Read as sensor-to-world the attitudes make the field one world vector to ~1 µT; the
    inverse reading leaves no consistent field at all (measured 1.07 µT against 216 µT)."""
    from dataclasses import replace

    from magbench.analysis.metrics import world_rms
    from magbench.estimators import make_estimator

    data = recordings.load("broad", real_data / BROAD01, stride=4)
    scores = []
    for att in (data.attitudes, data.attitudes.inv()):
        d = replace(data, attitudes=att)
        res = make_estimator("attitude-fit", {"time_offset": False, "gradient": "none"}).fit(d)
        scores.append(world_rms(res.calibrated(d)[:, 0], att, res.world_fields[0].b0_nT))
    assert scores[0] < 1_200 and scores[1] > 20 * scores[0], scores


BROAD06 = "broad/06_undisturbed_fast_rotation_A.mat"
UNIFORM = "attitude-fit[gradient=none,time_offset=False]"


def test_broad_rotation_attitude_fit_reaches_about_1_uT_with_its_holdout(real_data):
    """Trial 01, fold 0, the uniform-field model without a time offset. Measured: world RMS
    1065 nT on the fitted samples, 1111 nT on the held-out blocks; raw |B| spread 1.52 µT,
    noise floor 338 nT."""
    r = runner.run(recording_scenario({"format": "broad", "file": BROAD01},
                                      ["attitude-fit[time_offset=false,gradient=none]", "sphere-fit"]))
    att = row(r, UNIFORM)
    assert att.status == "converged"
    assert att.n_holdout > 0.2 * att.n_samples
    assert att.noise_floor < att.world_rms_fit <= 1_100  # nT: measured 1065
    assert att.world_rms_holdout <= 1_150  # nT: measured 1111, reported next to the fit score
    raw_spread = np.std(np.linalg.norm(recordings.load("broad", real_data / BROAD01).measurements[:, 0], axis=1))
    assert att.world_rms_holdout < raw_spread  # 1.52 µT
    sph = row(r, "sphere-fit")  # blind to rotation: scored after its best rotation
    assert sph.status == "converged" and sph.mag_rms_fit < sph.mag_rms_raw_fit


def test_broad_time_offset_and_gradient_reach_the_issue_bounds(real_data):
    """Issue 19's must-show, fold 0 of trials 01 and 06: attitude-fit with its time offset and
    linear field gradient scores world RMS <= 800 nT (01) and <= 900 nT (06) on the held-out
    blocks (measured 732.7 / 779.5; the uniform model without offset 1111 / 1926), and finds the
    same offset on both trials within 2 ms (measured -14.41 / -15.22 ms)."""
    taus = {}
    for file, bound in ((BROAD01, 800.0), (BROAD06, 900.0)):
        att = row(runner.run(recording_scenario({"format": "broad", "file": file}, ["attitude-fit"])), "attitude-fit")
        assert att.status == "converged", att.message
        assert att.world_rms_holdout <= bound, (file, att.world_rms_holdout)
        assert att.noise_floor < att.world_rms_fit
        assert abs(att.time_offset_ms) < 200 and att.time_offset_se_ms < 2
        assert att.G_se_max > 0 and np.isfinite([att.G_xx, att.G_xy, att.G_xz, att.G_yy, att.G_yz]).all()
        taus[file] = att.time_offset_ms
    assert abs(taus[BROAD01] - taus[BROAD06]) <= 2.0, taus  # ms


def test_attached_magnet_phase_is_explained_by_the_linear_model(real_data):
    """Trial 32, 45-93 s (magnet on the board, 1 cm away): raw world RMS 26.4 µT; hard iron
    plus soft iron bring it to the undisturbed level. Measured 1068 nT fit, 1024 nT hold-out."""
    rec = {"format": "broad", "file": "broad/32_disturbed_attached_magnet_1cm.mat", "window_s": [45, 93],
           "holdout_block_s": 6}
    att = row(runner.run(recording_scenario(rec, ["attitude-fit"])), "attitude-fit")
    assert att.status == "converged"
    assert att.world_rms_raw_fit > 20_000
    assert att.world_rms_fit <= 1_100 and att.world_rms_holdout <= 1_100  # nT


def test_magnav_scalar_fit_against_the_scalar_magnetometer(real_data):
    """MagNav: |B| - scalar reference 3057 nT raw. Measured fold 0: full model 10.3 nT fit,
    24.9 nT hold-out (its Jacobian is rank-deficient: the flight turns the fluxgate through a
    ~30 degree cap); scale-offset 33.2 / 57.3 nT. Bounds: 2x the measurement."""
    data = recordings.load("magnav-tl", real_data / "magnav/test_data_TL.mat")
    assert data.n_samples == 1000 and data.attitudes is None and data.scalar is not None
    r = runner.run(recording_scenario({"format": "magnav-tl", "file": "magnav/test_data_TL.mat"},
                                      ["scalar-fit", "scalar-fit[model=scale-offset]"]))
    full, small = row(r, "scalar-fit"), row(r, "scalar-fit[model=scale-offset]")
    assert full.mag_rms_raw_holdout > 3_000
    assert full.mag_rms_holdout < 50 and small.mag_rms_holdout < 115  # nT
    assert small.status == "converged"
    assert full.jac_rank < full.n_free and "NOT IDENTIFIABLE" in full.message


def test_committed_real_data_scenarios_run(real_data, tmp_path):
    """Every committed real-data scenario loads its files and runs one fold (stride 8: the
    full runs are in results/)."""
    import yaml

    from magbench.bench.testing import SCENARIOS

    for name in ("broad-rotation", "broad-magnet", "broad-stationary-magnet", "magnav-fluxgate"):
        raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
        if raw["recording"]["format"] == "broad":
            raw["recording"]["stride"] = 8
        scn = scenario.from_dict(raw, file=f"{name}.yaml")
        r = runner.run_sweep(scn, seeds=1)
        assert len(r.trials) == len(scn.estimators) * max(1, len(dict(scn.sweep or ()).get("recording.file", [0])))
        assert (r.trials.status != "failed").any(), r.trials.message.tolist()
        assert np.isfinite(r.trials.mag_rms_raw_fit).all()
