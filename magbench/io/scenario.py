"""Scenario files: load a YAML file, check every key, return the validated `Scenario`.

This is the one place where scenario input is read. The schema is io.schema (frozen pydantic
models, which the rest of magbench reads directly); every problem raises `ScenarioError` with a
one-line message naming the file and the key path (e.g. ``dipole.yaml: array.baseline: must be
> 0 m, got -0.5``; worded by io.validation_errors). Every point of a sweep is checked on load.
The keys are documented in ``scenarios/README.md``.
"""

from pathlib import Path

import yaml

from ..errors import ScenarioError
from .schema import Scenario
from .sweep import points_of
from .validation_errors import validated


def from_dict(raw: dict, *, file: str = "<scenario>", base: Path | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML), and every point of its sweep.

    `file` names it in messages; `base` resolves relative data paths (default the cwd).
    """
    if not isinstance(raw, dict):
        raise ScenarioError(f"{file}: a scenario must be a YAML mapping at the top level")
    scn = validated(raw, file, base)
    points_of(scn, file, base)  # every path leads into the scenario and every point is valid
    return scn


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file. Raises ScenarioError with a one-line message."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{where}: YAML syntax error: {problem}") from None
    if raw is None:
        raise ScenarioError(f"{path}: the scenario file is empty")
    return from_dict(raw, file=str(path), base=path.parent)
