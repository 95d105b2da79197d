"""Format versions (issue 28 item 6): trials.csv, estimates.json and baseline.json name their
format; this magbench reads its own back unchanged, and an older or unknown one stops with one
line that names the file, its format and the command that remakes it (exit 2 from the CLI)."""

import json

import pandas as pd
import pytest

from magbench.bench import compare, gate
from magbench.bench.testing import SCENARIOS
from magbench.cli import main
from magbench.io import results, scenario
from magbench.io.results import ESTIMATES_FORMAT, TRIALS_FORMAT, FormatVersionError, read_estimates, read_trials


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """One seed of vmf on geomagnetic, written by `magbench run`."""
    out = tmp_path_factory.mktemp("formats")
    assert main(["run", str(SCENARIOS / "geomagnetic.yaml"), "--seeds", "1", "--estimators", "vmf", "--quiet",
                 "--out", str(out)]) == 0
    return out / "geomagnetic"


def _copy(folder, dest):
    dest.mkdir()
    for name in ("trials.csv", "estimates.json"):
        (dest / name).write_bytes((folder / name).read_bytes())
    return dest


def test_a_run_writes_and_reads_back_its_formats(run_folder):
    assert (run_folder / "trials.csv").read_text().startswith("format,")
    t = read_trials(run_folder / "trials.csv")
    assert (t["format"] == TRIALS_FORMAT).all() and len(t) == 1 and t.estimator[0] == "vmf"
    doc = json.loads((run_folder / "estimates.json").read_text())
    assert doc["format"] == ESTIMATES_FORMAT
    est = read_estimates(run_folder / "estimates.json")
    assert est == doc["estimates"] and est[0]["estimator"] == "vmf" and len(est[0]["params"]["T13"]) == 3


def test_the_trials_round_trip_through_the_file(tmp_path):
    """The table in memory and the table read back agree: the same columns, the same values
    (the writer keeps 10 significant digits: relative 5e-10)."""
    from magbench.bench import runner
    from magbench.report import document

    scn = scenario.load(SCENARIOS / "geomagnetic.yaml")
    res = runner.run_sweep(scn, seeds=1, estimators=scn.estimators[:1], jobs=1)
    back = read_trials(document.write(res, tmp_path, 1) / "trials.csv")
    pd.testing.assert_frame_equal(back, res.trials, check_dtype=False, check_exact=False, rtol=1e-9)
    assert read_estimates(tmp_path / scn.name / "estimates.json") == json.loads(json.dumps(res.estimates))


def test_an_unversioned_trials_csv_gives_one_line_with_the_command(run_folder, tmp_path, capsys):
    old = _copy(run_folder, tmp_path / "geomagnetic")
    t = pd.read_csv(old / "trials.csv").drop(columns="format")
    t.to_csv(old / "trials.csv", index=False)
    with pytest.raises(FormatVersionError) as err:
        read_trials(old / "trials.csv")
    msg = str(err.value)
    assert msg == (f"{old / 'trials.csv'}: format magbench-trials-0 (before format versions); remake it: "
                   f"`magbench run scenarios/geomagnetic.yaml --out {tmp_path}`")
    assert main(["report", str(old), "--out", str(tmp_path / "page.html")]) == 2
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert len(err_lines) == 1 and "magbench-trials-0 (before format versions)" in err_lines[0]


def test_a_newer_trials_format_names_the_one_this_magbench_reads(run_folder, tmp_path):
    new = _copy(run_folder, tmp_path / "geomagnetic")
    t = pd.read_csv(new / "trials.csv").assign(format="magbench-trials-9")
    t.to_csv(new / "trials.csv", index=False)
    with pytest.raises(FormatVersionError, match=r"format magbench-trials-9 \(this magbench reads magbench-trials-1\)"):
        read_trials(new / "trials.csv")


def test_the_remake_command_is_the_one_run_json_records(run_folder, tmp_path):
    folder = _copy(run_folder, tmp_path / "dipole")
    (folder / "run.json").write_text(json.dumps({"command": ["/usr/bin/magbench", "run", "scenarios/dipole.yaml",
                                                             "--seeds", "20", "--out", "my results"]}))
    assert results.rerun_command(folder) == "magbench run scenarios/dipole.yaml --seeds 20 --out 'my results'"
    (folder / "run.json").write_text(json.dumps({"command": ["pytest", "-q"]}))  # not a run: the usual command
    assert results.rerun_command(folder) == f"magbench run scenarios/dipole.yaml --out {tmp_path}"


def test_an_unversioned_estimates_json_gives_one_line(run_folder, tmp_path):
    old = _copy(run_folder, tmp_path / "geomagnetic")
    (old / "estimates.json").write_text(json.dumps(read_estimates(old / "estimates.json")))  # the bare list
    with pytest.raises(FormatVersionError, match=r"estimates.json: format magbench-estimates-0 \(before format "
                                                 r"versions\); remake it: `magbench run scenarios/geomagnetic.yaml"):
        read_estimates(old / "estimates.json")


def test_compare_reruns_instead_of_reusing_an_old_format(run_folder, tmp_path):
    """compare.reusable gives the one line as its reason (compare then runs the built-ins)."""
    old = _copy(run_folder, tmp_path / "geomagnetic")
    pd.read_csv(old / "trials.csv").drop(columns="format").to_csv(old / "trials.csv", index=False)
    run_doc = json.loads((run_folder / "run.json").read_text())
    (old / "run.json").write_text(json.dumps(run_doc))
    scn = scenario.load(SCENARIOS / "geomagnetic.yaml")
    reason = compare.reusable(scn, ["vmf"], run_doc["seeds"], tmp_path)
    assert isinstance(reason, str) and "format magbench-trials-0 (before format versions)" in reason


def test_an_unversioned_baseline_gives_one_line_with_the_command(tmp_path, capsys):
    bl = tmp_path / "results" / "baseline.json"
    bl.parent.mkdir()
    bl.write_text(json.dumps({"scenarios": {"dipole": {"file": "../scenarios/dipole.yaml", "seeds": 3},
                                            "vehicle": {"file": "../scenarios/vehicle.yaml", "seeds": 3}}}))
    with pytest.raises(FormatVersionError) as err:
        gate.load_baseline(bl)
    assert str(err.value) == (f"{bl}: format magbench-baseline-0 (before format versions); remake it: "
                              f"`magbench baseline {tmp_path}/scenarios/dipole.yaml {tmp_path}/scenarios/vehicle.yaml "
                              f"--seeds 3 --out {bl}`")
    assert main(["check", str(bl)]) == 2
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert len(err_lines) == 1 and "magbench-baseline-0" in err_lines[0]
