"""Scenario files: load a YAML file, check every key, return a typed `Scenario`.

This is the one place where scenario input is checked. The schema is a set of pydantic models:
each key's type, default, unit and bounds are written once, in its field; rules that tie keys
together are model validators; `json_schema()` gives the whole as JSON Schema. A validated
model becomes the frozen dataclasses below, which the rest of magbench reads. Every problem
raises `ScenarioError` with a one-line message naming the file and the key path (e.g.
``dipole.yaml: array.baseline: must be > 0 m, got -0.5``). The keys are documented in
``scenarios/README.md``.
"""

import copy
import datetime as _dt
import difflib
import itertools
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import numpy as np
import yaml
from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, PlainValidator,
                      PrivateAttr, StrictBool, StrictStr, Tag, TypeAdapter, ValidationError, WithJsonSchema,
                      create_model, model_validator)

from ..errors import ScenarioError, show
from ..sim.array import cross_positions
from ..sim.fields import geomagnetic_enu, igrf_enu
from ..sim.sensors import ERROR_TERMS
from .recordings import FORMATS, MAGNAV_SCALARS

MOTION_PROTOCOLS = ("axis-turns", "random", "vehicle", "recorded")
MAX_ATTITUDE_DELAY_S = 1.0  # s, bound on motion.attitude_delay_s
MAX_VEHICLE_ANGLE_DEG = 85.0  # deg, pitch/roll amplitudes stay clear of the Euler singularity at 90
AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


# ----------------------------------------------------------------------------- value types
class _Bad(ValueError):
    """A problem found by a validator; `loc` are the keys below the place that raises it."""

    def __init__(self, message: str, *loc):
        super().__init__(message)
        self.loc = loc


def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Bad(f"must be a number, got {show(value)}")
    return value


def _integer(value):
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Bad(f"must be an integer, got {show(value)}")
    return value


Number = Annotated[float, BeforeValidator(_number), Field(allow_inf_nan=False)]  # an int or a float, finite
Integer = Annotated[int, BeforeValidator(_integer)]  # an int, not a bool or 2.0


def _array_type(*shape: int | None, sizes: bool = True):
    """A nested list of numbers of this shape (None: any length >= 1), read as a float ndarray.

    sizes=False checks only that it is numbers: shape and finiteness are checked where the sizes
    are known.
    """
    want = "x".join("N" if s is None else str(s) for s in shape)

    def check(value) -> np.ndarray:
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise _Bad(f"must be a {want} array of numbers, got {show(value)}") from None
        if sizes and (isinstance(value, (str, bool)) or a.ndim != len(shape) or any(
                s is not None and n != s for n, s in zip(a.shape, shape)) or 0 in a.shape):
            got = "x".join(map(str, a.shape)) if a.ndim else "a scalar"
            raise _Bad(f"must be a {want} array, got shape {got}")
        if sizes and not np.all(np.isfinite(a)):
            raise _Bad("must contain finite numbers only")
        return a

    schema: dict = {"type": "number"}
    for s in reversed(shape):
        schema = {"type": "array", "items": schema, "minItems": s or 1, **({"maxItems": s} if s else {})}
    return Annotated[Any, PlainValidator(check), WithJsonSchema(schema)]


Vector3 = _array_type(3)


def _date(value) -> _dt.date:
    if isinstance(value, str):
        try:
            return _dt.date.fromisoformat(value)
        except ValueError:
            raise _Bad(f"must be a date YYYY-MM-DD, got '{value}'") from None
    if not isinstance(value, _dt.date):
        raise _Bad(f"must be a date YYYY-MM-DD, got {show(value)}")
    return value


def _off(value):
    """`off` (YAML false) -> None."""
    return None if value is False else value


def _key(default: Any = ..., description: str = "", unit: str | None = None, **constraints):
    """A model field: its default (... for required), description, unit and bounds."""
    if unit:
        description = f"{description} ({unit})"
        constraints["json_schema_extra"] = {"unit": unit, **constraints.get("json_schema_extra", {})}
    return Field(default, description=description, **constraints)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ----------------------------------------------------------------------------- field
class DipoleSource(_Model):
    """A point dipole (magpylib's Dipole)."""

    kind: Literal["dipole"]
    position: Vector3 = _key(description="world position", unit="m")
    moment: Vector3 = _key(description="magnetic moment", unit="A m^2")
    moment_scale: Number = _key(1.0, "factor >= 0 on the moment (handy in sweeps)", ge=0)


