"""Peak memory of one fit at large N (random attitudes), for results/performance.md.

    python benchmarks/peak_memory.py ti-casadi:1000000 ml-joint:100000 > /tmp/memory.json

Each case runs in its own process (a fresh peak). Reported per case: the process's peak
resident set (MB; includes the simulation of the data and the imported libraries), the
resident set before the fit, and the peak of the numpy/Python allocations during the fit alone
(tracemalloc, MB; CasADi's own C++ allocations are not traced: the moment form and ml-joint
keep their data in numpy).
"""

import json
import resource
import subprocess
import sys


def one(label: str, n: int) -> dict:
    import tracemalloc

    from benchmarks.conftest import random_data
    from magbench.estimators import make_estimator
    from magbench.io.estimator_spec import parse_estimator_list

    data = random_data(n)
    (spec,) = parse_estimator_list(label)
    est = make_estimator(spec.name, spec.options)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    tracemalloc.start()
    res = est.fit(data)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"label": label, "n": n, "status": res.status,
            "rss_before_fit_mb": rss_before, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "fit_traced_peak_mb": peak / 2**20}


def main(cases: list[str]) -> None:
    out = []
    for case in cases:
        label, n = case.rsplit(":", 1)
        proc = subprocess.run([sys.executable, __file__, "--one", label, n], capture_output=True, text=True, check=True)
        out.append(json.loads(proc.stdout))
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    if sys.argv[1:2] == ["--one"]:
        sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
        print(json.dumps(one(sys.argv[2], int(sys.argv[3]))))
    else:
        main(sys.argv[1:])
