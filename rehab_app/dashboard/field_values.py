"""A field's value three ways: as the GUI gives it, as the form keeps it (the text
typed), and as session JSON.

Numbers are kept as the **text the user typed**, never rounded or dropped, and read only
when the session is built: a decimal comma is a decimal point; lists are separated by
``;``, and a comma in a list, which could be either, is refused (the command line reads
numbers the same way: :mod:`rehab_app.number_text`); text that is not a
number is a problem of its field (:func:`to_json`). A number is shown as text that reads
back to exactly that number (:func:`show_number`).
"""

from __future__ import annotations

from typing import Any

from rehab_app.dashboard.fields import Field, Kind
from rehab_app.errors import Problem
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.number_text import (
    NumberTextError,
    read_number,
    read_numbers,
    show_number,
    show_numbers,
)

TEXT_KINDS = (Kind.NUMBER, Kind.INTEGER, Kind.PER_JOINT, Kind.NUMBERS)
"""Kinds whose input is a text box read as number(s)."""


# -- a field's value -----------------------------------------------------------------------------


def from_gui(field: Field, value: Any) -> Any:
    """A GUI value in the form's type: text for number inputs (a number given by a
    program is shown as text), a bool for a flag, a string for a choice."""
    if field.kind in TEXT_KINDS:
        if isinstance(value, bool):
            return str(value)
        if isinstance(value, int | float):
            return show_number(value)
        if isinstance(value, list | tuple):
            try:
                return show_numbers([float(v) for v in value])
            except (TypeError, ValueError):
                return str(value)
        return str(value)
    if field.kind is Kind.FLAG:
        return bool(value)
    return str(value)


def reads_as(text: Any, value: float) -> bool:
    try:
        return read_number(text) == value
    except ValueError:
        return False


def to_form(field: Field, value: Any) -> Any:
    """A session value shown in an input."""
    if field.kind in (Kind.NUMBER, Kind.INTEGER):
        return show_number(value)
    if field.kind in (Kind.PER_JOINT, Kind.NUMBERS):
        return show_numbers(value)
    return value


_UNREADABLE = "(unreadable)"


def to_json(field: Field, text: Any, problems: list[Problem]) -> Any:
    """A form value as session JSON; text that is not a number becomes a problem (and
    the value a placeholder the session cannot be built from)."""
    if field.kind not in TEXT_KINDS:
        return text
    try:
        if field.kind in (Kind.NUMBER, Kind.INTEGER):
            value: Any = read_number(text)
            if field.kind is Kind.INTEGER and value.is_integer():
                value = int(value)
            return value
        numbers = read_numbers(text)
    except NumberTextError as exc:
        problems.append(Problem(field.path, text, str(exc), exc.kind, {"hint": exc.hint}))
        return _UNREADABLE
    if field.kind is Kind.PER_JOINT:
        if len(numbers) == 1:
            return numbers[0]
        if len(numbers) != len(JOINT_NAMES):
            problems.append(Problem(field.path, text, "must be one value, or one per joint "
                                    f"({'; '.join(JOINT_NAMES)})", "one_per_joint",
                                    {"joints": JOINT_NAMES}))
            return _UNREADABLE
        return numbers if numbers[0] != numbers[1] else numbers[0]
    return numbers[0] if len(numbers) == 1 else numbers


__all__ = [
    "TEXT_KINDS",
    "from_gui",
    "read_number",
    "read_numbers",
    "reads_as",
    "show_number",
    "show_numbers",
    "to_form",
    "to_json",
]
