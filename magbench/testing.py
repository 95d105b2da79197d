"""Re-export of the conformance checks (README: `magbench.testing.check_estimator`); the code
lives in magbench/bench/testing.py."""

from .bench.testing import SCENARIOS, check_estimator

__all__ = ["SCENARIOS", "check_estimator"]
