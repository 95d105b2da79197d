import pytest

from magbench.bench.testing import SCENARIOS
from magbench.io import scenario
from magbench.sim.simulate import simulate


@pytest.fixture(scope="session")
def dipole_data():
    """dipole.yaml, seed 1: the paper's protocol, N = 1080."""
    return simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)


def random_data(n: int, seed: int = 1):
    """The paper's field and errors under n random attitudes."""
    from magbench.io.schema import RandomMotion

    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    return simulate(scn.model_copy(update={"motion": RandomMotion(protocol="random", samples=n)}), seed)
