"""Reading a 10^6-row data.csv: magbench's reader against plain pandas.read_csv, one process.

The file has the recorded format's columns (t, m1_x ... m4_z in nT, qw ... qz, scalar) with
17-digit numbers, as `magbench simulate` writes them. Target: <= 3 s and <= 2x pandas.read_csv.
"""

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from magbench.io.data import column_names, read_recorded
from magbench.models.geometry import cross_positions

N = 1_000_000


@pytest.fixture(scope="module")
def big_csv(tmp_path_factory):
    rng = np.random.default_rng(0)
    t = np.arange(N) * 0.01
    m = 5e4 * rng.standard_normal((N, 12))
    q = Rotation.random(N, random_state=1).as_quat(scalar_first=True)
    s = np.full((N, 1), 55000.0) + rng.standard_normal((N, 1))
    path = tmp_path_factory.mktemp("io") / "data.csv"
    frame = pd.DataFrame(np.hstack([t[:, None], m, q, s]), columns=column_names(4, True, True))
    frame.to_csv(path, index=False, float_format="%.17g")
    return path


@pytest.mark.parametrize("reader", ["magbench.read_recorded", "pandas.read_csv"])
def test_read_1e6_rows(benchmark, big_csv, reader):
    benchmark.group = "data.csv, 10^6 rows"
    benchmark.extra_info["label"] = reader
    if reader == "pandas.read_csv":
        benchmark.pedantic(pd.read_csv, args=(big_csv,), rounds=3, iterations=1)
    else:
        positions = cross_positions(0.5)
        data = benchmark.pedantic(read_recorded, args=(big_csv, positions), rounds=3, iterations=1)
        assert data.n_samples == N
