import time

import pytest

from magbench.bench.testing import SCENARIOS
from magbench.io import scenario
from magbench.sim.simulate import simulate

from . import reference

ROW_REPEATS = 5  # matmuls of the reference measured before each row
_REFERENCE: list[dict] = []  # reference.measure() at the start and the end of the session


@pytest.fixture(scope="session", autouse=True)
def reference_computation():
    """The reference computation (benchmarks/reference.py), timed before the first benchmark and
    after the last, in this process; written to the JSON's machine_info['reference'] and, per
    row, extra_info['reference_matmul_s'] (the start's), so report.py can give ratios."""
    _REFERENCE.append(reference.measure())
    yield _REFERENCE[0]
    _REFERENCE.append(reference.measure())


@pytest.fixture(autouse=True)
def _reference_in_row(request, reference_computation):
    """Each benchmark row carries a reference time measured just before it (s; 5 matmuls, ~0.1 s):
    on a shared machine the load moves during a session, and a neighbour in time cancels more of
    it than the session's median (report.py uses the row's own when present)."""
    if "benchmark" in request.fixturenames:
        row = reference.measure(repeats=ROW_REPEATS)
        request.getfixturevalue("benchmark").extra_info.update(
            reference_matmul_s=row["matmul_500_s"], reference_sum_s=row["sum_1e6_s"])


def pytest_benchmark_update_machine_info(config, machine_info):
    """machine_info['reference']: the reference computation of this session (medians over its
    start and end measurements) and the BLAS thread count."""
    if _REFERENCE:
        machine_info["reference"] = reference.combine(*_REFERENCE)


ROUND_BUDGET_S = 0.5  # timed work per row of a fast fit (s): ~300 rounds of a 1.7 ms fit
MIN_ROUNDS, MAX_ROUNDS = 10, 300


def rounds_for(f, *args) -> int:
    """Rounds for a row: enough calls of f(*args) to fill ROUND_BUDGET_S (one call timed
    here, after the build), between MIN_ROUNDS and MAX_ROUNDS. Ten rounds of a 2 ms fit gave
    medians 1.7 to 2.6 ms within one hour on this shared machine; a few hundred average over
    its bursts."""
    t = time.perf_counter()
    f(*args)
    return int(min(max(ROUND_BUDGET_S / max(time.perf_counter() - t, 1e-9), MIN_ROUNDS), MAX_ROUNDS))


@pytest.fixture(scope="session")
def dipole_data():
    """dipole.yaml, seed 1: the paper's protocol, N = 1080."""
    return simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)


def random_data(n: int, seed: int = 1):
    """The paper's field and errors under n random attitudes."""
    from magbench.io.schema import RandomMotion

    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    return simulate(scn.model_copy(update={"motion": RandomMotion(protocol="random", samples=n)}), seed)
