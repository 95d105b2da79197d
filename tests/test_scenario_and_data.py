"""Scenario validation (one-line errors naming file and key), recorded-data round trip, CLI."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from magbench.bench.testing import SCENARIOS, with_changes
from magbench.cli import main
from magbench.errors import DataFileError, ScenarioError
from magbench.io import scenario
from magbench.io.data import read_recorded, write_recorded
from magbench.io.schema import MOTION_PROTOCOLS, RandomMotion, Recording, json_schema
from magbench.sim.fields import geomagnetic_of
from magbench.sim.simulate import simulate


def write_yaml(tmp_path, raw, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.parametrize("change, key, words", [
    ({"arrray": {"kind": "cross", "baseline": 0.5}}, "arrray", "did you mean 'array'"),
    ({"array": {"kind": "cross", "baseline": -0.5}}, "array.baseline", "must be > 0 m, got -0.5"),
    ({"array": {"kind": "cross"}}, "array.baseline", "missing value"),
    ({"array": {"kind": "cross", "baseline": "half"}}, "array.baseline", "must be a number"),
    ({"field": {"geomagnetic": {"total": 55000, "inclination": 60, "declination": 5},
                "sources": [{"kind": "dipole", "position": [4.4, 1.5], "moment": [1, 2, 3]}]}},
     "field.sources[0].position", "must be a 3 array"),
    ({"field": {"geomagnetic": {"total": 55000, "inclination": 60, "declination": 5},
                "sources": [{"kind": "dipole", "position": [0, 0, 0], "moment": [1, 2, 3]}]}},
     "field.sources[0].position", "singular"),
    ({"sensor_errors": {"noise_rms": -1}}, "sensor_errors.noise_rms", "must be >= 0"),
    ({"sensor_errors": {"scale": {"uniform": [1, -1]}}}, "sensor_errors.scale.uniform", "above high"),
    ({"sensor_errors": {"offset": {"values": [[1, 2, 3]]}}}, "sensor_errors.offset.values", "must be a 4x3"),
    ({"motion": {"protocol": "axis-turn"}}, "motion.protocol", "did you mean 'axis-turns'"),
    ({"motion": {"protocol": "axis-turns", "axes": ["-w"]}}, "motion.axes[0]", "must be one of x, y, z"),
    ({"trials": 0}, "trials", "must be >= 1"),
    ({"field": {"geomagnetic": {"vector_enu": [0, 2e4, -4e4], "inclination": 60}}}, "field.geomagnetic.inclination",
     "applies with total only"),
])
def test_bad_scenarios_give_one_line_errors_naming_file_and_key(tmp_path, change, key, words):
    path = write_yaml(tmp_path, with_changes(SCENARIOS / "dipole.yaml", **change))
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: {key}: ") and words in msg


def test_every_sweep_point_is_checked_on_load(tmp_path):
    path = write_yaml(tmp_path, with_changes(SCENARIOS / "dipole.yaml", sweep={"array.baseline": [0.5, -1]}))
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    assert str(err.value) == f"{path} [sweep array.baseline=-1]: array.baseline: must be > 0 m, got -1"


def test_json_schema_lists_the_motion_protocols_and_each_keys_bounds():
    defs = json_schema()["$defs"]
    motion = defs["SimulatedScenario"]["properties"]["motion"]
    assert sorted(motion["discriminator"]["mapping"]) == sorted(MOTION_PROTOCOLS)
    sources = defs["FieldSection"]["properties"]["sources"]["items"]
    assert sorted(sources["discriminator"]["mapping"]) == ["dipole", "linear"]
    baseline = defs["CrossArray"]["properties"]["baseline"]
    assert baseline["exclusiveMinimum"] == 0 and baseline["unit"] == "m" and "(m)" in baseline["description"]
    pitch = defs["VehicleMotion"]["properties"]["pitch_deg"]
    assert (pitch["minimum"], pitch["maximum"], pitch["default"], pitch["unit"]) == (0, 85, 0, "deg")
    noise = defs["SensorErrors"]["properties"]["noise_rms"]
    assert (noise["minimum"], noise["default"], noise["unit"]) == (0, 0.1, "nT")
    assert defs["SensorErrors"]["properties"]["hard_iron"]["default"] == {"uniform": [-15, 15]}
    assert defs["SimulatedScenario"]["properties"]["trials"]["minimum"] == 1
    # One default per key: the result's defaults are the schema's.
    sim = RandomMotion(protocol="random", samples=5)
    assert sim.sample_rate_hz == defs["RandomMotion"]["properties"]["sample_rate_hz"]["default"] == 10
    rec = Recording(file="f.mat", format="broad")
    assert (rec.holdout_every, rec.holdout_block_s) == tuple(
        defs["Recording"]["properties"][k]["default"] for k in ("holdout_every", "holdout_block_s"))


def test_committed_scenarios_are_valid_under_the_json_schema():
    jsonschema = pytest.importorskip("jsonschema")
    validator = jsonschema.Draft202012Validator(json_schema())
    files = [p for p in SCENARIOS.glob("*.yaml") if p.name != "suite.yaml"]
    assert len(files) > 10
    for p in files:
        assert not list(validator.iter_errors(yaml.safe_load(p.read_text()))), p.name
    bad = with_changes(SCENARIOS / "dipole.yaml", array={"kind": "cross", "baseline": 0})
    assert not validator.is_valid(bad)


def test_yaml_syntax_error_names_line_and_column(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\narray: {kind: cross, baseline: 0.5\nmotion: {}\n")
    with pytest.raises(ScenarioError, match=r"bad.yaml:\d+:\d+: YAML syntax error"):
        scenario.load(p)


def test_cli_exits_2_with_one_line_and_no_traceback(tmp_path):
    path = write_yaml(tmp_path, with_changes(SCENARIOS / "dipole.yaml", array={"kind": "cross", "baseline": 0}))
    proc = subprocess.run([sys.executable, "-m", "magbench.cli", "run", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "array.baseline" in proc.stderr


def test_committed_scenarios_are_the_papers_setup(dipole, geomagnetic):
    assert np.linalg.norm(geomagnetic_of(dipole.field.geomagnetic)) == pytest.approx(55000)
    (src,) = dipole.field.sources
    assert src.position.tolist() == [4.4, 1.5, 2.2] and src.moment.tolist() == [106, 128, 163]
    assert np.allclose(dipole.array.positions[:, :2], [[0.25, 0], [0, 0.25], [-0.25, 0], [0, -0.25]])
    assert dipole.motion.axes == ("-x", "-y", "-z") and dipole.motion.samples_per_turn == 360
    assert dipole.sensor_errors.noise_rms_nT == 0.1
    terms = dipole.sensor_errors.terms
    assert tuple(terms["misalignment"].uniform) == (-2, 2)
    assert tuple(terms["hard_iron"].uniform) == (-15, 15)
    assert geomagnetic.field.sources == ()


def test_recorded_round_trip_is_exact(tmp_path, dipole):
    data = simulate(dipole, 5)
    write_recorded(data, tmp_path)
    raw = with_changes(SCENARIOS / "dipole.yaml", motion={"protocol": "recorded", "path": "data.csv",
                                                         "truth": "truth.json"})
    scn = scenario.load(write_yaml(tmp_path, raw))
    back = simulate(scn, 0)
    assert np.array_equal(back.measurements, data.measurements)
    assert np.array_equal(back.t, data.t)
    assert np.allclose(back.attitudes.as_matrix(), data.attitudes.as_matrix(), atol=1e-15)
    assert np.array_equal(back.truth.A, data.truth.A) and np.array_equal(back.truth.G_true, data.truth.G_true)
    assert np.array_equal(back.truth.relative().E13, data.truth.relative().E13)


def test_recorded_bad_rows_are_reported_by_line(tmp_path, dipole):
    data = simulate(dipole, 5).take(slice(0, 30))
    csv_path, _ = write_recorded(data, tmp_path)
    lines = csv_path.read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[2], "nan", 1)
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match="dropped 1 row"):
        back = read_recorded(csv_path, data.positions)
    assert back.n_samples == 29 and back.meta["dropped_rows"] == 1
    lines[5] = lines[5] + ",1.0"
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFileError, match=r"data.csv:6: "):
        read_recorded(csv_path, data.positions)
    lines[5] = lines[5].rsplit(",", 1)[0].replace(lines[5].split(",")[1], "abc", 1)
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFileError, match=r"data.csv:6: not a number: 'abc'"):
        read_recorded(csv_path, data.positions)


def test_magbench_run_writes_theory_and_raw_ct(tmp_path, capsys):
    rc = main(["run", str(SCENARIOS / "dipole.yaml"), "--seeds", "1", "--estimators", "vmf", "--out", str(tmp_path)])
    out = (tmp_path / "dipole" / "tables.md").read_text()  # the terminal shows the headline only
    assert rc == 0
    theory = next(line for line in out.splitlines() if line.startswith("| theory"))
    assert "221.0" in theory and "0.720" in theory
    assert any(line.startswith("| raw (uncalibrated)") for line in out.splitlines())
    assert (tmp_path / "dipole" / "trials.csv").exists()


def test_simulate_command_writes_the_recorded_format(tmp_path):
    assert main(["simulate", str(SCENARIOS / "geomagnetic.yaml"), "--out", str(tmp_path)]) == 0
    header = (tmp_path / "data.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "m1_x", "m1_y", "m1_z"] and header[-5:] == ["qw", "qx", "qy", "qz", "scalar"]
    assert len(header) == 1 + 12 + 4 + 1


@pytest.mark.parametrize("name, estimators", [("dipole", "vmf,ti-casadi,ti-scipy"),
                                              ("sensor-random", "sphere-fit,attitude-fit,scalar-fit")])
def test_simulated_then_recorded_gives_the_in_memory_estimates(tmp_path, name, estimators):
    """`magbench simulate` writes a trial; read back as a recorded scenario it must give the
    same estimates as the in-memory run of that seed (the CSV holds 17 significant digits)."""
    from magbench.io.results import read_estimates

    src = SCENARIOS / f"{name}.yaml"
    seed = scenario.load(src).seed
    assert main(["simulate", str(src), "--out", str(tmp_path / "rec")]) == 0
    raw = with_changes(src, motion={"protocol": "recorded", "path": "rec/data.csv", "truth": "rec/truth.json"},
                       trials=1)
    rec = write_yaml(tmp_path, raw)
    for scn_file, out in ((src, "mem"), (rec, "rec")):
        assert main(["run", str(scn_file), "--seeds", "1", "--estimators", estimators, "--quiet",
                     "--out", str(tmp_path / out)]) == 0
    mem = read_estimates(tmp_path / "mem" / name / "estimates.json")
    back = read_estimates(tmp_path / "rec" / name / "estimates.json")
    assert [e["estimator"] for e in mem] == [e["estimator"] for e in back] and len(mem) == 3
    for a, b in zip(mem, back, strict=True):
        assert a["seed"] == seed and a["status"] == b["status"]
        va = np.concatenate([np.ravel(v) for v in (a.get("params") or {}).values()] +
                            [np.ravel(s[k]) for s in a.get("sensors", []) for k in ("M", "o_nT")])
        vb = np.concatenate([np.ravel(v) for v in (b.get("params") or {}).values()] +
                            [np.ravel(s[k]) for s in b.get("sensors", []) for k in ("M", "o_nT")])
        np.testing.assert_allclose(vb, va, rtol=1e-12, atol=1e-9)


def test_scalar_reference_round_trips_through_csv(tmp_path):
    from magbench.bench.testing import SCENARIOS as S

    data = simulate(scenario.load(S / "sensor-random.yaml"), 2)
    csv_path, _ = write_recorded(data, tmp_path)
    back = read_recorded(csv_path, data.positions)
    assert np.array_equal(back.scalar, data.scalar) and np.array_equal(back.measurements, data.measurements)
