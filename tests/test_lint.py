"""ruff with the rules stated in pyproject.toml ([tool.ruff.lint]: pycodestyle, pyflakes, bugbear,
blind except, tryceratops, import order) finds nothing in the checkout (issue 28 item 7)."""

import subprocess
import sys
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing_with_the_stated_rules():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", "."],
                          cwd=CHECKOUT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