class LinearSource(_Model):
    """A first-order field B = G r, for which first-order differences are exact."""

    kind: Literal["linear"]
    gradient: _array_type(3, 3) = _key(description="G, symmetric and traceless", unit="nT/m")

    @model_validator(mode="after")
    def _source_free(self):
        g = self.gradient
        scale = max(np.abs(g).max(), 1e-12)
        if np.abs(g - g.T).max() > 1e-9 * scale or abs(np.trace(g)) > 1e-9 * scale:
            raise _Bad("must be symmetric and traceless (a source-free field)", "gradient")
        return self


def _sources_in(value):
    value = value or []
    if not isinstance(value, list):
        raise _Bad(f"must be a list of sources, got {show(value)}")
    return value


Sources = Annotated[list[Annotated[Union[DipoleSource, LinearSource], Field(discriminator="kind")]],
                    BeforeValidator(_sources_in)]


class Igrf(_Model):
    """The IGRF main field (ppigrf) at a place and date."""

    lat: Number = _key(description="geodetic latitude", unit="deg", ge=-90, le=90)
    lon: Number = _key(description="longitude, east", unit="deg", ge=-180, le=360)
    alt_m: Number = _key(0.0, "altitude above the ellipsoid", unit="m", ge=-1e4)
    date: Annotated[_dt.date, PlainValidator(_date), WithJsonSchema({"type": "string", "format": "date"})] = _key(
        description="YYYY-MM-DD")


class Geomagnetic(_Model):
    """The uniform background: total with inclination and declination, igrf, or vector_enu."""

    total: Number = _key(None, "total intensity", unit="nT", ge=0)
    inclination: Number = _key(None, "inclination, positive down; with total", unit="deg", ge=-90, le=90)
    declination: Number = _key(None, "declination, east of north; with total", unit="deg", ge=-180, le=360)
    igrf: Igrf = _key(None, "the IGRF at a place and date")
    vector_enu: Vector3 = _key(None, "east, north, up components", unit="nT")
    _enu: np.ndarray = PrivateAttr()  # the field, world frame ENU, nT
    _how: str = PrivateAttr()  # how it was given, for the report

    @model_validator(mode="after")
    def _one_way(self):
        given = self.model_fields_set
        if len(given & {"total", "igrf", "vector_enu"}) != 1:
            raise _Bad("give exactly one of {total, inclination, declination}, igrf or vector_enu")
        for k in ("inclination", "declination"):
            if ("total" in given) != (k in given):
                raise _Bad("missing value" if "total" in given else
                           "applies with total only (igrf and vector_enu give the whole field)", k)
        if self.total is not None:
            self._enu = geomagnetic_enu(self.total, self.inclination, self.declination)
            self._how = f"{self.total:g} nT, inclination {self.inclination:g} deg, declination {self.declination:g} deg"
        elif self.vector_enu is not None:
            self._enu = self.vector_enu
            self._how = f"vector ENU {self.vector_enu.tolist()} nT"
        else:
            ig = self.igrf
            try:
                self._enu = igrf_enu(ig.lat, ig.lon, ig.alt_m, ig.date)
            except Exception as exc:  # ppigrf raises on dates outside its model
                raise _Bad(f"IGRF evaluation failed: {exc}", "igrf") from None
            self._how = f"IGRF at {ig.lat:g} N, {ig.lon:g} E, {ig.alt_m:g} m, {ig.date.isoformat()}"
        return self


class FieldSection(_Model):
    """The magnetic field at the calibration site: a uniform background plus local sources."""

    geomagnetic: Annotated[Geomagnetic | None, BeforeValidator(
        _off, json_schema_input_type=Geomagnetic | Literal[False] | None)] = _key(
        description="the uniform background; off (false) for none")
    sources: Sources = _key([], "local sources (dipoles, linear fields)")


# ----------------------------------------------------------------------------- array
_CENTER = _key([0.0, 0.0, 0.0], "world position of the array centre, the point it turns about", unit="m",
               validate_default=True)


class CrossArray(_Model):
    """The paper's cross (Fig. 2): Mag1 +x, Mag2 +y, Mag3 -x, Mag4 -y, each d/2 from the centre."""

    kind: Literal["cross"]
    baseline: Number = _key(description="distance d of Mag1-Mag3 and Mag2-Mag4", unit="m", gt=0)
    center: Vector3 = _CENTER

    def sensor_positions(self) -> np.ndarray:
        return cross_positions(self.baseline)


class CustomArray(_Model):
    """Sensors anywhere (body frame, relative to the array centre)."""

    kind: Literal["custom"]
    positions: _array_type(None, 3) = _key(description="one [x, y, z] per sensor, body frame", unit="m")
    center: Vector3 = _CENTER

    def sensor_positions(self) -> np.ndarray:
        return self.positions

    @model_validator(mode="after")
    def _distinct(self):
        pos = self.positions
        for i in range(len(pos)):
            for j in range(i):
                if np.allclose(pos[i], pos[j]):
                    raise _Bad(f"sensors {j + 1} and {i + 1} are at the same place", "positions")
        return self


