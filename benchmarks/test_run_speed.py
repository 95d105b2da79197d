"""The whole default job, timed: `magbench run scenarios/dipole.yaml` (20 seeds, the CRLB per
seed) in a fresh process with two workers, as a user runs it (imports, simulation, every fit,
the tables). Issue 30's target: <= 15 s on 2 cores with the 8 estimators dipole.yaml ran when
the issue was filed (ISSUE30_ESTIMATORS); the scenario's own, longer list is a second row.
extra_info: the workers' CPU time (s, getrusage of the children) and the --jobs used.
"""

import resource
import subprocess
import sys

import pytest

from magbench.bench.testing import SCENARIOS

ISSUE30_ESTIMATORS = "vmf,ti-scipy,ti-casadi,ti-newton,ti-sym,ti-full,ml-joint,ml-joint[start=readings]"
CLI = "import sys; from magbench.cli import main; sys.exit(main())"  # the `magbench` console script
JOBS = 2  # the machine's cores (issue 30: "on 2 cores")


@pytest.mark.parametrize("which", ["issue 30's 8 estimators", "dipole.yaml's own list"])
def test_run_dipole(benchmark, tmp_path, which):
    cmd = [sys.executable, "-c", CLI, "run", str(SCENARIOS / "dipole.yaml"), "--jobs", str(JOBS), "--force", "--quiet",
           "--out", str(tmp_path)]
    if which.startswith("issue"):
        cmd += ["--estimators", ISSUE30_ESTIMATORS]
    cpu = []

    def run():
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cmd, check=True, capture_output=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)

    benchmark.group = "magbench run dipole.yaml"
    benchmark.extra_info.update(label=f"magbench run dipole.yaml ({which})", jobs=JOBS)
    benchmark.pedantic(run, rounds=3, iterations=1)
    benchmark.extra_info["cpu_s"] = sorted(cpu)[len(cpu) // 2]
