"""Pydantic's validation errors as one line naming the file and the key (the CLI exits 2).

``dipole.yaml: array.baseline: must be > 0 m, got -0.5``: the key path is followed through the
schema's models (io.schema) to word the message in the schema's own terms: its units, its
allowed keys and choices (with a 'did you mean' for a near miss).
"""

import difflib
import types
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, Tag, ValidationError

from ..errors import ScenarioError, show
from .schema import _INPUT, ADAPTER, RecordingScenario, Scenario
from .schema_types import _Bad


def _unwrap(tp, disc=None):
    """A type without Annotated and Optional, and the discriminator key of a tagged union."""
    while True:
        if get_origin(tp) is Annotated:
            tp, *meta = get_args(tp)
            disc = next((m.discriminator for m in meta if getattr(m, "discriminator", None) is not None), disc)
        elif get_origin(tp) in (Union, types.UnionType) and len(members := [
                a for a in get_args(tp) if a is not type(None)]) == 1:
            tp = members[0]
        else:
            return tp, disc


def _members(tp, disc) -> dict:
    """{tag: member} of a tagged union."""
    out = {}
    for a in get_args(tp):
        tag = next((m.tag for m in get_args(a)[1:] if isinstance(m, Tag)), None) if get_origin(a) is Annotated else None
        out[tag if tag is not None else get_args(a.model_fields[disc].annotation)[0]] = a
    return out


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _locate(loc):
    """Follow a pydantic error location through the models.

    Returns the key path as written in messages ('field.sources[0].position': union tags
    dropped), the model that holds the last key, its FieldInfo and the (type, discriminator)
    expected there.
    """
    tp, disc = _unwrap(_INPUT)
    path, parent, info = "", None, None
    for item in loc:
        if disc is not None and item in (members := _members(tp, disc)):
            tp, disc = _unwrap(members[item])
            continue
        if isinstance(item, int):
            path += f"[{item}]"
            tp, disc = _unwrap(get_args(tp)[0]) if get_origin(tp) in (list, tuple) and get_args(tp) else (Any, None)
            continue
        path += f".{item}" if path else str(item)
        parent, info = (tp, tp.model_fields.get(item)) if _is_model(tp) else (None, None)
        tp, disc = _unwrap(info.annotation, info.discriminator) if info else (Any, None)
    return path, parent, info, tp, disc


def _keys(tp, disc) -> list[str]:
    """The keys a mapping of this model (or any member of this union) may have."""
    if disc is not None:
        return list(dict.fromkeys(k for m in _members(tp, disc).values() for k in _keys(*_unwrap(m))))
    return list(tp.model_fields) if _is_model(tp) else []


def _choices(value, choices) -> str:
    if not isinstance(value, str):
        return f"must be a string, got {show(value)}"
    near = difflib.get_close_matches(value, choices, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    return f"must be one of {', '.join(choices)}, got '{value}'{hint}"


_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"), "less_than": ("<", "lt"),
           "less_than_equal": ("<=", "le")}


def _line(file: str, e: dict) -> str:
    """One pydantic error as '<file>: <key.path>: <message>'."""
    kind, value, ctx = e["type"], e.get("input"), e.get("ctx") or {}
    bad = ctx.get("error")
    path, parent, info, tp, disc = _locate([*e["loc"], *(bad.loc if isinstance(bad, _Bad) else ())])
    if kind == "value_error":
        msg = str(bad)
    elif kind == "missing":
        msg = "missing value"
    elif kind == "extra_forbidden":
        allowed = list(parent.model_fields) if parent else []
        if parent is RecordingScenario:
            msg = ("not used with a recording (a real recording has no field, array or motion to simulate; "
                   f"allowed: {', '.join(allowed)})")
        else:
            near = difflib.get_close_matches(path.rsplit(".", 1)[-1], allowed, n=1)
            msg = "unknown key" + (f" (did you mean '{near[0]}'?)" if near else f" (allowed: {', '.join(allowed)})")
    elif kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        extra = info.json_schema_extra if info and isinstance(info.json_schema_extra, dict) else {}
        unit = f" {extra['unit']}" if "unit" in extra else ""
        msg = f"must be {op} {ctx[key]:g}{unit}, got {value}"
    elif kind == "finite_number":
        msg = f"must be finite, got {value}"
    elif kind in ("union_tag_invalid", "union_tag_not_found") and isinstance(value, dict):
        path = f"{path}.{disc}" if path else disc
        msg = "missing value" if disc not in value else _choices(value[disc], list(_members(tp, disc)))
    elif kind in ("model_type", "model_attributes_type", "union_tag_not_found", "dict_type"):
        keys = _keys(tp, disc)
        msg = f"must be a mapping{' with keys ' + ', '.join(keys) if keys else ''}, got {show(value)}"
    elif kind == "literal_error":
        msg = _choices(value, list(get_args(tp)))
    elif kind == "string_type":
        msg = f"must be a string, got {show(value)}"
    elif kind == "bool_type":
        msg = f"must be true or false, got {show(value)}"
    else:  # not reached by the models above; pydantic's own words
        msg = e["msg"]
    return f"{file}: {path}: {msg}" if path else f"{file}: {msg}"


def validated(raw: dict, file: str, base: Path | None = None) -> Scenario:
    """The validated scenario of a mapping, or ScenarioError with its first problem.

    `file` names it in messages; `base` resolves relative data paths (default the cwd). An
    unknown key is reported before the others (a misspelt key also leaves one missing).
    """
    try:
        return ADAPTER.validate_python(raw, context={"file": file, "base": base})
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    inner = (first.get("ctx") or {}).get("error")
    if isinstance(inner, ScenarioError):  # an estimator list or a sweep point, already one line
        raise inner
    raise ScenarioError(_line(file, first))
