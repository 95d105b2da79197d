"""Value types of the scenario schema: numbers, arrays, dates, keys with units and bounds.

`_Bad` is how a validator reports a problem below the key it checks; io.validation_errors
turns it into the one-line message.
"""

import datetime as _dt
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainValidator, WithJsonSchema

from ..errors import show


class _Bad(ValueError):
    """A problem found by a validator; `loc` are the keys below the place that raises it."""

    def __init__(self, message: str, *loc):
        super().__init__(message)
        self.loc = loc


def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Bad(f"must be a number, got {show(value)}")
    return value


def _integer(value):
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Bad(f"must be an integer, got {show(value)}")
    return value


Number = Annotated[float, BeforeValidator(_number), Field(allow_inf_nan=False)]  # an int or a float, finite
Integer = Annotated[int, BeforeValidator(_integer)]  # an int, not a bool or 2.0


def _array_type(*shape: int | None, sizes: bool = True):
    """A nested list of numbers of this shape (None: any length >= 1), read as a float ndarray.

    sizes=False checks only that it is numbers: shape and finiteness are checked where the sizes
    are known.
    """
    want = "x".join("N" if s is None else str(s) for s in shape)

    def check(value) -> np.ndarray:
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise _Bad(f"must be a {want} array of numbers, got {show(value)}") from None
        if sizes and (isinstance(value, (str, bool)) or a.ndim != len(shape) or any(
                s is not None and n != s for n, s in zip(a.shape, shape, strict=True)) or 0 in a.shape):
            got = "x".join(map(str, a.shape)) if a.ndim else "a scalar"
            raise _Bad(f"must be a {want} array, got shape {got}")
        if sizes and not np.all(np.isfinite(a)):
            raise _Bad("must contain finite numbers only")
        return a

    schema: dict = {"type": "number"}
    for s in reversed(shape):
        schema = {"type": "array", "items": schema, "minItems": s or 1, **({"maxItems": s} if s else {})}
    return Annotated[Any, PlainValidator(check), WithJsonSchema(schema)]


Vector3 = _array_type(3)


def _date(value) -> _dt.date:
    if isinstance(value, str):
        try:
            return _dt.date.fromisoformat(value)
        except ValueError:
            raise _Bad(f"must be a date YYYY-MM-DD, got '{value}'") from None
    if not isinstance(value, _dt.date):
        raise _Bad(f"must be a date YYYY-MM-DD, got {show(value)}")
    return value


def _off(value):
    """`off` (YAML false) -> None."""
    return None if value is False else value


def _key(default: Any = ..., description: str = "", unit: str | None = None, **constraints):
    """A model field: its default (... for required), description, unit and bounds."""
    if unit:
        description = f"{description} ({unit})"
        constraints["json_schema_extra"] = {"unit": unit, **constraints.get("json_schema_extra", {})}
    return Field(default, description=description, **constraints)


class _Model(BaseModel):
    """A schema model: unknown keys are errors; a validated model cannot change (copy with model_copy)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
