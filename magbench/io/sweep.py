"""A scenario's sweep: one sub-scenario per point of the cross product of `sweep:`'s values.

A point is the scenario's mapping with the swept key paths set (``field.sources.0.moment_scale``),
validated like a file of its own and named ``<file> [sweep key=value, ...]`` in messages.
"""

import copy
import itertools
from pathlib import Path

from ..errors import ScenarioError
from .schema import Scenario
from .validation_errors import validated


def _set_path(raw: dict, path: str, value) -> None:
    """raw['field']['sources'][0]['moment_scale'] = value for 'field.sources.0.moment_scale'."""
    node = raw
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value


def _points(raw: dict, sweep, file: str):
    """The cross product of a sweep [(path, values)]: ({path: value}, a copy of raw with them set)."""
    sweep = list(sweep)
    for combo in itertools.product(*(values for _, values in sweep)):
        point, values = copy.deepcopy(raw), {}
        for (path, _), v in zip(sweep, combo, strict=True):
            try:
                _set_path(point, path, v)
            except (KeyError, IndexError, ValueError, TypeError):
                raise ScenarioError(f"{file}: sweep.{path}: '{path}' is not a key path into this scenario (e.g. "
                                    "field.sources.0.moment_scale)") from None
            values[path] = v
        yield values, point


def sweep_points(scn: Scenario) -> list[tuple[dict, Scenario]]:
    """The cross product of a scenario's sweep: [({path: value}, Scenario)], each validated.

    Raises ScenarioError naming the first path that leads nowhere or the first invalid point.
    """
    file = str(scn.source_file) if scn.source_file else "<scenario>"
    return points_of(scn, file, scn.source_file.parent if scn.source_file else None)


def points_of(scn: Scenario, file: str, base: Path | None) -> list[tuple[dict, Scenario]]:
    """sweep_points, the points named after `file` and their data paths relative to `base`."""
    if not scn.sweep:
        return [({}, scn)]
    points = []
    for values, raw in _points(scn.raw, scn.sweep, file):
        where = ", ".join(f"{k}={v}" for k, v in values.items())
        points.append((values, validated(raw, f"{file} [sweep {where}]", base)))
    return points
