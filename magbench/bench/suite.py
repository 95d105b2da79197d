"""The standard suite: the scenario files that make up "the benchmark", each with its seeds.

A suite file is YAML with one top-level key, `suite:`, a list of `{file: SCENARIO.yaml,
seeds: N}` (file relative to the suite file; seeds: how many trials are reported, default the
scenario's `trials`). `magbench run SUITE.yaml` runs every entry and `magbench compare` puts a
new estimator beside the built-ins on each. Bad entries give one-line errors naming the file
and the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ..errors import ScenarioError
from ..io.scenario import load
from ..io.schema import Scenario
from .locations import SUITE

DEFAULT = SUITE
ENTRY_KEYS = ("file", "seeds")


@dataclass(frozen=True)
class Entry:
    path: Path  # the scenario file
    scenario: Scenario
    seeds: int  # trials reported: seeds scenario.seed ... scenario.seed + seeds - 1


def _read(path: Path):
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        raise ScenarioError(f"{where}: YAML syntax error: {getattr(exc, 'problem', None) or exc}") from None


def is_suite(path: str | Path) -> bool:
    """True when the YAML file is a suite (a mapping with the top-level key `suite`)."""
    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return False  # scenario.load reports what is wrong with it
    return isinstance(raw, dict) and "suite" in raw


def load_suite(path: str | Path) -> list[Entry]:
    """Read and validate a suite file: every scenario loaded, names unique."""
    path = Path(path)
    raw = _read(path)
    if not isinstance(raw, dict) or "suite" not in raw:
        raise ScenarioError(f"{path}: suite: missing (a suite file is a mapping with the key 'suite')")
    extra = [k for k in raw if k != "suite"]
    if extra:
        raise ScenarioError(f"{path}: {extra[0]}: unknown key (a suite file has only 'suite')")
    items = raw["suite"]
    if not isinstance(items, list) or not items:
        raise ScenarioError(f"{path}: suite: must be a non-empty list of {{file: SCENARIO.yaml, seeds: N}}")
    entries, names = [], {}
    for i, item in enumerate(items):
        key = f"suite[{i}]"
        if isinstance(item, str):
            item = {"file": item}
        if not isinstance(item, dict):
            raise ScenarioError(f"{path}: {key}: must be a mapping {{file: SCENARIO.yaml, seeds: N}}, got {item!r}")
        for k in item:
            if k not in ENTRY_KEYS:
                raise ScenarioError(f"{path}: {key}.{k}: unknown key (allowed: {', '.join(ENTRY_KEYS)})")
        if not isinstance(item.get("file"), str):
            raise ScenarioError(f"{path}: {key}.file: must be the path of a scenario YAML file, "
                                f"got {item.get('file')!r}")
        file = Path(item["file"]) if Path(item["file"]).is_absolute() else path.parent / item["file"]
        if not file.is_file():
            raise ScenarioError(f"{path}: {key}.file: {file} not found")
        scn = load(file)
        seeds = item.get("seeds", scn.trials)
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise ScenarioError(f"{path}: {key}.seeds: must be an integer >= 1, got {seeds!r}")
        folds = max(scn.recording.holdout_every, 1) if scn.recording is not None else seeds
        if seeds > folds:
            raise ScenarioError(f"{path}: {key}.seeds: {file.name} is a recording with {folds} hold-out fold(s) "
                                f"(recording.holdout_every), got seeds: {seeds}")
        if scn.name in names:
            raise ScenarioError(f"{path}: {key}.file: scenario '{scn.name}' is already {names[scn.name]} "
                                "(results are written per scenario name)")
        names[scn.name] = key
        entries.append(Entry(file, scn, seeds))
    return entries
