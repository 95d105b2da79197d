"""magbench.run, the notebook API (magbench/api.py): the same trials as `magbench run`, the
files it writes, and a scenario named or given by path."""

from pathlib import Path

import pandas as pd
import pytest
import yaml

import magbench
from magbench import api
from magbench.analysis import registry
from magbench.bench import locations
from magbench.bench.testing import SCENARIOS, with_changes
from magbench.cli import main
from magbench.errors import MagbenchInputError

# the paper's dipole scenario with 60 samples per turn: 2 seeds of vmf and ti-newton in ~3 s
ESTIMATORS = ["vmf", "ti-newton"]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("scn") / "small.yaml"
    raw = with_changes(SCENARIOS / "dipole.yaml", name="small", compare_with=None,
                       motion={"protocol": "axis-turns", "axes": ["-x", "-y", "-z"], "samples_per_turn": 60})
    path.write_text(yaml.safe_dump({k: v for k, v in raw.items() if v is not None}))
    return path


@pytest.fixture(scope="module")
def result(small, tmp_path_factory):
    return magbench.run(small, seeds=2, estimators=ESTIMATORS, out=tmp_path_factory.mktemp("api"))


def test_run_gives_the_trials_of_the_command_line(small, result, tmp_path):
    assert main(["run", str(small), "--seeds", "2", "--jobs", "1", "--quiet", "--out", str(tmp_path),
                 "--estimators", ",".join(ESTIMATORS)]) == 0
    cli = pd.read_csv(tmp_path / "small" / "trials.csv")
    assert list(result.trials.estimator) == ESTIMATORS * 2 and list(result.trials.seed) == [1, 1, 2, 2]
    accuracy = [c for c in cli.columns if registry.get(c) is None or registry.column(c).role != "timing"]
    # trials.csv holds 10 significant digits (markdown.write's float_format)
    pd.testing.assert_frame_equal(result.trials[accuracy].reset_index(drop=True), cli[accuracy],
                                  check_dtype=False, rtol=1e-9)


def test_result_holds_the_files_it_wrote(result):
    assert result.out.name == "small"
    assert result.tables == (result.out / "tables.md").read_text()
    assert result.tables.startswith("# small: 2 seed(s)")
    assert result.figures and all(f.is_file() and f.read_bytes()[:4] == b"\x89PNG" for f in result.figures)
    assert result.kind == "array" and result._repr_markdown_() == result.tables


def test_summary_is_the_medians_of_the_headline_metrics(result):
    s = result.summary()
    assert list(s.index) == ESTIMATORS
    assert (s.converged == "2/2").all()
    heading = registry.heading("err_E13")
    for name, g in result.trials.groupby("estimator"):
        assert s.loc[name, heading] == pytest.approx(g.err_E13.median(), rel=1e-12)
        assert s.loc[name, f"{heading} low"] <= s.loc[name, heading] <= s.loc[name, f"{heading} high"]


def test_estimators_as_one_string_and_no_plots(small, tmp_path):
    r = api.run(str(small), seeds=1, estimators="vmf", out=tmp_path, plots=False)
    assert list(r.trials.estimator) == ["vmf"] and r.figures == []
    assert not list((tmp_path / "small").glob("*.png"))


def test_a_scenario_by_name_or_path():
    assert Path(locations.scenario_path("dipole")) == SCENARIOS / "dipole.yaml"
    assert Path(locations.scenario_path(str(SCENARIOS / "vehicle.yaml"))) == SCENARIOS / "vehicle.yaml"
    with pytest.raises(MagbenchInputError, match="scenario 'no-such': no such file, and not a bundled scenario "
                                                 r"\(bundled: .*dipole"):
        api.run("no-such", seeds=1)
    with pytest.raises(MagbenchInputError, match="seeds: must be >= 1"):
        api.run("dipole", seeds=0)
