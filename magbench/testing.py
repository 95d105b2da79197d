"""Helpers for tests: the committed scenarios and edited copies of them."""

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def with_changes(scn_path: Path, **changes) -> dict:
    """The YAML mapping of a scenario file with top-level keys replaced."""
    raw = yaml.safe_load(Path(scn_path).read_text())
    raw.update(changes)
    return raw
