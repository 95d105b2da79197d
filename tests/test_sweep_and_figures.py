"""Sweeps (one sub-scenario per point, swept values as columns) and figures."""

import pandas as pd
import pytest
import yaml

from magbench.bench.testing import SCENARIOS, with_changes
from magbench.cli import main
from magbench.errors import ScenarioError
from magbench.io import scenario
from magbench.io.sweep import sweep_points


def write(tmp_path, raw, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def test_sweep_cross_product_and_columns(tmp_path):
    raw = with_changes(SCENARIOS / "background-sweep.yaml", trials=1,
                       motion={"protocol": "random", "samples": 100}, estimators=["vmf", "ti-casadi"],
                       sweep={"field.sources.0.moment_scale": [0, 1], "motion.samples": [60, 120]})
    p = write(tmp_path, raw)
    points = sweep_points(scenario.load(p))
    assert [v for v, _ in points] == [{"field.sources.0.moment_scale": a, "motion.samples": b}
                                      for a in (0, 1) for b in (60, 120)]
    off = points[0][1].field.sources[0]
    assert (off.moment_scale * off.moment).tolist() == [0, 0, 0] and points[3][1].motion.samples == 120
    assert main(["run", str(p), "--quiet", "--plots", "--out", str(tmp_path / "out")]) == 0
    d = tmp_path / "out" / "background-sweep"
    t = pd.read_csv(d / "trials.csv")
    after_seed = t.columns.get_loc("seed") + 1  # the swept values follow the seed
    assert list(t.columns[after_seed:after_seed + 2]) == ["field.sources.0.moment_scale", "motion.samples"]
    assert len(t) == 8
    assert (t[t["field.sources.0.moment_scale"] == 0].ct_theory_mean < 1e-6).all()
    assert (t[t["field.sources.0.moment_scale"] == 1].ct_theory_mean > 200).all()
    tables = (d / "tables.md").read_text()
    for png in ("ct_along_motion.png", "error_distributions.png", "sweep.png"):
        assert (d / png).stat().st_size > 10_000 and f"]({png})" in tables


@pytest.mark.parametrize("sweep, words", [
    ({"field.sources.7.moment_scale": [1]}, "is not a key path"),
    ({"field.sources.0.moment_scale": []}, "must be a non-empty list"),
    ({"field.sources.0.moment_scale": [-1]}, "moment_scale: must be >= 0"),
])
def test_bad_sweeps_name_the_key(tmp_path, sweep, words):
    raw = with_changes(SCENARIOS / "background-sweep.yaml", sweep=sweep)
    with pytest.raises(ScenarioError, match=words):
        sweep_points(scenario.load(write(tmp_path, raw)))
