"""Scenario files: load a YAML file, check every key, return a typed `Scenario`.

This is the one place where scenario input is checked. Every problem raises `ScenarioError`
with a one-line message naming the file and the key path (e.g. ``dipole.yaml: array.baseline:
must be > 0 m, got -0.5``). The keys are documented in ``scenarios/README.md``.
"""

from __future__ import annotations

import copy
import datetime as _dt
import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import ScenarioError
from .sensors import ERROR_TERMS

MOTION_PROTOCOLS = ("axis-turns", "random", "vehicle", "recorded")
MAX_ATTITUDE_DELAY_S = 1.0  # s, bound on motion.attitude_delay_s
MAX_VEHICLE_ANGLE_DEG = 85.0  # deg, pitch/roll amplitudes stay clear of the Euler singularity at 90
AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


# ----------------------------------------------------------------------------- typed result
@dataclass(frozen=True)
class SourceSpec:
    """A field source. kind 'dipole': position (m, world frame), moment (A m^2)."""

    kind: str
    position: np.ndarray | None = None
    moment: np.ndarray | None = None
    gradient: np.ndarray | None = None  # kind 'linear': symmetric, traceless, nT/m


@dataclass(frozen=True)
class FieldSpec:
    geomagnetic_enu_nT: np.ndarray  # uniform background, world frame east-north-up, nT
    geomagnetic_source: str  # how it was given, for the report
    sources: tuple[SourceSpec, ...]


@dataclass(frozen=True)
class ArraySpec:
    kind: str  # 'cross' or 'custom'
    positions: np.ndarray  # (K, 3) m, body frame, relative to the array centre
    center: np.ndarray  # (3,) m, world position of the array centre (the rotation point)


@dataclass(frozen=True)
class ErrorTermSpec:
    """One term of eq. (10): 'off', a uniform range (low, high) or fixed per-sensor values."""

    mode: str  # 'off' | 'uniform' | 'values'
    low: float = 0.0
    high: float = 0.0
    values: np.ndarray | None = None  # (K, *shape) in the term's unit


@dataclass(frozen=True)
class SensorErrorSpec:
    terms: dict[str, ErrorTermSpec]
    noise_rms_nT: float


@dataclass(frozen=True)
class MotionSpec:
    protocol: str
    axes: tuple[str, ...] = ()
    samples_per_turn: int = 0
    samples: int = 0
    path: Path | None = None  # recorded: the data CSV
    truth: Path | None = None  # recorded: optional truth JSON
    sample_rate_hz: float = 10.0
    attitude_noise_deg: float = 0.0  # RMS error of the recorded attitudes (an IMU), per sample
    attitude_delay_s: float = 0.0  # the recorded attitude at t is the true one at t - delay (s)
    # vehicle: yaw through 360 deg yaw_turns times over the run; pitch, roll sinusoids (deg, s)
    yaw_turns: float = 0.0
    pitch_deg: float = 0.0
    pitch_period_s: float = 0.0
    roll_deg: float = 0.0
    roll_period_s: float = 0.0
    gyro_bias_rad_s: np.ndarray | None = None  # a simulated gyro (rad/s, body axes): its constant bias
    gyro_noise_rad_s: float = 0.0  # and its white noise per axis (rad/s)