# ----------------------------------------------------------------------------- sensor errors
class _ErrorTerm(_Model):
    uniform: _array_type(2) = _key(None, "[low, high], drawn independently per sensor and component")

    @model_validator(mode="after")
    def _ordered(self):
        if self.uniform is not None and self.uniform[0] > self.uniform[1]:
            lo, hi = self.uniform
            raise _Bad(f"low {lo:g} is above high {hi:g}", "uniform")
        return self


def _term_model(name: str):
    """The model of one error term of eq. (10): `uniform` or fixed `values`, in its unit."""
    info = ERROR_TERMS[name]
    shape = "x".join(map(str, info.shape))
    return create_model(
        "".join(p.title() for p in name.split("_")) + "Term", __base__=_ErrorTerm,
        __doc__=f"{info.doc}: give uniform or values ({info.unit}).",
        values=(_array_type(None, *info.shape, sizes=False),
                _key(None, f"fixed, one {shape} entry per sensor", unit=info.unit)))


class _SensorErrorsBase(_Model):
    @model_validator(mode="after")
    def _one_way_per_term(self):
        for name, info in ERROR_TERMS.items():
            term = getattr(self, name)
            if term is not None and len(term.model_fields_set) != 1:
                raise _Bad(f"give exactly one of uniform: [low, high] ({info.unit}) or values (one per sensor)", name)
        return self


def _term_field(name: str):
    model, info = _term_model(name), ERROR_TERMS[name]
    off = BeforeValidator(_off, json_schema_input_type=model | Literal[False] | None)
    return (Annotated[model | None, off],
            _key({"uniform": list(info.default_uniform)}, f"{info.doc}; off (false) for none; default the "
                 "paper's Table 2", unit=info.unit, validate_default=True))


SensorErrors = create_model(
    "SensorErrors", __base__=_SensorErrorsBase,
    __doc__="The per-sensor errors of eq. (10), B_m = R M_s M_o M_f (B_t + b) + h, and the noise.",
    **{name: _term_field(name) for name in ERROR_TERMS},
    noise_rms=(Number, _key(0.1, "Gaussian noise on every reading", unit="nT", ge=0)))


def _sensor_errors_in(value):
    """`sensor_errors: off` -> None (a perfect, noise-free array); empty -> the defaults."""
    return {} if value is None else _off(value)


# ----------------------------------------------------------------------------- motion
class Gyro(_Model):
    """A simulated gyroscope: the true body rate plus a constant bias and white noise."""

    bias_rad_s: Vector3 = _key([0.0, 0.0, 0.0], "constant bias, body axes", unit="rad/s", validate_default=True)
    noise_rad_s: Number = _key(0.0, "white noise per axis", unit="rad/s", ge=0)


class _SimulatedMotion(_Model):
    """What every simulated motion has: timestamps, recorded attitudes and an optional gyro."""

    protocol: str
    sample_rate_hz: Number = _key(10.0, "sets the simulated timestamps", unit="Hz", gt=0)
    attitude_noise_deg: Number = _key(0.0, "RMS error of the recorded attitudes, per sample", unit="deg",
                                      ge=0, le=90)
    attitude_delay_s: Number = _key(0.0, "the recorded attitude at t is the true one at t - delay",
                                    unit="s", ge=-MAX_ATTITUDE_DELAY_S, le=MAX_ATTITUDE_DELAY_S)
    gyro: Gyro = _key(None, "the data carry a gyroscope")


def _axes(value):
    if not isinstance(value, list) or not value:
        raise _Bad(f"must be a non-empty list like [-x, -y, -z], got {show(value)}")
    for i, a in enumerate(value):
        if not isinstance(a, str) or a.lstrip("+-") not in AXES or len(a) > 2:
            raise _Bad(f"must be one of x, y, z with an optional sign, got {show(a)}", i)
    return tuple(value)


class AxisTurnsMotion(_SimulatedMotion):
    """One full turn about each body axis in turn (the paper's Fig. 4); sample j at 360 deg j/n."""

    protocol: Literal["axis-turns"]
    axes: Annotated[tuple[Annotated[str, Field(pattern=r"^[+-]?[xyz]$")], ...], BeforeValidator(_axes)] = _key(
        ("-x", "-y", "-z"), "body axes turned about, in order", min_length=1)
    samples_per_turn: Integer = _key(360, "samples in each turn", ge=1)


