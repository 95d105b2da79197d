"""The accuracy regression gate: passes on the same numbers, fails on worse ones, refuses bad files."""

import json

import pandas as pd

from magbench.cli import main
from magbench.testing import SCENARIOS


def make(tmp_path):
    bl = tmp_path / "baseline.json"
    assert main(["baseline", str(SCENARIOS / "geomagnetic.yaml"), "--seeds", "2", "--out", str(bl)]) == 0
    assert main(["run", str(SCENARIOS / "geomagnetic.yaml"), "--seeds", "2", "--quiet", "--out",
                 str(tmp_path / "res")]) == 0
    return bl, tmp_path / "res" / "geomagnetic" / "trials.csv"


def test_gate_passes_on_the_same_run_and_fails_on_a_regression(tmp_path, capsys):
    bl, csv = make(tmp_path)
    doc = json.loads(bl.read_text())
    assert doc["scenarios"]["geomagnetic"]["seeds"] == 2 and "ti-casadi" in doc["scenarios"]["geomagnetic"]["metrics"]
    assert main(["check", str(bl), "--results", str(tmp_path / "res")]) == 0
    assert main(["check", str(bl)]) == 0  # running afresh gives the same numbers
    # A regression: ti-casadi's tensor RMSE (0.85 nT/m) 10 % worse, vmf losing a seed.
    t = pd.read_csv(csv)
    t.loc[t.estimator == "ti-casadi", "tensor_rmse"] *= 1.10
    t.loc[(t.estimator == "vmf") & (t.seed == 1), "status"] = "not_converged"
    t.to_csv(csv, index=False)
    capsys.readouterr()
    assert main(["check", str(bl), "--results", str(tmp_path / "res")]) == 1
    out = capsys.readouterr().out
    bad = [line for line in out.splitlines() if "REGRESSED" in line]
    assert len(bad) == 2
    assert any("ti-casadi | tensor_rmse" in line and "+10.00 %" in line for line in bad)
    assert any("vmf | success_rate" in line for line in bad)
    # 4 % worse is inside the 5 % tolerance.
    t.loc[t.estimator == "ti-casadi", "tensor_rmse"] *= 1.04 / 1.10
    t.loc[t.estimator == "vmf", "status"] = "converged"
    t.to_csv(csv, index=False)
    assert main(["check", str(bl), "--results", str(tmp_path / "res")]) == 0


def test_gate_refuses_a_bad_baseline_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "b.json"
    bad.write_text("{not json")
    assert main(["check", str(bad)]) == 2
    bad.write_text(json.dumps({"format": "something-else"}))
    assert main(["check", str(bad)]) == 2
    assert "format: expected 'magbench-baseline-1'" in capsys.readouterr().err
