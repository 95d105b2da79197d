"""Real recordings: the data directory and the loaders of third-party files.

Real-data scenarios name their files relative to a data directory, passed down from the top of
a run (the CLI's ``--data-dir``, default ``MAGBENCH_DATA``). The files are never copied into
this repository; a missing one gives a one-line error that says where to download it.

Loaders (``scipy.io.loadmat``) return single-sensor ArrayData (K = 1, the sensor at the body
origin), so that the single-sensor estimators and the truth-free metrics read them like any
other data:

- BROAD (Laidig et al., Data 6(7), 2021, CC-BY-4.0): ``imu_mag`` µT -> nT, sensor frame;
  ``opt_quat`` (w, x, y, z) as the sensor-to-world rotation (ENU world, optical motion
  capture), ``opt_pos`` (m, world) as the trajectory, ``imu_gyr`` (rad/s, sensor frame) as
  the gyro; rows where the motion capture lost the body (NaN) are dropped and counted.
- MagNav ``test_data_TL.mat`` (US Air Force / MIT): the airborne vector fluxgate
  ``flux_a_x/y/z`` (nT) and a scalar magnetometer (``mag_1_c``, compensated, by default) as the
  reference; no attitude.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DataFileError
from .data import ArrayData

DATA_ENV = "MAGBENCH_DATA"
REQUIRE_ENV = "MAGBENCH_REQUIRE_DATA"
UT_TO_NT = 1000.0

# Where a user downloads each kind of file (the first path component under the data directory).
DOWNLOAD = {
    "broad": "https://github.com/dlaidig/broad (folder data_mat/), into <data dir>/broad/",
    "magnav": "https://github.com/MIT-AI-Accelerator/MagNav.jl (folder test/test_data/), into <data dir>/magnav/",
}
FORMATS = ("broad", "magnav-tl")
MAGNAV_SCALARS = ("mag_1_c", "mag_1_uc", "mag_1_c_d")


def data_dir() -> Path | None:
    """The data directory from MAGBENCH_DATA, or None when it is not set: the documented default,
    read once at the top of a run (bench.options.RunOptions.from_env), then passed down."""
    value = os.environ.get(DATA_ENV)
    return Path(value).expanduser() if value else None


def resolve(relative: str, where: str, root: Path | None) -> Path:
    """The path of a data file named relative to the data directory `root`, or a one-line error."""
    kind = Path(relative).parts[0] if Path(relative).parts else ""
    how = DOWNLOAD.get(kind, "the recording's provider")
    if root is None:
        raise DataFileError(f"{where}: '{relative}' is a real recording: set {DATA_ENV} (or --data-dir) to the "
                            f"folder that holds it; download from {how}")
    path = root / relative
    if not path.is_file():
        raise DataFileError(f"{where}: {path} not found; download it from {how}")
    return path


def load(fmt: str, path: Path, *, movement_only: bool = False, stride: int = 1, window_s=None,
         scalar: str = "mag_1_c", name: str = "") -> ArrayData:
    """Read one recording in `fmt` (one of FORMATS) as single-sensor ArrayData.

    window_s: (start, end) in s from the recording's first sample, or None for all of it;
    stride: keep every stride-th sample (after the window).
    """
    if fmt == "broad":
        data = load_broad(path, movement_only=movement_only, name=name)
    elif fmt == "magnav-tl":
        data = load_magnav_tl(path, scalar=scalar, name=name)
    else:
        raise ValueError(f"unknown recording format {fmt!r}")
    if window_s is not None:
        inside = np.flatnonzero((data.t >= window_s[0]) & (data.t < window_s[1]))
        if inside.size == 0:
            raise DataFileError(f"{path}: no sample in the window {window_s[0]:g}-{window_s[1]:g} s "
                                f"(the recording spans 0-{data.t[-1]:.1f} s)")
        data = data.take(inside)
    return data.take(slice(None, None, stride)) if stride > 1 else data


def _loadmat(path: Path, **kw) -> dict:
    from scipy.io import loadmat

    try:
        return loadmat(path, **kw)
    except Exception as exc:  # scipy raises many kinds (IndexError on a short file, ValueError, ...)
        raise DataFileError(f"{path}: not a readable MATLAB file ({type(exc).__name__}: {exc})") from exc


def _field(doc: dict, key: str, path: Path, ncols: int | None) -> np.ndarray:
    if key not in doc:
        raise DataFileError(f"{path}: missing variable '{key}'")
    a = np.asarray(doc[key], dtype=float)
    if ncols is not None and (a.ndim != 2 or a.shape[1] != ncols):
        raise DataFileError(f"{path}: {key}: expected N x {ncols}, got {a.shape}")
    return a


def load_broad(path: Path, *, movement_only: bool = False, name: str = "") -> ArrayData:
    """A BROAD trial: magnetometer (nT, sensor frame) with motion-capture attitudes and
    positions, and the IMU's gyro.

    movement_only keeps the samples of the trial's `movement` mask (the rest are rests
    between motions). meta records the rows dropped for NaN attitude (`dropped_rows`) and the
    sampling rate (Hz).
    """
    doc = _loadmat(path)
    mag = _field(doc, "imu_mag", path, 3) * UT_TO_NT
    quat = _field(doc, "opt_quat", path, 4)
    pos = _field(doc, "opt_pos", path, 3)
    gyr = _field(doc, "imu_gyr", path, 3)
    for key, a in (("opt_quat", quat), ("opt_pos", pos), ("imu_gyr", gyr)):
        if len(a) != len(mag):
            raise DataFileError(f"{path}: {key} has {len(a)} rows, imu_mag {len(mag)}")
    rate = float(np.ravel(_field(doc, "sampling_rate", path, None))[0])
    keep = np.all(np.isfinite(np.hstack([quat, pos, gyr, mag])), axis=1)
    dropped = int(np.sum(~keep))
    if movement_only:
        keep &= np.ravel(_field(doc, "movement", path, 1)) > 0
    index = np.flatnonzero(keep)
    if index.size == 0:
        raise DataFileError(f"{path}: no sample with a valid attitude")
    t = index / rate
    att = Rotation.from_quat(quat[index], scalar_first=True)  # normalises; sensor -> world (ENU)
    return ArrayData(mag[index][:, None, :], np.zeros((1, 3)), t, att, None, name=name,
                     meta={"source": str(path), "dropped_rows": dropped, "rows": len(mag),
                           "sampling_rate_hz": rate, "movement_only": movement_only},
                     trajectory=pos[index], gyro=gyr[index])


def load_magnav_tl(path: Path, *, scalar: str = "mag_1_c", name: str = "") -> ArrayData:
    """MagNav's Tolles-Lawson test flight: vector fluxgate (nT) and a scalar reference (nT)."""
    doc = _loadmat(path, squeeze_me=True, struct_as_record=False)
    tl = doc.get("TL_data")
    if tl is None:
        raise DataFileError(f"{path}: missing struct 'TL_data'")
    fields = getattr(tl, "_fieldnames", [])
    for key in ("flux_a_x", "flux_a_y", "flux_a_z", "fs", scalar):
        if key not in fields:
            raise DataFileError(f"{path}: TL_data.{key}: missing")
    B = np.column_stack([np.asarray(getattr(tl, f"flux_a_{a}"), dtype=float) for a in "xyz"])
    ref = np.asarray(getattr(tl, scalar), dtype=float).ravel()
    if len(ref) != len(B):
        raise DataFileError(f"{path}: TL_data.{scalar} has {len(ref)} samples, the fluxgate {len(B)}")
    keep = np.all(np.isfinite(B), axis=1) & np.isfinite(ref)
    rate = float(tl.fs)
    index = np.flatnonzero(keep)
    return ArrayData(B[index][:, None, :], np.zeros((1, 3)), index / rate, None, None, name=name,
                     meta={"source": str(path), "dropped_rows": int(np.sum(~keep)), "rows": len(B),
                           "sampling_rate_hz": rate, "scalar_reference": scalar},
                     scalar=ref[index])