@dataclass(frozen=True)
class RecordingSpec:
    """A real single-sensor recording (see magbench.recordings).

    file: path relative to the data directory (MAGBENCH_DATA); format: 'broad' or 'magnav-tl';
    window_s: (start, end) s from the first sample, the part of the recording used, or None;
    stride: keep every stride-th sample; movement_only (BROAD): only the samples of the
    trial's movement mask; scalar (MagNav): the scalar channel used as the reference;
    holdout_block_s / holdout_every: the recording is cut into blocks of holdout_block_s
    seconds and every holdout_every-th block is held out for scoring (trial k holds out the
    blocks with index % every == k, so trials = every gives a full cross-validation);
    holdout_every 0: no hold-out.
    """

    file: str
    format: str
    stride: int = 1
    movement_only: bool = False
    scalar: str = "mag_1_c"
    holdout_block_s: float = 10.0
    holdout_every: int = 4
    window_s: tuple[float, float] | None = None


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator to run: a registered name or a plug-in 'package.module:Class'."""

    name: str
    options: dict[str, Any] = field(default_factory=dict)
    where: str = ""  # for error messages: 'file: estimators[2]'


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    trials: int
    field: FieldSpec
    array: ArraySpec
    sensor_errors: SensorErrorSpec
    motion: MotionSpec
    estimators: tuple[EstimatorSpec, ...]
    source_file: Path | None = None
    raw: dict = field(default_factory=dict, repr=False)  # the validated YAML mapping
    sweep: tuple[tuple[str, tuple], ...] = ()  # (key path, values); run one point each (cross product)
    survey: "SurveySpec | None" = None
    recording: RecordingSpec | None = None

    @property
    def n_sensors(self) -> int:
        return self.array.positions.shape[0]


# ----------------------------------------------------------------------------- checking helpers
class _Check:
    """Typed getters that raise ScenarioError('<file>: <key>: <problem>')."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, key: str, msg: str):
        raise ScenarioError(f"{self.file}: {key}: {msg}" if key else f"{self.file}: {msg}")

    def mapping(self, node, key: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()):
        if not isinstance(node, dict):
            self.fail(key, f"must be a mapping with keys {', '.join(allowed)}, got {_show(node)}")
        for k in node:
            if k not in allowed:
                near = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else f" (allowed: {', '.join(allowed)})"
                self.fail(_join(key, k), f"unknown key{hint}")
        for k in required:
            if k not in node:
                self.fail(_join(key, k), "missing value")
        return node

    def number(self, value, key: str, *, lo=None, lo_open=False, hi=None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number, got {_show(value)}")
        x = float(value)
        if not np.isfinite(x):
            self.fail(key, f"must be finite, got {value}")
        if lo is not None and (x <= lo if lo_open else x < lo):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {value}")
        if hi is not None and x > hi:
            self.fail(key, f"must be <= {hi}, got {value}")
        return x

    def integer(self, value, key: str, *, lo=None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {_show(value)}")
        if lo is not None and value < lo:
            self.fail(key, f"must be >= {lo}, got {value}")
        return int(value)

    def string(self, value, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            near = difflib.get_close_matches(value, choices, n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            self.fail(key, f"must be one of {', '.join(choices)}, got '{value}'{hint}")
        return value

    def array(self, value, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
        """A nested list of numbers of the given shape (None: any length >= 1)."""
        want = "x".join("N" if s is None else str(s) for s in shape)
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"must be a {want} array of numbers, got {_show(value)}")
        if isinstance(value, (str, bool)) or a.ndim != len(shape) or any(
            s is not None and n != s for n, s in zip(a.shape, shape)
        ) or 0 in a.shape:
            got = "x".join(map(str, a.shape)) if a.ndim else "a scalar"
            self.fail(key, f"must be a {want} array, got shape {got}")
        if not np.all(np.isfinite(a)):
            self.fail(key, "must contain finite numbers only")
        return a


def _join(key: str, sub) -> str:
    return f"{key}.{sub}" if key else str(sub)


def _show(value) -> str:
    s = repr(value)
    return s if len(s) <= 40 else s[:37] + "..."


# ----------------------------------------------------------------------------- sections
def _field(c: _Check, node) -> FieldSpec:
    c.mapping(node, "field", ("geomagnetic", "sources"), required=("geomagnetic",))
    geo = node["geomagnetic"]
    if geo is False or geo is None:
        vec, how = np.zeros(3), "none"
    else:
        c.mapping(geo, "field.geomagnetic", ("total", "inclination", "declination", "igrf", "vector_enu"))
        given = [k for k in ("total", "igrf", "vector_enu") if k in geo]
        if len(given) != 1:
            c.fail("field.geomagnetic", "give exactly one of {total, inclination, declination}, igrf or vector_enu")
        if "total" in geo:
            c.mapping(geo, "field.geomagnetic", ("total", "inclination", "declination"),
                      required=("total", "inclination", "declination"))
            total = c.number(geo["total"], "field.geomagnetic.total", lo=0)
            inc = c.number(geo["inclination"], "field.geomagnetic.inclination", lo=-90, hi=90)
            dec = c.number(geo["declination"], "field.geomagnetic.declination", lo=-180, hi=360)
            from .fields import geomagnetic_enu

            vec = geomagnetic_enu(total, inc, dec)
            how = f"{total:g} nT, inclination {inc:g} deg, declination {dec:g} deg"
        elif "vector_enu" in geo:
            vec = c.array(geo["vector_enu"], "field.geomagnetic.vector_enu", (3,))
            how = f"vector ENU {vec.tolist()} nT"
        else:
            ig = c.mapping(geo["igrf"], "field.geomagnetic.igrf", ("lat", "lon", "alt_m", "date"),
                           required=("lat", "lon", "date"))
            lat = c.number(ig["lat"], "field.geomagnetic.igrf.lat", lo=-90, hi=90)
            lon = c.number(ig["lon"], "field.geomagnetic.igrf.lon", lo=-180, hi=360)
            alt = c.number(ig.get("alt_m", 0.0), "field.geomagnetic.igrf.alt_m", lo=-1e4)
            date = ig["date"]
            if isinstance(date, str):
                try:
                    date = _dt.date.fromisoformat(date)
                except ValueError:
                    c.fail("field.geomagnetic.igrf.date", f"must be a date YYYY-MM-DD, got '{date}'")
            if not isinstance(date, _dt.date):
                c.fail("field.geomagnetic.igrf.date", f"must be a date YYYY-MM-DD, got {_show(date)}")
            from .fields import igrf_enu

            try:
                vec = igrf_enu(lat, lon, alt, date)
            except Exception as exc:  # ppigrf raises on dates outside its model
                c.fail("field.geomagnetic.igrf", f"IGRF evaluation failed: {exc}")
            how = f"IGRF at {lat:g} N, {lon:g} E, {alt:g} m, {date.isoformat()}"

    sources = _sources(c, node.get("sources"), "field.sources")
    return FieldSpec(vec, how, tuple(sources))


def _sources(c: _Check, raw_sources, where: str) -> list[SourceSpec]:
    """A list of field sources (dipoles, linear fields), checked; `where` names the key."""
    from .fields import SOURCE_KINDS

    raw_sources = raw_sources or []
    if not isinstance(raw_sources, list):
        c.fail(where, f"must be a list of sources, got {_show(raw_sources)}")
    sources = []
    for i, s in enumerate(raw_sources):
        key = f"{where}[{i}]"
        c.mapping(s, key, ("kind", "position", "moment", "moment_scale", "gradient"), required=("kind",))
        kind = c.string(s["kind"], f"{key}.kind", tuple(SOURCE_KINDS))
        optional = ("moment_scale",) if kind == "dipole" else ()
        c.mapping(s, key, ("kind", *SOURCE_KINDS[kind], *optional), required=("kind", *SOURCE_KINDS[kind]))
        if kind == "dipole":
            scale = c.number(s.get("moment_scale", 1.0), f"{key}.moment_scale", lo=0)
            sources.append(SourceSpec(kind, position=c.array(s["position"], f"{key}.position", (3,)),
                                      moment=scale * c.array(s["moment"], f"{key}.moment", (3,))))
        else:
            g = c.array(s["gradient"], f"{key}.gradient", (3, 3))
            scale = max(np.abs(g).max(), 1e-12)
            if np.abs(g - g.T).max() > 1e-9 * scale or abs(np.trace(g)) > 1e-9 * scale:
                c.fail(f"{key}.gradient", "must be symmetric and traceless (a source-free field)")
            sources.append(SourceSpec(kind, gradient=g))
    return sources


@dataclass(frozen=True)
class SurveySpec:
    """A straight survey line walked with the calibrated array (the paper's Fig. 11).

    start, end: (3,) m, world positions of the array centre; samples along the line; sway_deg:
    amplitude of the roll, pitch and yaw sway (sinusoids, periods sway_period_m x 1, 1.3, 1.7 m
    of walk); targets: sources present on the line (the calibration site's sources are not);
    background_beyond_m: samples farther than this from the target (along the line) are the
    background for the peak-to-background ratio.
    """

    start: np.ndarray
    end: np.ndarray
    samples: int
    sway_deg: float
    sway_period_m: float
    targets: tuple[SourceSpec, ...]
    background_beyond_m: float


def _survey(c: _Check, node) -> SurveySpec:
    keys = ("start", "end", "samples", "sway_deg", "sway_period_m", "targets", "background_beyond_m")
    c.mapping(node, "survey", keys, required=("start", "end", "targets"))
    start, end = c.array(node["start"], "survey.start", (3,)), c.array(node["end"], "survey.end", (3,))
    if np.linalg.norm(end - start) < 1e-3:
        c.fail("survey.end", "must differ from survey.start")
    targets = _sources(c, node["targets"], "survey.targets")
    if not targets:
        c.fail("survey.targets", "needs at least one target")
    return SurveySpec(start, end, c.integer(node.get("samples", 200), "survey.samples", lo=10),
                      c.number(node.get("sway_deg", 0.0), "survey.sway_deg", lo=0, hi=45),
                      c.number(node.get("sway_period_m", 1.0), "survey.sway_period_m", lo=0, lo_open=True),
                      tuple(targets),
                      c.number(node.get("background_beyond_m", 1.5), "survey.background_beyond_m", lo=0,
                               lo_open=True))


def _array(c: _Check, node) -> ArraySpec:
    c.mapping(node, "array", ("kind", "baseline", "positions", "center"), required=("kind",))
    kind = c.string(node["kind"], "array.kind", ("cross", "custom"))
    center = c.array(node.get("center", [0, 0, 0]), "array.center", (3,))
    if kind == "cross":
        c.mapping(node, "array", ("kind", "baseline", "center"), required=("baseline",))
        d = c.number(node["baseline"], "array.baseline", lo=0, lo_open=True)
        from .array import cross_positions

        pos = cross_positions(d)
    else:
        c.mapping(node, "array", ("kind", "positions", "center"), required=("positions",))
        pos = c.array(node["positions"], "array.positions", (None, 3))
        for i in range(len(pos)):
            for j in range(i):
                if np.allclose(pos[i], pos[j]):
                    c.fail("array.positions", f"sensors {j + 1} and {i + 1} are at the same place")
    return ArraySpec(kind, pos, center)


def _sensor_errors(c: _Check, node, n_sensors: int) -> SensorErrorSpec:
    allowed = (*ERROR_TERMS, "noise_rms")
    if node is False:  # 'sensor_errors: off' -> a perfect array, no noise
        return SensorErrorSpec({k: ErrorTermSpec("off") for k in ERROR_TERMS}, 0.0)
    node = {} if node is None else node
    c.mapping(node, "sensor_errors", allowed)
    terms = {}
    for name, info in ERROR_TERMS.items():
        key = f"sensor_errors.{name}"
        t = node.get(name, {"uniform": list(info.default_uniform)})
        if t is False or t is None:
            terms[name] = ErrorTermSpec("off")
            continue
        c.mapping(t, key, ("uniform", "values"))
        if len(t) != 1:
            c.fail(key, f"give exactly one of uniform: [low, high] ({info.unit}) or values (one per sensor)")
        if "uniform" in t:
            lo, hi = c.array(t["uniform"], f"{key}.uniform", (2,))
            if lo > hi:
                c.fail(f"{key}.uniform", f"low {lo:g} is above high {hi:g}")
            terms[name] = ErrorTermSpec("uniform", lo, hi)
        else:
            vals = c.array(t["values"], f"{key}.values", (n_sensors, *info.shape))
            terms[name] = ErrorTermSpec("values", values=vals)
    noise = c.number(node.get("noise_rms", 0.1), "sensor_errors.noise_rms", lo=0)
    return SensorErrorSpec(terms, noise)


MOTION_KEYS = {  # per protocol, besides 'protocol' and the COMMON ones
    "axis-turns": ("axes", "samples_per_turn"),
    "random": ("samples",),
    "vehicle": ("samples", "yaw_turns", "pitch_deg", "pitch_period_s", "roll_deg", "roll_period_s"),
}
COMMON_MOTION_KEYS = ("sample_rate_hz", "attitude_noise_deg", "attitude_delay_s", "gyro")


def _motion(c: _Check, node, base: Path | None) -> MotionSpec:
    c.mapping(node, "motion", ("protocol", "path", "truth", *COMMON_MOTION_KEYS,
                               *dict.fromkeys(k for keys in MOTION_KEYS.values() for k in keys)),
              required=("protocol",))
    proto = c.string(node["protocol"], "motion.protocol", MOTION_PROTOCOLS)
    if proto == "recorded":
        c.mapping(node, "motion", ("protocol", "path", "truth"), required=("path",))
        root = base if base is not None else Path.cwd()
        path = root / c.string(node["path"], "motion.path")
        truth = root / c.string(node["truth"], "motion.truth") if node.get("truth") is not None else None
        return MotionSpec(proto, path=path, truth=truth)
    c.mapping(node, "motion", ("protocol", *MOTION_KEYS[proto], *COMMON_MOTION_KEYS),
              required=("samples",) if proto != "axis-turns" else ())
    common = {"sample_rate_hz": c.number(node.get("sample_rate_hz", 10.0), "motion.sample_rate_hz", lo=0,
                                         lo_open=True),
              "attitude_noise_deg": c.number(node.get("attitude_noise_deg", 0.0), "motion.attitude_noise_deg", lo=0,
                                             hi=90),
              "attitude_delay_s": c.number(node.get("attitude_delay_s", 0.0), "motion.attitude_delay_s",
                                           lo=-MAX_ATTITUDE_DELAY_S, hi=MAX_ATTITUDE_DELAY_S)}
    if proto == "random" and (common["attitude_delay_s"] != 0 or "gyro" in node):
        key = "motion.attitude_delay_s" if common["attitude_delay_s"] != 0 else "motion.gyro"
        c.fail(key, "needs a continuous motion (protocol vehicle or axis-turns); random attitudes have no "
                    "rate between samples")
    if "gyro" in node:
        g = c.mapping(node["gyro"], "motion.gyro", ("bias_rad_s", "noise_rad_s"))
        common["gyro_bias_rad_s"] = c.array(g.get("bias_rad_s", [0, 0, 0]), "motion.gyro.bias_rad_s", (3,))
        common["gyro_noise_rad_s"] = c.number(g.get("noise_rad_s", 0.0), "motion.gyro.noise_rad_s", lo=0)
    if proto == "axis-turns":
        axes = node.get("axes", ["-x", "-y", "-z"])
        if not isinstance(axes, list) or not axes:
            c.fail("motion.axes", f"must be a non-empty list like [-x, -y, -z], got {_show(axes)}")
        for i, a in enumerate(axes):
            if not isinstance(a, str) or a.lstrip("+-") not in AXES or len(a) > 2:
                c.fail(f"motion.axes[{i}]", f"must be one of x, y, z with an optional sign, got {_show(a)}")
        n = c.integer(node.get("samples_per_turn", 360), "motion.samples_per_turn", lo=1)
        return MotionSpec(proto, axes=tuple(axes), samples_per_turn=n, **common)
    n = c.integer(node["samples"], "motion.samples", lo=1)
    if proto == "random":
        return MotionSpec(proto, samples=n, **common)
    angle = {"lo": 0, "hi": MAX_VEHICLE_ANGLE_DEG}
    return MotionSpec(proto, samples=c.integer(node["samples"], "motion.samples", lo=10), **common,
                      yaw_turns=c.number(node.get("yaw_turns", 1.0), "motion.yaw_turns", lo=0, lo_open=True),
                      pitch_deg=c.number(node.get("pitch_deg", 0.0), "motion.pitch_deg", **angle),
                      pitch_period_s=c.number(node.get("pitch_period_s", 20.0), "motion.pitch_period_s", lo=0,
                                              lo_open=True),
                      roll_deg=c.number(node.get("roll_deg", 0.0), "motion.roll_deg", **angle),
                      roll_period_s=c.number(node.get("roll_period_s", 7.0), "motion.roll_period_s", lo=0,
                                             lo_open=True))


def _scalar(text: str):
    """'3' -> 3, '1e-9' -> 1e-9 (YAML 1.1 would keep it a string), 'true' -> True, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    value = yaml.safe_load(text) if text else ""
    return value if isinstance(value, (bool, str)) or value is None else text


def parse_estimator_list(text: str, where: str = "--estimators") -> tuple[EstimatorSpec, ...]:
    """Parse 'vmf,ti-scipy[jac=2-point],pkg.mod:Class[opt=1]' into EstimatorSpecs.

    Option values are numbers where they parse as such ('tol=1e-9'), booleans, or strings.
    """
    specs, depth, start = [], 0, 0
    parts = []
    for i, ch in enumerate(text + ","):
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    if depth != 0:
        raise ScenarioError(f"{where}: unbalanced brackets in '{text}'")
    parts = [p for p in parts if p]
    for i, part in enumerate(parts):
        name, opts = part, {}
        if "[" in part:
            if not part.endswith("]"):
                raise ScenarioError(f"{where}: '{part}': options go in brackets at the end, name[key=value,...]")
            name, body = part[:-1].split("[", 1)
            for item in filter(None, (s.strip() for s in body.split(","))):
                if "=" not in item:
                    raise ScenarioError(f"{where}: '{part}': option '{item}' is not key=value")
                k, v = item.split("=", 1)
                opts[k.strip()] = _scalar(v.strip())
        index = f"[{i}]" if len(parts) > 1 else ""
        specs.append(EstimatorSpec(name.strip(), opts, f"{where}{index} '{name.strip()}'"))
    if not specs:
        raise ScenarioError(f"{where}: no estimator named")
    return tuple(specs)


def _estimators(c: _Check, node) -> tuple[EstimatorSpec, ...]:
    if node is None:
        return ()
    if not isinstance(node, list):
        c.fail("estimators", f"must be a list, got {_show(node)}")
    out = []
    for i, e in enumerate(node):
        key = f"estimators[{i}]"
        if isinstance(e, str):
            out.extend(parse_estimator_list(e, f"{c.file}: {key}"))
            continue
        c.mapping(e, key, ("name", "use", "options"))
        if ("name" in e) == ("use" in e):
            c.fail(key, "give exactly one of name (a registered estimator) or use ('package.module:Class')")
        name = c.string(e.get("name", e.get("use")), f"{key}.{'name' if 'name' in e else 'use'}")
        opts = e.get("options") or {}
        if not isinstance(opts, dict):
            c.fail(f"{key}.options", f"must be a mapping, got {_show(opts)}")
        out.append(EstimatorSpec(name, dict(opts), f"{c.file}: {key}"))
    return tuple(out)


# ----------------------------------------------------------------------------- entry points
TOP_KEYS = ("name", "seed", "trials", "field", "array", "sensor_errors", "motion", "estimators", "compare_with",
            "sweep", "survey", "recording")
RECORDING_KEYS = ("name", "seed", "trials", "recording", "estimators", "sweep")


def _recording(c: _Check, node, trials: int) -> RecordingSpec:
    from .recordings import FORMATS, MAGNAV_SCALARS

    keys = ("file", "format", "window_s", "stride", "movement_only", "scalar", "holdout_block_s", "holdout_every")
    c.mapping(node, "recording", keys, required=("file", "format"))
    fmt = c.string(node["format"], "recording.format", FORMATS)
    file = c.string(node["file"], "recording.file")
    if Path(file).is_absolute() or ".." in Path(file).parts:
        c.fail("recording.file", f"must be relative to the data directory (MAGBENCH_DATA), got '{file}'")
    if "movement_only" in node and fmt != "broad":
        c.fail("recording.movement_only", "applies to the broad format only")
    if "scalar" in node and fmt != "magnav-tl":
        c.fail("recording.scalar", "applies to the magnav-tl format only")
    moving = node.get("movement_only", False)
    if not isinstance(moving, bool):
        c.fail("recording.movement_only", f"must be true or false, got {_show(moving)}")
    every = c.integer(node.get("holdout_every", 4), "recording.holdout_every", lo=0)
    if every == 1:
        c.fail("recording.holdout_every", "must be 0 (no hold-out) or >= 2 (1 would hold out everything)")
    if trials > max(every, 1):
        c.fail("trials", f"a recording has {max(every, 1)} distinct hold-out fold(s) (recording.holdout_every), "
                         f"got trials: {trials}")
    window = None
    if node.get("window_s") is not None:
        w = c.array(node["window_s"], "recording.window_s", (2,))
        if not 0 <= w[0] < w[1]:
            c.fail("recording.window_s", f"must be [start, end] s with 0 <= start < end, got {w.tolist()}")
        window = (float(w[0]), float(w[1]))
    return RecordingSpec(file, fmt, c.integer(node.get("stride", 1), "recording.stride", lo=1), moving,
                         c.string(node.get("scalar", "mag_1_c"), "recording.scalar", MAGNAV_SCALARS),
                         c.number(node.get("holdout_block_s", 10.0), "recording.holdout_block_s", lo=0,
                                  lo_open=True), every, window)


def _from_recording(c: _Check, raw: dict, file: str, base) -> Scenario:
    """A scenario on a real single-sensor recording: no field, array or motion to simulate."""
    c.mapping(raw, "", RECORDING_KEYS, required=("recording",))
    trials = c.integer(raw.get("trials", 1), "trials", lo=1)
    sweep = _sweep(c, raw.get("sweep"), raw, base) if "sweep" in raw else ()
    return Scenario(
        name=c.string(raw.get("name", Path(file).stem), "name"),
        seed=c.integer(raw.get("seed", 0), "seed", lo=0),
        trials=trials,
        field=FieldSpec(np.full(3, np.nan), "recorded (unknown)", ()),
        array=ArraySpec("single", np.zeros((1, 3)), np.zeros(3)),
        sensor_errors=SensorErrorSpec({}, float("nan")),
        motion=MotionSpec("recording"),
        estimators=_estimators(c, raw.get("estimators")),
        source_file=Path(file) if file != "<scenario>" else None,
        raw={k: copy.deepcopy(v) for k, v in raw.items() if k != "sweep"},
        sweep=sweep,
        recording=_recording(c, raw["recording"], trials),
    )


def from_dict(raw: dict, *, file: str = "<scenario>", base: Path | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML). `base` resolves relative data paths."""
    c = _Check(file)
    if not isinstance(raw, dict):
        c.fail("", "a scenario must be a YAML mapping at the top level")
    if "recording" in raw:
        for k in raw:
            if k not in RECORDING_KEYS:
                c.fail(k, "not used with a recording (a real recording has no field, array or motion to simulate; "
                          f"allowed: {', '.join(RECORDING_KEYS)})")
        return _from_recording(c, raw, file, base)
    c.mapping(raw, "", TOP_KEYS, required=("field", "array", "motion"))
    name = c.string(raw.get("name", Path(file).stem), "name")
    seed = c.integer(raw.get("seed", 0), "seed", lo=0)
    trials = c.integer(raw.get("trials", 1), "trials", lo=1)
    if "compare_with" in raw:
        c.string(raw["compare_with"], "compare_with", ("paper",))
    sweep = _sweep(c, raw.get("sweep"), raw, base) if "sweep" in raw else ()
    arr = _array(c, raw["array"])
    fld = _field(c, raw["field"])
    for i, s in enumerate(fld.sources):
        if s.kind != "dipole":
            continue
        # A source inside the array's reach makes the field singular at a sensor.
        r = np.linalg.norm(s.position - arr.center) - np.linalg.norm(arr.positions, axis=1).max()
        if r <= 1e-3:
            c.fail(f"field.sources[{i}].position",
                   f"is within {max(r, 0) * 1e3:.0f} mm of the array's reach (the dipole field is singular there)")
    return Scenario(
        name=name,
        seed=seed,
        trials=trials,
        field=fld,
        array=arr,
        sensor_errors=_sensor_errors(c, raw.get("sensor_errors"), arr.positions.shape[0]),
        motion=_motion(c, raw["motion"], base),
        estimators=_estimators(c, raw.get("estimators")),
        source_file=Path(file) if file != "<scenario>" else None,
        raw={k: copy.deepcopy(v) for k, v in raw.items() if k != "sweep"},
        sweep=sweep,
        survey=_survey(c, raw["survey"]) if "survey" in raw else None,
    )


def _set_path(raw: dict, path: str, value) -> None:
    """raw['field']['sources'][0]['moment_scale'] = value for 'field.sources.0.moment_scale'."""
    node = raw
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value


def _sweep(c: _Check, node, raw: dict, base) -> tuple:
    """Check a sweep section: {key.path: [values]}; every point must itself be a valid scenario."""
    if not isinstance(node, dict) or not node:
        c.fail("sweep", "must be a mapping {key.path: [value, ...]}")
    out = []
    for path, values in node.items():
        key = f"sweep.{path}"
        if not isinstance(values, list) or not values:
            c.fail(key, "must be a non-empty list of values")
        if any(isinstance(v, (dict, list)) for v in values):
            c.fail(key, "values must be scalars (numbers or strings)")
        probe = copy.deepcopy({k: v for k, v in raw.items() if k != "sweep"})
        try:
            _set_path(probe, str(path), values[0])
        except (KeyError, IndexError, ValueError, TypeError):
            c.fail(key, f"'{path}' is not a key path into this scenario (e.g. field.sources.0.moment_scale)")
        out.append((str(path), tuple(values)))
    return tuple(out)


def sweep_points(scn: Scenario) -> list[tuple[dict, Scenario]]:
    """The cross product of a scenario's sweep: [({path: value}, Scenario)], each validated."""
    import itertools

    if not scn.sweep:
        return [({}, scn)]
    file = str(scn.source_file) if scn.source_file else "<scenario>"
    base = scn.source_file.parent if scn.source_file else None
    points = []
    for combo in itertools.product(*(values for _, values in scn.sweep)):
        raw = copy.deepcopy(scn.raw)
        values = {}
        for (path, _), v in zip(scn.sweep, combo):
            _set_path(raw, path, v)
            values[path] = v
        where = ", ".join(f"{k}={v}" for k, v in values.items())
        points.append((values, from_dict(raw, file=f"{file} [sweep {where}]", base=base)))
    return points


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file. Raises ScenarioError with a one-line message."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{where}: YAML syntax error: {problem}") from None
    if raw is None:
        raise ScenarioError(f"{path}: the scenario file is empty")
    return from_dict(raw, file=str(path), base=path.parent)
