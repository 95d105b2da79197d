"""Nothing lost when a run is killed; identical seeds give identical numbers; bad motion warns."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from magbench.analysis import registry
from magbench.bench import runner
from magbench.bench.testing import SCENARIOS
from magbench.io.estimator_spec import parse_estimator_list
from magbench.io.schema import AxisTurnsMotion, RandomMotion

ACC = registry.names("array", "metric") + ["estimator", "seed", "status"]


def magbench(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "magbench.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def wait_for_lines(path: Path, n: int, timeout_s: float = 120) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if path.exists() and len(path.read_text().splitlines()) >= n:
            return len(path.read_text().splitlines())
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {n} lines in {timeout_s} s")


def _children(pid: int) -> list[int]:
    """PIDs of the child processes of pid (Linux /proc; empty elsewhere)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def _wait_gone(pids: list[int], timeout_s: float) -> None:
    t0 = time.monotonic()
    alive = pids
    while time.monotonic() - t0 < timeout_s:
        alive = [p for p in alive if Path(f"/proc/{p}").exists()
                 and Path(f"/proc/{p}/stat").read_text().split()[2] != "Z"]
        if not alive:
            return
        time.sleep(0.1)
    raise AssertionError(f"processes {alive} still running {timeout_s} s after their parent was killed")


@pytest.mark.parametrize("sig, jobs", [(signal.SIGKILL, "0"), (signal.SIGINT, "0"), (signal.SIGINT, "1")],
                         ids=["SIGKILL-processes", "SIGINT-processes", "SIGINT-serial"])
def test_a_killed_run_keeps_old_outputs_and_the_next_run_resumes(tmp_path, sig, jobs):
    scn = SCENARIOS / "geomagnetic.yaml"
    # ti-newton: the fastest TI (a kill and resume test, not a solver test)
    common = ["--estimators", "vmf,ti-newton", "--out", tmp_path, "--quiet", "--jobs", jobs]
    first = magbench("run", scn, "--seeds", 2, *common)
    assert first.wait(timeout=120) == 0
    out = tmp_path / "geomagnetic"
    before = {f: (out / f).read_bytes() for f in ("trials.csv", "tables.md", "estimates.json")}

    proc = magbench("run", scn, "--seeds", 60, *common)
    journal = out / "journal.jsonl"
    lines = wait_for_lines(journal, 4)  # 2 from the first run + at least 2 new trials
    workers = _children(proc.pid)
    proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    if jobs != "1" and sys.platform.startswith("linux"):
        assert workers, "expected worker processes"
        _wait_gone(workers, timeout_s=10)  # a killed parent leaves no worker behind
    assert rc == (130 if sig == signal.SIGINT else -signal.SIGKILL)
    if sig == signal.SIGINT:
        assert "run the same command again to resume" in proc.stderr.read()
    for f, content in before.items():  # the previous complete outputs are intact
        assert (out / f).read_bytes() == content
    done = len(journal.read_text().splitlines())
    assert done >= lines - 1 and done < 62

    again = magbench("run", scn, "--seeds", 60, *common)
    assert again.wait(timeout=300) == 0
    err = again.stderr.read()
    resumed = int(err.split("resumed ")[1].split(" trial")[0])
    assert resumed >= 2  # seeds 1, 2 of the first run at least: same key
    t = pd.read_csv(out / "trials.csv")
    assert len(t) == 120 and sorted(t.seed.unique()) == list(range(1, 61))

    fresh = magbench("run", scn, "--seeds", 60, *common, "--force")
    assert fresh.wait(timeout=300) == 0
    pd.testing.assert_frame_equal(t[ACC], pd.read_csv(out / "trials.csv")[ACC])


def test_identical_seeds_give_bit_identical_accuracy_columns_on_every_executor(geomagnetic):
    pytest.importorskip("dask.distributed")
    specs = parse_estimator_list("vmf,ti-scipy,ti-casadi")
    outs = {}
    for name, kw in (("serial", {}), ("serial again", {}), ("processes", {"jobs": 2}),
                     ("dask LocalCluster", {"jobs": 2, "dask": "local"})):
        res = runner.run(geomagnetic, seeds=5, estimators=specs, **kw)
        outs[name] = res.trials[ACC].to_csv(index=False, float_format="%.17g")
    assert len(set(outs.values())) == 1, [k for k, v in outs.items() if v != outs["serial"]]


def test_single_axis_motion_warns_that_parameters_are_not_identifiable(dipole):
    one_axis = AxisTurnsMotion(protocol="axis-turns", axes=["-x"], samples_per_turn=360)
    scn = dipole.model_copy(update={"motion": one_axis})
    with pytest.warns(UserWarning, match="not identifiable from this motion"):
        t = runner.run(scn, seeds=1, estimators=parse_estimator_list("vmf,ti-newton")).trials
    assert (t.jac_rank < t.n_free).all() and t.message.str.contains("NOT IDENTIFIABLE").all()
    # The paper's three turns identify every free parameter (if weakly: see results/README.md).
    t3 = runner.run(dipole, seeds=1, estimators=parse_estimator_list("vmf,ti-newton")).trials
    assert (t3.jac_rank == t3.n_free).all()


def test_too_few_samples_is_a_failed_row_with_a_warning(dipole):
    scn = dipole.model_copy(update={"motion": RandomMotion(protocol="random", samples=20)})
    with pytest.warns(UserWarning, match="needs more samples than its 25 unknowns"):
        t = runner.run(scn, seeds=1, estimators=parse_estimator_list("vmf,ti-casadi")).trials.set_index("estimator")
    assert t.loc["ti-casadi", "status"] == "failed" and t.loc["vmf", "status"] == "converged"
