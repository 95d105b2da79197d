"""Error budget (paper section 1): each term alone, and the paper's x-axis example."""

import numpy as np
import pytest

from magbench.analysis import budget
from magbench.bench.testing import SCENARIOS
from magbench.cli import main


def test_terms_alone_at_max_match_eq10():
    B = budget.PAPER_FIELD_NT
    assert np.allclose(budget.field_error("offset", 5.0, B), 5.0)  # b alone: +5 nT on each axis
    assert np.allclose(budget.field_error("hard_iron", 15.0, B), 15.0)
    assert np.allclose(budget.field_error("scale", 0.5, B), 0.005 * B)


def test_paper_section1_misalignment_dominates():
    p = budget.paper_section1()
    # Some sign choice of Table 1's maxima comes within 0.11 nT of the paper's 54.471 nT
    # (measured 54.364); the paper's misalignment share is 97.03 %, ours under that choice 97.1 %.
    assert abs(p["sensor_near"] - 54.471) < 0.2
    assert p["share_near"] == pytest.approx(0.9703, abs=0.005)
    assert min(p["share_plus"], p["share_worst"], p["share_near"]) > 0.85


def test_budget_command_on_the_paper_scenario(tmp_path, capsys):
    assert main(["budget", str(SCENARIOS / "dipole.yaml"), "--draws", "5", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "dipole" / "budget.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| misalignment | [-2, 2] deg"))
    share = float(row.rstrip(" |").split("|")[-1].strip().rstrip("%"))
    assert share > 80  # misalignment dominates the array's raw tensor error too (measured 95.7 %)
    assert (tmp_path / "dipole" / "budget.png").stat().st_size > 10_000