class RandomMotion(_SimulatedMotion):
    """Attitudes drawn uniformly on SO(3): no rate between samples."""

    protocol: Literal["random"]
    samples: Integer = _key(description="number of attitudes", ge=1)

    @model_validator(mode="after")
    def _no_rates(self):
        if self.attitude_delay_s != 0 or self.gyro is not None:
            raise _Bad("needs a continuous motion (protocol vehicle or axis-turns); random attitudes have no "
                       "rate between samples", "attitude_delay_s" if self.attitude_delay_s != 0 else "gyro")
        return self


_ANGLE = dict(unit="deg", ge=0, le=MAX_VEHICLE_ANGLE_DEG)


class VehicleMotion(_SimulatedMotion):
    """A boat's or aircraft's manoeuvre: steady yaw turns, pitch and roll sinusoids."""

    protocol: Literal["vehicle"]
    samples: Integer = _key(description="number of samples", ge=10)
    yaw_turns: Number = _key(1.0, "full heading turns over the run", gt=0)
    pitch_deg: Number = _key(0.0, "pitch amplitude", **_ANGLE)
    pitch_period_s: Number = _key(20.0, "pitch period", unit="s", gt=0)
    roll_deg: Number = _key(0.0, "roll amplitude", **_ANGLE)
    roll_period_s: Number = _key(7.0, "roll period", unit="s", gt=0)


class RecordedMotion(_Model):
    """Recorded data (data.csv, optional truth.json), paths relative to the scenario file."""

    protocol: Literal["recorded"]
    path: StrictStr = _key(description="the data CSV")
    truth: StrictStr | None = _key(None, "the truth JSON")


Motion = Annotated[Union[AxisTurnsMotion, RandomMotion, VehicleMotion, RecordedMotion],
                   Field(discriminator="protocol")]


# ----------------------------------------------------------------------------- survey, recording
class Survey(_Model):
    """A straight survey line walked with the calibrated array (the paper's Fig. 11)."""

    start: Vector3 = _key(description="world position of the array centre at the start", unit="m")
    end: Vector3 = _key(description="world position of the array centre at the end", unit="m")
    samples: Integer = _key(200, "samples along the line", ge=10)
    sway_deg: Number = _key(0.0, "amplitude of the roll, pitch and yaw sways", unit="deg", ge=0, le=45)
    sway_period_m: Number = _key(1.0, "sway period along the line (yaw, pitch: x1.7, x1.3)", unit="m", gt=0)
    targets: Sources = _key(description="the sources on the line", json_schema_extra={"minItems": 1})
    background_beyond_m: Number = _key(1.5, "samples this far from the target are the background", unit="m",
                                       gt=0)

    @model_validator(mode="after")
    def _a_line_with_a_target(self):
        if np.linalg.norm(self.end - self.start) < 1e-3:
            raise _Bad("must differ from survey.start", "end")
        if not self.targets:
            raise _Bad("needs at least one target", "targets")
        return self


def _relative(file: str) -> str:
    if Path(file).is_absolute() or ".." in Path(file).parts:
        raise _Bad(f"must be relative to the data directory (MAGBENCH_DATA), got '{file}'")
    return file


class Recording(_Model):
    """A real single-sensor recording (magbench.io.recordings), cut into hold-out blocks."""

    file: Annotated[StrictStr, AfterValidator(_relative)] = _key(description="path relative to the data directory")
    format: Literal[FORMATS] = _key(description="broad: a BROAD trial (.mat); magnav-tl: MagNav test_data_TL.mat")
    window_s: _array_type(2) | None = _key(None, "[start, end] from the first sample: the part used; "
                                           "default all", unit="s")
    stride: Integer = _key(1, "keep every stride-th sample (after the window)", ge=1)
    movement_only: StrictBool = _key(False, "broad: only the samples of the trial's movement mask")
    scalar: Literal[MAGNAV_SCALARS] = _key("mag_1_c", "magnav-tl: the scalar channel used as the reference")
    holdout_block_s: Number = _key(10.0, "length of the hold-out blocks", unit="s", gt=0)
    holdout_every: Integer = _key(4, "every holdout_every-th block is held out (trial k: index % every == k); "
                                  "0: no hold-out", ge=0)

    @model_validator(mode="after")
    def _consistent(self):
        given = self.model_fields_set
        if "movement_only" in given and self.format != "broad":
            raise _Bad("applies to the broad format only", "movement_only")
        if "scalar" in given and self.format != "magnav-tl":
            raise _Bad("applies to the magnav-tl format only", "scalar")
        if self.holdout_every == 1:
            raise _Bad("must be 0 (no hold-out) or >= 2 (1 would hold out everything)", "holdout_every")
        w = self.window_s
        if w is not None and not 0 <= w[0] < w[1]:
            raise _Bad(f"must be [start, end] s with 0 <= start < end, got {w.tolist()}", "window_s")
        return self


