"""Runner and report: the paper's qualitative results, plug-ins, failure isolation, outputs."""


import numpy as np
import pandas as pd
import pytest

from magbench.analysis import registry
from magbench.bench import runner
from magbench.bench.testing import SCENARIOS, with_changes
from magbench.cli import main
from magbench.estimators.base import Estimator
from magbench.io import scenario
from magbench.io.estimator_spec import parse_estimator_list
from magbench.io.results import read_estimates
from magbench.io.schema import RandomMotion
from magbench.sim.simulate import simulate

SPECS = parse_estimator_list("vmf,ti-scipy,ti-casadi")


def test_estimator_list_syntax():
    specs = parse_estimator_list("vmf, ti-scipy[jac=2-point,xtol=1e-9],pkg.mod:Cls[a=1]")
    assert [s.name for s in specs] == ["vmf", "ti-scipy", "pkg.mod:Cls"]
    assert specs[1].options == {"jac": "2-point", "xtol": 1e-9} and specs[2].options == {"a": 1}
    assert runner.label(specs[1]) == "ti-scipy[jac=2-point,xtol=1e-09]"


@pytest.mark.parametrize("text, words", [("vmff", "did you mean 'vmf'"),
                                         ("ti-scipy[jak=2-point]", "did you mean 'jac'"),
                                         ("ti-scipy[jac=3]", "jac must be one of"),
                                         ("nosuchpkg.mod:Cls", "cannot import 'nosuchpkg.mod'")])
def test_bad_estimator_names_and_options_fail_before_running(dipole, text, words):
    from magbench.errors import MagbenchInputError

    with pytest.raises(MagbenchInputError, match=words):
        runner.run(dipole, seeds=1, estimators=parse_estimator_list(text))


def test_uniform_field_vmf_and_ti_both_calibrate(geomagnetic):
    # Paper Fig. 6: in a uniform field VMF and TI give C_T ~ 0 (here below the noise level:
    # 0.1 nT per reading over 0.5 m gives ~0.3 nT/m per element, ~1 nT/m in C_T).
    t = runner.run(geomagnetic, seeds=2, estimators=SPECS).trials
    assert (t.status == "converged").all(), t[["estimator", "message"]]
    assert (t.ct_mean < 2.0).all() and (t.tensor_rmse < 2.0).all()
    assert (t.ct_raw_mean > 1000).all()


def test_paper_protocol_vmf_fails_and_ti_keeps_ct_constant(dipole):
    t = runner.run(dipole, seeds=1, estimators=parse_estimator_list("vmf,ti-casadi")).trials.set_index("estimator")
    theory_rms = t.ct_theory_rms.iloc[0]
    assert t.loc["vmf", "ct_rms"] > 10 * theory_rms  # VMF-calibrated C_T varies (paper: 5.3 vs 0.72)
    assert abs(t.loc["vmf", "ct_mean"] - t.ct_theory_mean.iloc[0]) > 20  # and is biased
    assert t.loc["ti-casadi", "ct_rms"] < theory_rms  # TI: at the paper's level (0.383) or better
    # ... while the tensor itself is far from the truth: C_T constancy is not accuracy.
    assert t.loc["ti-casadi", "tensor_rmse"] > 10 * t.tensor_rmse_true_params.iloc[0]


def test_ti_scipy_and_ti_casadi_agree_where_both_converge(dipole):
    # Random attitudes: a well-conditioned TI problem; both solvers must reach the same minimum.
    scn = dipole.model_copy(update={"motion": RandomMotion(protocol="random", samples=1080)})
    t = runner.run(scn, seeds=1, estimators=SPECS[1:]).trials.set_index("estimator")
    assert (t.status == "converged").all()
    for col in ("err_T13", "err_T24"):
        assert t.loc["ti-scipy", col] == pytest.approx(t.loc["ti-casadi", col], rel=1e-4, abs=1e-7)
    for col in ("err_E13", "err_E24", "tensor_rmse", "ct_rms"):
        assert t.loc["ti-scipy", col] == pytest.approx(t.loc["ti-casadi", col], rel=1e-4, abs=1e-4)


class Exploding(Estimator):
    name = "exploding"

    def __init__(self):
        pass

    def _fit(self, data, d13, d24):
        raise RuntimeError("boom")


def test_a_failing_estimator_gets_a_row_and_the_run_goes_on(geomagnetic):
    specs = parse_estimator_list(f"{__name__}:Exploding,vmf")
    t = runner.run(geomagnetic, seeds=2, estimators=specs).trials
    bad = t[t.estimator.str.endswith("Exploding")]
    assert len(bad) == 2 and (bad.status == "failed").all() and bad.message.str.contains("boom").all()
    assert (t[t.estimator == "vmf"].status == "converged").all()


