import pytest

from magbench.bench.testing import SCENARIOS
from magbench.io import scenario


@pytest.fixture(scope="session")
def dipole():
    return scenario.load(SCENARIOS / "dipole.yaml")


@pytest.fixture(scope="session")
def geomagnetic():
    return scenario.load(SCENARIOS / "geomagnetic.yaml")


@pytest.fixture(scope="session")
def real_data():
    """The folder of real recordings (MAGBENCH_DATA, else ../shared/data beside the repo).

    Without it the test is skipped with the reason, as in a user's fresh clone; under
    MAGBENCH_REQUIRE_DATA=1 (set by .ci/run) it fails instead, so CI always reads real data.
    """
    import os
    from pathlib import Path

    from magbench.bench.testing import ROOT
    from magbench.io.recordings import DATA_ENV, DOWNLOAD, REQUIRE_ENV

    folder = Path(os.environ.get(DATA_ENV) or ROOT.parent / "shared" / "data")
    need = ["broad/01_undisturbed_slow_rotation_A.mat", "broad/06_undisturbed_fast_rotation_A.mat",
            "broad/28_disturbed_stationary_magnet_A.mat", "broad/32_disturbed_attached_magnet_1cm.mat",
            "broad/33_disturbed_attached_magnet_2cm.mat", "magnav/test_data_TL.mat"]
    missing = [f for f in need if not (folder / f).is_file()]
    if missing:
        why = (f"real recordings not found in {folder} ({', '.join(missing)}); set {DATA_ENV}; download: "
               + "; ".join(DOWNLOAD.values()))
        if os.environ.get(REQUIRE_ENV) == "1":
            pytest.fail(f"{REQUIRE_ENV}=1 and {why}")
        pytest.skip(why)
    old = os.environ.get(DATA_ENV)
    os.environ[DATA_ENV] = str(folder.resolve())
    yield folder
    if old is None:
        os.environ.pop(DATA_ENV, None)
    else:
        os.environ[DATA_ENV] = old