# ----------------------------------------------------------------------------- estimators, sweep
class EstimatorEntry(_Model):
    """An estimator with options: a registered name or a plug-in class."""

    name: StrictStr = _key(None, "a registered estimator")
    use: StrictStr = _key(None, "a plug-in, 'package.module:Class'")
    options: Annotated[dict[Any, Any], BeforeValidator(lambda v: v or {})] = _key({}, "the estimator's options")

    @model_validator(mode="after")
    def _name_or_use(self):
        if ("name" in self.model_fields_set) == ("use" in self.model_fields_set):
            raise _Bad("give exactly one of name (a registered estimator) or use ('package.module:Class')")
        return self


def _file(info) -> str:
    return (info.context or {}).get("file", "<scenario>")


def _estimators_in(value):
    if value is None:
        return []
    if not isinstance(value, list):
        raise _Bad(f"must be a list, got {show(value)}")
    return value


def _names_parse(value: list, info) -> list:
    """Name lists ('vmf,ti-scipy[jac=2-point]') must parse; ScenarioError names the item."""
    for i, e in enumerate(value):
        if isinstance(e, str):
            parse_estimator_list(e, f"{_file(info)}: estimators[{i}]")
    return value


Estimators = Annotated[
    list[Annotated[Union[Annotated[StrictStr, Tag("names")], Annotated[EstimatorEntry, Tag("entry")]],
                   Discriminator(lambda v: "names" if isinstance(v, str) else "entry")]],
    BeforeValidator(_estimators_in), AfterValidator(_names_parse)]


def _sweep_in(value) -> dict[str, tuple]:
    if not isinstance(value, dict) or not value:
        raise _Bad("must be a mapping {key.path: [value, ...]}")
    for path, values in value.items():
        if not isinstance(values, list) or not values:
            raise _Bad("must be a non-empty list of values", str(path))
        if any(isinstance(v, (dict, list)) for v in values):
            raise _Bad("values must be scalars (numbers or strings)", str(path))
    return {str(path): tuple(values) for path, values in value.items()}


Sweep = Annotated[Any, PlainValidator(_sweep_in), WithJsonSchema({
    "type": "object", "minProperties": 1,
    "additionalProperties": {"type": "array", "minItems": 1,
                             "items": {"type": ["number", "string", "boolean", "null"]}}})]


# ----------------------------------------------------------------------------- scenarios
class _ScenarioBase(_Model):
    name: StrictStr | None = _key(None, "names the output folder results/<name>/; default the file's name")
    seed: Integer = _key(0, "base seed; trial k uses seed + k", ge=0)
    trials: Integer = _key(1, "Monte Carlo trials (overridden by --seeds)", ge=1)
    estimators: Estimators = _key([], "estimators to run: 'name[key=value,...]' or {name|use, options}")
    sweep: Sweep = _key(None, "{key.path: [values]}: one sub-scenario per point of the cross product")

    @model_validator(mode="wrap")
    @classmethod
    def _sweep_points_valid(cls, data, handler, info):
        """Every sweep path leads into the scenario and every point of the cross product is valid."""
        scn = handler(data)
        if scn.sweep and isinstance(data, dict):
            rest = {k: v for k, v in data.items() if k != "sweep"}
            try:
                points = list(_points(rest, scn.sweep.items()))
            except _Bad as exc:
                raise _Bad(str(exc), "sweep", *exc.loc) from None
            for values, point in points:
                where = ", ".join(f"{k}={v}" for k, v in values.items())
                _validated(point, f"{_file(info)} [sweep {where}]")
        return scn


class SimulatedScenario(_ScenarioBase):
    """A simulated array: field, geometry, sensor errors and motion."""

    field: FieldSection = _key(description="the magnetic field")
    array: Annotated[Union[CrossArray, CustomArray], Field(discriminator="kind")] = _key(description="the geometry")
    sensor_errors: Annotated[SensorErrors | None, BeforeValidator(
        _sensor_errors_in, json_schema_input_type=SensorErrors | Literal[False] | None)] = _key(
        {}, "per-sensor errors of eq. (10); off (false): a perfect, noise-free array", validate_default=True)
    motion: Motion = _key(description="how the array turns")
    compare_with: Literal["paper"] = _key(None, "print the reference paper's Table 3/4 values beside ours")
    survey: Survey = _key(None, "a survey line walked with the calibrated array")

    @model_validator(mode="after")
    def _fits_the_array(self):
        """No dipole within the sensors' reach; fixed error values for each sensor of the array."""
        pos, center = self.array.sensor_positions(), self.array.center
        for i, s in enumerate(self.field.sources):
            if s.kind != "dipole":
                continue
            # A source inside the array's reach makes the field singular at a sensor.
            r = np.linalg.norm(s.position - center) - np.linalg.norm(pos, axis=1).max()
            if r <= 1e-3:
                raise _Bad(f"is within {max(r, 0) * 1e3:.0f} mm of the array's reach (the dipole field is singular "
                           "there)", "field", "sources", i, "position")
        for name, info in ERROR_TERMS.items():
            term = getattr(self.sensor_errors, name, None)
            want = (len(pos), *info.shape)
            values = term.values if term is not None else None
            if values is not None and values.shape != want:
                got = "x".join(map(str, values.shape)) if values.ndim else "a scalar"
                raise _Bad(f"must be a {'x'.join(map(str, want))} array, got shape {got}", "sensor_errors", name,
                           "values")
            if values is not None and not np.all(np.isfinite(values)):
                raise _Bad("must contain finite numbers only", "sensor_errors", name, "values")
        return self


