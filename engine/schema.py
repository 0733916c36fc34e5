"""Declared schemas (pydantic v2) speak to users in one line: the first validation error, named by
its field's path in the document (``objects[2].keyframes[0].rotation: expected 4 numbers, got 3``),
raised as :class:`~panocomp.engine.errors.InputError`. Every schema of the project goes through
here (project.json, lights.json, the tracking and SfM parameters)."""
from __future__ import annotations

import math
import os
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from .errors import InputError


class FieldError(ValueError):
    """A check over a whole list or model that names the field it found wrong below it."""

    def __init__(self, loc: tuple[str | int, ...], message: str):
        super().__init__(message)
        self.loc = loc


def describe(v: Any) -> str:
    """A value as a message names it (``a string 'abc'``, ``a list of 3``, ``NaN``)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"a string {v[:40]!r}" + ("…" if len(v) > 40 else "")
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    text = repr(v)
    return text if len(text) <= 40 else text[:40] + "…"


_EXPECTED = {"float_type": "a number", "float_parsing": "a number", "int_type": "a whole number",
             "int_parsing": "a whole number", "int_from_float": "a whole number", "string_type": "a string",
             "bool_type": "true or false", "list_type": "a list", "dict_type": "an object",
             "model_type": "an object"}
_BOUNDS = {"greater_than_equal": ("at least", "ge"), "greater_than": ("greater than", "gt"),
           "less_than_equal": ("at most", "le"), "less_than": ("less than", "lt"),
           "multiple_of": ("a multiple of", "multiple_of")}


def _message(error: dict) -> str:
    kind, ctx, got = error["type"], error.get("ctx", {}), describe(error.get("input"))
    if kind == "missing":
        return "missing"
    if kind == "extra_forbidden":
        return "unknown field"
    if kind in _EXPECTED:
        return f"expected {_EXPECTED[kind]}, got {got}"
    if kind in _BOUNDS:
        words, bound = _BOUNDS[kind]
        return f"must be {words} {ctx[bound]:g}, got {got}"
    if kind == "finite_number":
        return f"must be finite, got {got}"
    if kind in ("too_short", "too_long"):  # only the fixed-length vectors have a length
        return f"expected {ctx.get('min_length', ctx.get('max_length'))} numbers, " \
               f"got {ctx['actual_length']}"
    if kind == "literal_error":
        return f"unknown value {error['input']!r}; valid: {ctx['expected']}"
    if kind == "value_error":
        return str(ctx["error"])
    return error["msg"]


def _field_path(loc: tuple[str | int, ...]) -> str:
    """``("objects", 2, "keyframes", 0, "time")`` → ``objects[2].keyframes[0].time``."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")


M = TypeVar("M", bound=BaseModel)


def error_line(exc: ValidationError, where: tuple[str | int, ...] = ()) -> str:
    """The first error of ``exc`` as the line a user reads: ``settings.max_lights: must be at
    most 8, got 50``. ``where`` is the path of the validated value inside its document."""
    error = exc.errors(include_url=False)[0]
    cause = error.get("ctx", {}).get("error")
    loc = where + tuple(error["loc"]) + (cause.loc if isinstance(cause, FieldError) else ())
    return f"{_field_path(loc) or 'top level'}: {_message(error)}"


def validated(model: type[M], data: Any, file: str | os.PathLike | None = None,
              where: tuple[str | int, ...] = ()) -> M:
    """``model.model_validate(data)``, its first error raised as
    ``InputError(error_line(…), file)``: one line naming the file and the field."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise InputError(error_line(exc, where), file) from None
