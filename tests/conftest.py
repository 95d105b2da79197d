import pytest

from magbench import scenario
from magbench.testing import SCENARIOS


@pytest.fixture(scope="session")
def dipole():
    return scenario.load(SCENARIOS / "dipole.yaml")


@pytest.fixture(scope="session")
def geomagnetic():
    return scenario.load(SCENARIOS / "geomagnetic.yaml")
