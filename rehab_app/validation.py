"""Validation errors that name their field: pydantic's errors as :class:`Problem` lists
(``protocol.elbow.range_deg[1]``, the value, what is allowed), and strict parsing of JSON
data into a model (:func:`parse_model`)."""

from __future__ import annotations

import json
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError
from pydantic_core import PydanticCustomError

from rehab_app.errors import MISSING, WHOLE, InvalidInputError, Problem

BaseModelT = TypeVar("BaseModelT", bound=BaseModel)


def pydantic_problems(exc: ValidationError, data: Any) -> list[Problem]:
    """Our :class:`Problem` list from a pydantic error: field path, value, what is allowed.

    Errors of the members of one union (e.g. "a number or a pair") are merged into one
    problem for the field.
    """
    merged: dict[str, Problem] = {}
    for err in exc.errors(include_url=False):
        path = _field_path(err["loc"], data)
        message = err["msg"]
        for prefix in ("Value error, ", "Assertion failed, "):
            message = message.removeprefix(prefix)
        kind = err["type"]
        value = err.get("input", MISSING)
        ctx = {k: v for k, v in err.get("ctx", {}).items() if k != "error"}
        if kind == "missing":
            value, message = MISSING, "required field"
        elif kind == "extra_forbidden":
            message = "unknown field (not allowed here)"
        elif kind == "union_tag_invalid":
            message = f"must be one of: {ctx.get('expected_tags', '')}"
            value = ctx.get("tag", value)
            path = f"{path}.{str(ctx.get('discriminator', '')).strip(chr(39))}".lstrip(".")
        elif kind == "union_tag_not_found":
            message = f"required field ({ctx.get('discriminator', '')} selects the kind)"
        if isinstance(value, dict):
            value = WHOLE
        message = message[:1].lower() + message[1:]
        if path in merged:
            merged[path].also(kind, ctx, message)
        else:
            merged[path] = Problem(path, value, message, kind, ctx)
    return list(merged.values())


def refusal(kind: str, message: str, **ctx: Any) -> PydanticCustomError:
    """A validator's refusal as pydantic reports it: ``kind`` and ``ctx`` (the values the
    sentence is about) for interfaces to word it, ``message`` the engineer's sentence (it
    is not a template: braces are not expected in it)."""
    return PydanticCustomError(kind, message, ctx)


def parse_model(model: type[BaseModelT], data: Any, prefix: str = "",
                source: str | None = None) -> BaseModelT:
    """Validate ``data`` (parsed JSON, or the same built in Python) as ``model``, strictly:
    as JSON text, so that ``true`` is not a number and ``"10"`` not an integer. Errors are
    an :class:`InvalidInputError` whose field paths start with ``prefix``."""
    try:
        return model.model_validate_json(json_text(data))
    except ValidationError as exc:
        problems = pydantic_problems(exc, data)
        if prefix:
            for p in problems:
                p.field = f"{prefix}.{p.field}" if p.field else prefix
        raise InvalidInputError(problems, source=source) from None


def json_text(data: Any) -> str:
    """``data`` as JSON text for strict validation (non-finite numbers stay literals for
    pydantic to refuse by name)."""
    return json.dumps(data, allow_nan=True, ensure_ascii=False, default=_not_json)


def _not_json(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    raise TypeError(f"not JSON data: {type(value).__name__}")


def _field_path(loc: tuple, data: Any) -> str:
    """``protocol.elbow.range_deg[1]`` from a pydantic ``loc``, without union labels.

    pydantic puts the tag of a discriminated union (``'aitsmc'``) or the member type of a
    plain union (``'float'``) in ``loc``; they are recognised because the input has no such
    key there (a missing field, which has no key either, is always last).
    """
    parts: list[str] = []
    node: Any = data
    for depth, item in enumerate(loc):
        last = depth == len(loc) - 1
        if isinstance(item, int) and isinstance(node, list | tuple):
            parts.append(f"[{item}]")
            node = node[item] if item < len(node) else None
        elif isinstance(node, dict) and (item in node or last):
            parts.append(("." if parts else "") + str(item))
            node = node.get(item)
        elif isinstance(node, dict) or not isinstance(node, list | tuple):
            continue  # a union label
    return "".join(parts)
