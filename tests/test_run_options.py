"""Run options are passed, not process state: data directory, debug, plug-in path, stop, warnings."""

import os
import pickle
import sys
import warnings
from pathlib import Path

import pytest

from magbench.bench import runner
from magbench.bench.options import RunOptions
from magbench.bench.testing import SCENARIOS
from magbench.bench.trial import failed_fields
from magbench.cli import magbench_warnings, main
from magbench.errors import DataFileError, MagbenchInputError
from magbench.estimators import resolve
from magbench.io import scenario
from magbench.io.estimator_spec import parse_estimator_list
from magbench.sim.simulate import simulate

BAD_INPUTS = Path(__file__).parent / "bad_inputs"  # holds broad/not_matlab.txt


@pytest.fixture
def no_data_env(monkeypatch):
    monkeypatch.delenv("MAGBENCH_DATA", raising=False)
    monkeypatch.delenv("MAGBENCH_DEBUG", raising=False)


def test_a_data_dir_passed_explicitly_is_used_without_touching_the_environment(no_data_env):
    scn = scenario.load(BAD_INPUTS / "recording_not_mat.yaml")
    with pytest.raises(DataFileError, match="is a real recording: set MAGBENCH_DATA"):
        simulate(scn, 0)  # no data directory given: none is read from anywhere
    with pytest.raises(DataFileError, match="not_matlab.txt: not a readable MATLAB file"):
        simulate(scn, 0, BAD_INPUTS)  # found there (and it is not a .mat)
    assert "MAGBENCH_DATA" not in os.environ


def test_the_data_dir_option_reaches_the_trials_and_leaves_the_environment_alone(no_data_env, tmp_path, capsys):
    args = ["run", str(BAD_INPUTS / "recording_not_mat.yaml"), "--quiet", "--out", str(tmp_path), "--jobs", "1"]
    assert main([*args, "--data-dir", str(BAD_INPUTS)]) == 2
    assert "not_matlab.txt: not a readable MATLAB file" in capsys.readouterr().err
    assert "MAGBENCH_DATA" not in os.environ
    # The next command in the same process has no data directory: nothing leaked from the first.
    assert main(args) == 2
    assert "set MAGBENCH_DATA (or --data-dir)" in capsys.readouterr().err


def test_from_env_reads_the_documented_defaults_once_and_given_values_win(monkeypatch, tmp_path):
    monkeypatch.setenv("MAGBENCH_DATA", str(tmp_path))
    monkeypatch.setenv("MAGBENCH_DEBUG", "1")
    opts = RunOptions.from_env()
    assert opts.data_dir == tmp_path and opts.debug
    monkeypatch.setenv("MAGBENCH_DATA", "/elsewhere")  # read once: a made RunOptions does not change
    assert opts.data_dir == tmp_path
    assert RunOptions.from_env(data_dir=BAD_INPUTS, debug=False).data_dir == BAD_INPUTS


def test_the_warning_format_is_restored_after_a_command(tmp_path):
    before = warnings.formatwarning
    with magbench_warnings():
        assert warnings.formatwarning("x", UserWarning, "f.py", 1) == "magbench: warning: x\n"
    assert warnings.formatwarning is before
    rc = main(["run", str(SCENARIOS / "geomagnetic.yaml"), "--seeds", "1", "--estimators", "vmf", "--quiet",
               "--jobs", "1", "--out", str(tmp_path)])
    assert rc == 0 and warnings.formatwarning is before


def test_a_plugin_is_found_on_the_path_given_and_sys_path_is_left_as_it_was(tmp_path):
    for folder, module in (("a", "plugin_in_a"), ("b", "plugin_in_b")):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / f"{module}.py").write_text(
            "from magbench.estimators.vmf import VMF\n\n\nclass Mine(VMF):\n    name = 'mine'\n")
    path_before = list(sys.path)
    assert resolve("plugin_in_a:Mine", plugin_path=[tmp_path / "a"]).__name__ == "Mine"
    assert sys.path == path_before
    # A second resolve with another path does not see the first one's folder, nor the first the second's.
    with pytest.raises(MagbenchInputError, match="cannot import 'plugin_in_b'"):
        resolve("plugin_in_b:Mine", plugin_path=[tmp_path / "a"])
    assert resolve("plugin_in_b:Mine", plugin_path=[tmp_path / "b"]).__name__ == "Mine"
    assert sys.path == path_before


def test_a_stop_requested_for_one_run_does_not_stop_another(geomagnetic):
    specs = parse_estimator_list("vmf")
    stopped = RunOptions()
    stopped.request_stop()
    with pytest.raises(KeyboardInterrupt):
        runner.run(geomagnetic, seeds=2, estimators=specs, options=stopped)
    assert len(runner.run(geomagnetic, seeds=2, estimators=specs, options=RunOptions()).trials) == 2
    assert stopped.stop.is_set()  # it stays requested for its own run only


def _boom():
    raise RuntimeError("boom")


def test_debug_prints_a_failed_estimators_traceback_only_when_asked(capsys):
    try:
        _boom()
    except RuntimeError as exc:
        quiet, loud = failed_fields(exc, "here"), failed_fields(exc, "here", debug=True)
    assert quiet == loud and quiet["message"] == "RuntimeError: boom"
    err = capsys.readouterr().err
    assert err.count("Traceback (most recent call last)") == 1 and "boom" in err


def test_options_sent_to_a_worker_keep_their_values_and_get_their_own_stop():
    opts = RunOptions(data_dir=BAD_INPUTS, debug=True, plugin_path=(Path("/p"),))
    opts.request_stop()
    copy = pickle.loads(pickle.dumps(opts))
    assert (copy.data_dir, copy.debug, copy.plugin_path) == (BAD_INPUTS, True, (Path("/p"),))
    assert not copy.stop.is_set() and copy.stop is not opts.stop
