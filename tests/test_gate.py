"""The accuracy regression gate: passes on the same numbers, fails on worse ones, refuses bad files."""

import json
import os

import pandas as pd
import yaml

from magbench.analysis import registry
from magbench.bench import gate
from magbench.bench.testing import ROOT, SCENARIOS
from magbench.cli import main
from magbench.estimators.vmf import VMF
from magbench.models.tensor import RelativeCalibration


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
    assert ("format something-else (this magbench reads magbench-baseline-1); remake it: "
            "`magbench baseline SCENARIO.yaml ... --out") in capsys.readouterr().err


# ----------------------------------------------------------------------------- a 10 % regression is caught
class WorsenedVMF(VMF):
    """VMF whose estimate is moved away from the truth: T - T_true and E - E_true scaled by
    MAGBENCH_TEST_WORSEN (1: VMF itself). Errors are norms, so err_* scale by exactly that."""

    name = "worsened-vmf"

    def _fit(self, data):
        res = super()._fit(data)
        f = float(os.environ.get("MAGBENCH_TEST_WORSEN", "1"))
        est, true = res.params.as_vector(), data.truth.relative().as_vector()
        res.params = RelativeCalibration.from_vector(true + f * (est - true))
        return res


def _worsened_scenario(tmp_path, **changes):
    raw = yaml.safe_load((SCENARIOS / "dipole.yaml").read_text())
    raw.update(name="gate-worsened", trials=3, estimators=[{"use": f"{__name__}:WorsenedVMF"}],
               motion={**raw["motion"], "samples_per_turn": 60}, **changes)
    raw.pop("compare_with")
    path = tmp_path / "worsened.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_gate_fails_a_15_percent_regression_and_passes_a_3_percent_one(tmp_path, capsys, monkeypatch):
    path = _worsened_scenario(tmp_path)
    bl = tmp_path / "baseline.json"
    monkeypatch.setenv("MAGBENCH_TEST_WORSEN", "1")
    assert main(["baseline", str(path), "--out", str(bl), "--jobs", "1"]) == 0
    base = json.loads(bl.read_text())["scenarios"]["gate-worsened"]["metrics"]
    assert {"err_E13", "tensor_rmse", "eff_E13", "success_rate"} <= set(base[f"{__name__}:WorsenedVMF"])
    assert {"crlb_E13", "crlb_tensor"} <= set(base["CRLB (full model)"])  # the bound is gated too
    capsys.readouterr()
    monkeypatch.setenv("MAGBENCH_TEST_WORSEN", "1.15")
    assert main(["check", str(bl), "--jobs", "1"]) == 1
    bad = [line for line in capsys.readouterr().out.splitlines() if "REGRESSED" in line]
    for metric in ("err_T13", "err_E13", "err_T24", "err_E24", "eff_E13"):
        assert any(f"| {metric} |" in line for line in bad), metric
    assert any("| err_E13 |" in line and "+15.00 %" in line for line in bad)
    monkeypatch.setenv("MAGBENCH_TEST_WORSEN", "1.03")
    assert main(["check", str(bl), "--jobs", "1"]) == 0


def test_gate_fails_on_a_changed_scenario_unless_accepted(tmp_path, capsys):
    path = _worsened_scenario(tmp_path)
    bl = tmp_path / "baseline.json"
    assert main(["baseline", str(path), "--out", str(bl), "--jobs", "1"]) == 0
    raw = yaml.safe_load(path.read_text())
    raw["sensor_errors"]["noise_rms"] = 0.1000001  # any change to the file's content
    path.write_text(yaml.safe_dump(raw))
    capsys.readouterr()
    assert main(["check", str(bl), "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert f"{path}: scenario 'gate-worsened' differs from the one the baseline was made with" in err
    assert main(["check", str(bl), "--jobs", "1", "--accept-changed-scenarios"]) == 0


def test_committed_baseline_gates_within_ten_percent():
    """results/baseline.json: every gated metric's slack is at most 10 % of its value, apart
    from the stated round-off floors; the model tensor, the efficiencies and the bound are in."""
    doc = gate.load_baseline(ROOT / "results" / "baseline.json")  # also refuses rel > 10 %, abs > floor
    tols = {**registry.tolerances(), **doc["tolerances"]}
    seen = set()
    for sc in doc["scenarios"].values():
        for metrics in sc["metrics"].values():
            for metric, b in metrics.items():
                seen.add(metric)
                slack = max(tols[metric]["abs"], tols[metric]["rel"] * abs(b))
                assert slack <= 0.10 * abs(b) or slack <= registry.floor(metric), (metric, b, slack)
    assert {"tensor_rmse_model", "eff_E13", "eff_tensor", "crlb_E13", "crlb_tensor"} <= seen