class RecordingScenario(_ScenarioBase):
    """A real single-sensor recording: no field, array or motion to simulate."""

    recording: Recording = _key(description="the recording")

    @model_validator(mode="after")
    def _folds(self):
        folds = max(self.recording.holdout_every, 1)
        if self.trials > folds:
            raise _Bad(f"a recording has {folds} distinct hold-out fold(s) (recording.holdout_every), "
                       f"got trials: {self.trials}", "trials")
        return self


_INPUT = Annotated[
    Union[Annotated[SimulatedScenario, Tag("simulated")], Annotated[RecordingScenario, Tag("recording")]],
    Discriminator(lambda v: "recording" if isinstance(v, dict) and "recording" in v else "simulated")]
_ADAPTER = TypeAdapter(_INPUT)


def _default(model, key: str):
    """A key's default as the model has it: the result dataclasses take theirs from here."""
    return model.model_fields[key].default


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
    """A motion; the fields a protocol does not use keep these values (0, (), None)."""

    protocol: str
    axes: tuple[str, ...] = ()
    samples_per_turn: int = 0
    samples: int = 0
    path: Path | None = None  # recorded: the data CSV
    truth: Path | None = None  # recorded: optional truth JSON
    sample_rate_hz: float = _default(_SimulatedMotion, "sample_rate_hz")
    attitude_noise_deg: float = _default(_SimulatedMotion, "attitude_noise_deg")  # deg RMS (an IMU), per sample
    attitude_delay_s: float = _default(_SimulatedMotion, "attitude_delay_s")  # s: attitude at t is true at t - delay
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
    """A real single-sensor recording (see magbench.io.recordings).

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
    stride: int = _default(Recording, "stride")
    movement_only: bool = _default(Recording, "movement_only")
    scalar: str = _default(Recording, "scalar")
    holdout_block_s: float = _default(Recording, "holdout_block_s")
    holdout_every: int = _default(Recording, "holdout_every")
    window_s: tuple[float, float] | None = _default(Recording, "window_s")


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
    survey: SurveySpec | None = None
    recording: RecordingSpec | None = None

    @property
    def n_sensors(self) -> int:
        return self.array.positions.shape[0]


# ----------------------------------------------------------------------------- one-line errors
def _unwrap(tp, disc=None):
    """A type without Annotated and Optional, and the discriminator key of a tagged union."""
    while True:
        if get_origin(tp) is Annotated:
            tp, *meta = get_args(tp)
            disc = next((m.discriminator for m in meta if getattr(m, "discriminator", None) is not None), disc)
        elif get_origin(tp) in (Union, types.UnionType) and len(members := [
                a for a in get_args(tp) if a is not type(None)]) == 1:
            tp = members[0]
        else:
            return tp, disc


def _members(tp, disc) -> dict:
    """{tag: member} of a tagged union."""
    out = {}
    for a in get_args(tp):
        tag = next((m.tag for m in get_args(a)[1:] if isinstance(m, Tag)), None) if get_origin(a) is Annotated else None
        out[tag if tag is not None else get_args(a.model_fields[disc].annotation)[0]] = a
    return out


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _locate(loc):
    """Follow a pydantic error location through the models.

    Returns the key path as written in messages ('field.sources[0].position': union tags
    dropped), the model that holds the last key, its FieldInfo and the (type, discriminator)
    expected there.
    """
    tp, disc = _unwrap(_INPUT)
    path, parent, info = "", None, None
    for item in loc:
        if disc is not None and item in (members := _members(tp, disc)):
            tp, disc = _unwrap(members[item])
            continue
        if isinstance(item, int):
            path += f"[{item}]"
            tp, disc = _unwrap(get_args(tp)[0]) if get_origin(tp) in (list, tuple) and get_args(tp) else (Any, None)
            continue
        path += f".{item}" if path else str(item)
        parent, info = (tp, tp.model_fields.get(item)) if _is_model(tp) else (None, None)
        tp, disc = _unwrap(info.annotation, info.discriminator) if info else (Any, None)
    return path, parent, info, tp, disc


def _keys(tp, disc) -> list[str]:
    """The keys a mapping of this model (or any member of this union) may have."""
    if disc is not None:
        return list(dict.fromkeys(k for m in _members(tp, disc).values() for k in _keys(*_unwrap(m))))
    return list(tp.model_fields) if _is_model(tp) else []


def _choices(value, choices) -> str:
    if not isinstance(value, str):
        return f"must be a string, got {show(value)}"
    near = difflib.get_close_matches(value, choices, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    return f"must be one of {', '.join(choices)}, got '{value}'{hint}"


_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"), "less_than": ("<", "lt"),
           "less_than_equal": ("<=", "le")}


def _line(file: str, e: dict) -> str:
    """One pydantic error as '<file>: <key.path>: <message>'."""
    kind, value, ctx = e["type"], e.get("input"), e.get("ctx") or {}
    bad = ctx.get("error")
    path, parent, info, tp, disc = _locate([*e["loc"], *(bad.loc if isinstance(bad, _Bad) else ())])
    if kind == "value_error":
        msg = str(bad)
    elif kind == "missing":
        msg = "missing value"
    elif kind == "extra_forbidden":
        allowed = list(parent.model_fields) if parent else []
        if parent is RecordingScenario:
            msg = ("not used with a recording (a real recording has no field, array or motion to simulate; "
                   f"allowed: {', '.join(allowed)})")
        else:
            near = difflib.get_close_matches(path.rsplit(".", 1)[-1], allowed, n=1)
            msg = "unknown key" + (f" (did you mean '{near[0]}'?)" if near else f" (allowed: {', '.join(allowed)})")
    elif kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        extra = info.json_schema_extra if info and isinstance(info.json_schema_extra, dict) else {}
        unit = f" {extra['unit']}" if "unit" in extra else ""
        msg = f"must be {op} {ctx[key]:g}{unit}, got {value}"
    elif kind == "finite_number":
        msg = f"must be finite, got {value}"
    elif kind in ("union_tag_invalid", "union_tag_not_found") and isinstance(value, dict):
        path = f"{path}.{disc}" if path else disc
        msg = "missing value" if disc not in value else _choices(value[disc], list(_members(tp, disc)))
    elif kind in ("model_type", "model_attributes_type", "union_tag_not_found", "dict_type"):
        keys = _keys(tp, disc)
        msg = f"must be a mapping{' with keys ' + ', '.join(keys) if keys else ''}, got {show(value)}"
    elif kind == "literal_error":
        msg = _choices(value, list(get_args(tp)))
    elif kind == "string_type":
        msg = f"must be a string, got {show(value)}"
    elif kind == "bool_type":
        msg = f"must be true or false, got {show(value)}"
    else:  # not reached by the models above; pydantic's own words
        msg = e["msg"]
    return f"{file}: {path}: {msg}" if path else f"{file}: {msg}"


def _validated(raw: dict, file: str) -> BaseModel:
    """The validated model of a scenario mapping, or ScenarioError with its first problem.

    An unknown key is reported before the others (a misspelt key also leaves one missing).
    """
    try:
        return _ADAPTER.validate_python(raw, context={"file": file})
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    inner = (first.get("ctx") or {}).get("error")
    if isinstance(inner, ScenarioError):  # an estimator list or a sweep point, already one line
        raise inner
    raise ScenarioError(_line(file, first))


def json_schema() -> dict:
    """The JSON Schema of a scenario file (pydantic's): keys, types, defaults, units, bounds."""
    return {"title": "magbench scenario", **_ADAPTER.json_schema()}


# ----------------------------------------------------------------------------- model -> Scenario
def _source(s) -> SourceSpec:
    if s.kind == "dipole":
        return SourceSpec("dipole", position=s.position, moment=s.moment_scale * s.moment)
    return SourceSpec("linear", gradient=s.gradient)


def _sensor_errors(m) -> SensorErrorSpec:
    if m is None:
        return SensorErrorSpec({k: ErrorTermSpec("off") for k in ERROR_TERMS}, 0.0)
    terms = {}
    for name in ERROR_TERMS:
        t = getattr(m, name)
        if t is None:
            terms[name] = ErrorTermSpec("off")
        elif t.uniform is not None:
            lo, hi = t.uniform
            terms[name] = ErrorTermSpec("uniform", lo, hi)
        else:
            terms[name] = ErrorTermSpec("values", values=t.values)
    return SensorErrorSpec(terms, m.noise_rms)


def _motion(m, base: Path | None) -> MotionSpec:
    if m.protocol == "recorded":
        root = base if base is not None else Path.cwd()
        return MotionSpec(m.protocol, path=root / m.path, truth=root / m.truth if m.truth is not None else None)
    common = {"sample_rate_hz": m.sample_rate_hz, "attitude_noise_deg": m.attitude_noise_deg,
              "attitude_delay_s": m.attitude_delay_s}
    if m.gyro is not None:
        common.update(gyro_bias_rad_s=m.gyro.bias_rad_s, gyro_noise_rad_s=m.gyro.noise_rad_s)
    if m.protocol == "axis-turns":
        return MotionSpec(m.protocol, axes=m.axes, samples_per_turn=m.samples_per_turn, **common)
    if m.protocol == "random":
        return MotionSpec(m.protocol, samples=m.samples, **common)
    return MotionSpec(m.protocol, samples=m.samples, **common, yaw_turns=m.yaw_turns, pitch_deg=m.pitch_deg,
                      pitch_period_s=m.pitch_period_s, roll_deg=m.roll_deg, roll_period_s=m.roll_period_s)


def _estimator_specs(items, file: str) -> tuple[EstimatorSpec, ...]:
    out = []
    for i, e in enumerate(items):
        key = f"{file}: estimators[{i}]"
        if isinstance(e, str):
            out.extend(parse_estimator_list(e, key))
        else:
            out.append(EstimatorSpec(e.name if e.name is not None else e.use, dict(e.options), key))
    return tuple(out)


def _scenario(m, raw: dict, file: str, base: Path | None) -> Scenario:
    common = dict(name=m.name if m.name is not None else Path(file).stem, seed=m.seed, trials=m.trials,
                  estimators=_estimator_specs(m.estimators, file),
                  source_file=Path(file) if file != "<scenario>" else None,
                  raw={k: copy.deepcopy(v) for k, v in raw.items() if k != "sweep"},
                  sweep=tuple(m.sweep.items()) if m.sweep else ())
    if isinstance(m, RecordingScenario):
        r = m.recording
        window = (float(r.window_s[0]), float(r.window_s[1])) if r.window_s is not None else None
        return Scenario(
            field=FieldSpec(np.full(3, np.nan), "recorded (unknown)", ()),
            array=ArraySpec("single", np.zeros((1, 3)), np.zeros(3)),
            sensor_errors=SensorErrorSpec({}, float("nan")),
            motion=MotionSpec("recording"),
            recording=RecordingSpec(r.file, r.format, r.stride, r.movement_only, r.scalar, r.holdout_block_s,
                                    r.holdout_every, window),
            **common)
    geo, s = m.field.geomagnetic, m.survey
    return Scenario(
        field=FieldSpec(geo._enu if geo is not None else np.zeros(3), geo._how if geo is not None else "none",
                        tuple(map(_source, m.field.sources))),
        array=ArraySpec(m.array.kind, m.array.sensor_positions(), m.array.center),
        sensor_errors=_sensor_errors(m.sensor_errors),
        motion=_motion(m.motion, base),
        survey=SurveySpec(s.start, s.end, s.samples, s.sway_deg, s.sway_period_m, tuple(map(_source, s.targets)),
                          s.background_beyond_m) if s is not None else None,
        **common)


# ----------------------------------------------------------------------------- entry points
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


def from_dict(raw: dict, *, file: str = "<scenario>", base: Path | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML). `base` resolves relative data paths."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{file}: a scenario must be a YAML mapping at the top level")
    return _scenario(_validated(raw, file), raw, file, base)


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


def _points(raw: dict, sweep):
    """The cross product of a sweep [(path, values)]: ({path: value}, a copy of raw with them set)."""
    sweep = list(sweep)
    for combo in itertools.product(*(values for _, values in sweep)):
        point, values = copy.deepcopy(raw), {}
        for (path, _), v in zip(sweep, combo):
            try:
                _set_path(point, path, v)
            except (KeyError, IndexError, ValueError, TypeError):
                raise _Bad(f"'{path}' is not a key path into this scenario (e.g. field.sources.0.moment_scale)",
                           path) from None
            values[path] = v
        yield values, point


def sweep_points(scn: Scenario) -> list[tuple[dict, Scenario]]:
    """The cross product of a scenario's sweep: [({path: value}, Scenario)], each validated."""
    if not scn.sweep:
        return [({}, scn)]
    file = str(scn.source_file) if scn.source_file else "<scenario>"
    base = scn.source_file.parent if scn.source_file else None
    points = []
    for values, raw in _points(scn.raw, scn.sweep):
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
