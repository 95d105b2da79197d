"""The estimator list of the CLI and of a scenario's `estimators:` key.

'vmf,ti-scipy[jac=2-point],pkg.mod:Class[opt=1]' -> EstimatorSpecs; a bad list raises
`ScenarioError` with one line naming where it came from (the option or the file and key).
"""

from dataclasses import dataclass, field
from typing import Any

import yaml

from ..errors import ScenarioError


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator to run: a registered name or a plug-in 'package.module:Class'."""

    name: str
    options: dict[str, Any] = field(default_factory=dict)
    where: str = ""  # for error messages: 'file: estimators[2]'



def _scalar(text: str):
    """'3' -> 3, '1e-9' -> 1e-9 (YAML 1.1 would keep it a string), 'true' -> True, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    value = yaml.safe_load(text) if text else ""
    return value if isinstance(value, (bool, str)) or value is None else text


def parse_estimator_list(text: str, where: str = "--estimators") -> tuple[EstimatorSpec, ...]:
    """Parse 'vmf,ti-scipy[jac=2-point],pkg.mod:Class[opt=1]' into EstimatorSpecs.

    Option values are numbers where they parse as such ('tol=1e-9'), booleans, or strings.
    """
    specs, depth, start = [], 0, 0
    parts = []
    for i, ch in enumerate(text + ","):
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    if depth != 0:
        raise ScenarioError(f"{where}: unbalanced brackets in '{text}'")
    parts = [p for p in parts if p]
    for i, part in enumerate(parts):
        name, opts = part, {}
        if "[" in part:
            if not part.endswith("]"):
                raise ScenarioError(f"{where}: '{part}': options go in brackets at the end, name[key=value,...]")
            name, body = part[:-1].split("[", 1)
            for item in filter(None, (s.strip() for s in body.split(","))):
                if "=" not in item:
                    raise ScenarioError(f"{where}: '{part}': option '{item}' is not key=value")
                k, v = item.split("=", 1)
                opts[k.strip()] = _scalar(v.strip())
        index = f"[{i}]" if len(parts) > 1 else ""
        specs.append(EstimatorSpec(name.strip(), opts, f"{where}{index} '{name.strip()}'"))
    if not specs:
        raise ScenarioError(f"{where}: no estimator named")
    return tuple(specs)