def test_plugin_from_the_command_line_and_outputs(tmp_path, capsys):
    rc = main(["run", str(SCENARIOS / "geomagnetic.yaml"), "--seeds", "2", "--quiet", "--out", str(tmp_path),
               "--estimators", "vmf,examples.my_estimator:RobustVMF"])
    assert rc == 0
    d = tmp_path / "geomagnetic"
    t = pd.read_csv(d / "trials.csv")
    assert set(registry.names()) <= set(t.columns) and len(t) == 4
    plug = t[t.estimator == "examples.my_estimator:RobustVMF"]
    assert (plug.status == "converged").all() and (plug.err_T13 < 1e-4).all()
    est = read_estimates(d / "estimates.json")
    assert {"estimator", "seed", "params"} <= set(est[0]) and np.array(est[0]["params"]["T13"]).shape == (3, 3)
    assert "fit_s" not in (d / "tables.md").read_text()


def test_plugin_from_a_scenario_file(tmp_path):
    raw = with_changes(SCENARIOS / "geomagnetic.yaml", estimators=[
        {"use": "examples.my_estimator:RobustVMF", "options": {"loss": "huber"}}])
    p = tmp_path / "s.yaml"
    import yaml

    p.write_text(yaml.safe_dump(raw))
    t = runner.run(scenario.load(p), seeds=1).trials
    assert t.estimator.tolist() == ["examples.my_estimator:RobustVMF[loss=huber]"] and t.status[0] == "converged"


def test_accuracy_is_deterministic_across_runs_and_processes(geomagnetic):
    specs = SPECS[:2]
    a = runner.run(geomagnetic, seeds=2, estimators=specs).trials
    b = runner.run(geomagnetic, seeds=2, estimators=specs, jobs=2).trials
    cols = registry.names("array", "metric") + ["seed", "estimator", "status"]
    pd.testing.assert_frame_equal(a[cols], b[cols])


class OneBLASThread(Estimator):
    """VMF that refuses to run unless its process was started with one BLAS thread."""

    name = "one-blas-thread"
    assumes_uniform_field = True

    def __init__(self):
        pass

    def _fit(self, data, d13, d24):
        import os

        from magbench.estimators.vmf import VMF

        if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
            raise RuntimeError(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')!r} in the worker")
        return VMF().fit(data)


def test_worker_processes_start_with_one_blas_thread(geomagnetic):
    """The pool starts its workers at the first submit: the one-thread environment must still be
    in place then (it was not, and two 2-thread BLAS pools made ml-joint 5x slower)."""
    specs = parse_estimator_list(f"{__name__}:OneBLASThread")
    t = runner.run(geomagnetic, seeds=2, estimators=specs, jobs=2).trials
    assert t.status.tolist() == ["converged", "converged"], t.message.tolist()


def test_recorded_scenario_gives_the_same_estimates_as_in_memory(tmp_path, dipole):
    from magbench.io.data import write_recorded

    write_recorded(simulate(dipole, dipole.seed), tmp_path)
    raw = with_changes(SCENARIOS / "dipole.yaml",
                       motion={"protocol": "recorded", "path": "data.csv", "truth": "truth.json"})
    import yaml

    (tmp_path / "r.yaml").write_text(yaml.safe_dump(raw))
    specs = parse_estimator_list("vmf,ti-casadi")
    mem = runner.run(dipole, seeds=1, estimators=specs).trials
    rec = runner.run(scenario.load(tmp_path / "r.yaml"), seeds=1, estimators=specs).trials
    cols = registry.names("array", "metric")
    np.testing.assert_allclose(rec[cols].to_numpy(float), mem[cols].to_numpy(float), rtol=1e-9)


class ReturnsNaN(Estimator):
    name = "returns-nan"

    def __init__(self):
        pass

    def _fit(self, data, d13, d24):
        from magbench.estimators.base import CalibrationResult
        from magbench.models.tensor import RelativeCalibration

        cal = RelativeCalibration(np.full((3, 3), np.nan), np.zeros(3), np.eye(3), np.zeros(3))
        return CalibrationResult(self.name, cal, True, "converged", "claims success")


def test_non_finite_and_not_converged_results_are_marked_not_averaged(geomagnetic):
    specs = parse_estimator_list(f"{__name__}:ReturnsNaN,ti-casadi[max_iter=1],vmf")
    res = runner.run(geomagnetic, seeds=2, estimators=specs)
    t = res.trials.set_index("estimator")
    nan_rows = t.loc[f"{__name__}:ReturnsNaN"]
    assert (nan_rows.status == "failed").all() and nan_rows.message.str.contains("non-finite").all()
    assert nan_rows.tensor_rmse.isna().all()
    stopped = t.loc["ti-casadi[max_iter=1]"]
    assert (stopped.status == "not_converged").all()
    from magbench.report.document import render

    tables, _ = render(res, 2)
    rows = [line for line in tables.splitlines() if line.startswith(f"| {__name__}:ReturnsNaN")]
    assert rows[0] == f"| {__name__}:ReturnsNaN | — | — |"  # C_T table: no number averaged in
    assert rows[1].startswith(f"| {__name__}:ReturnsNaN | 0/2 | — |")  # error table: counted
    assert "ti-casadi[max_iter=1], seed 1: not_converged" in tables
