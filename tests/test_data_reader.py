"""data.csv: the fast reader (pandas' C parser) gives the row-by-row reader's numbers, bit for bit."""

import numpy as np

from magbench.bench.testing import SCENARIOS
from magbench.io import scenario
from magbench.io.data import read_recorded, write_recorded
from magbench.sim.simulate import simulate


def test_fast_reader_is_bit_identical_to_the_row_by_row_reader(tmp_path):
    scn = scenario.load(SCENARIOS / "dipole.yaml")
    data = simulate(scn, 1)
    csv_path, truth_path = write_recorded(data, tmp_path)
    fast = read_recorded(csv_path, data.positions, truth_path)
    # A blank line is not "clean": the same file then goes through the row-by-row reader.
    slow_path = tmp_path / "slow.csv"
    text = csv_path.read_text().splitlines()
    slow_path.write_text("\n".join(text[:2] + [""] + text[2:]) + "\n")
    slow = read_recorded(slow_path, data.positions, truth_path)
    assert fast.n_samples == slow.n_samples == data.n_samples
    for a, b in ((fast.t, slow.t), (fast.measurements, slow.measurements), (fast.scalar, slow.scalar),
                 (fast.attitudes.as_quat(), slow.attitudes.as_quat())):
        assert np.array_equal(a, b)
    assert np.array_equal(fast.measurements, data.measurements)  # %.17g round trip: exact
