"""Numbers as people type them, read the same way everywhere (the dashboard's inputs and
the command line's options).

ASCII digits only, with a decimal point or a decimal comma and an optional exponent:
``70``, ``1.72``, ``1,72``, ``2e-3``. Refused, each saying why: digits of other scripts
(``٧٠``, ``７０``: ``float()`` reads them, a person checking the value on screen may not),
underscores and spaces between digits (``1_0`` is ten to ``float()``), thousands
separators, ``inf`` and ``nan``, a number beyond float range or one that rounds to zero.
"""

from __future__ import annotations

import math
import re
from typing import Any

_NUMBER = re.compile(r"[+\-−]?(\d+(?:\.\d*|,\d+)?|\.\d+)(?:[eE][+\-−]?\d+)?", re.ASCII)
_INTEGER = re.compile(r"[+\-−]?\d+", re.ASCII)
_LIST_SPLIT = re.compile(r"[;\s]+")


class NumberTextError(ValueError):
    """Text that is not the number(s) wanted: ``kind`` says why (``empty``,
    ``mixed_separators``, ``not_a_number``, ``not_whole``, ``too_large``, ``too_small``,
    ``ambiguous_list``, ``empty_list``, ``not_a_list``) and ``hint`` how to write it, for
    an interface to word; the message is the sentence the command line shows."""

    def __init__(self, kind: str, message: str, hint: str = "") -> None:
        super().__init__(message + (f" ({hint})" if hint else ""))
        self.kind = kind
        self.hint = hint


def read_number(text: str) -> float:
    """The number in ``text`` (see the module docstring). Raises ``ValueError`` saying
    what is wrong."""
    stripped = str(text).strip()
    if not stripped:
        raise NumberTextError("empty", "is empty: type a number")
    if "," in stripped and "." in stripped:
        raise NumberTextError("mixed_separators", "is not a number: use a decimal point or a "
                              "decimal comma, not both")
    if not _NUMBER.fullmatch(stripped):
        raise NumberTextError("not_a_number", "is not a number", _why_not(stripped))
    value = float(stripped.replace(",", ".").replace("−", "-"))
    if not math.isfinite(value):
        raise NumberTextError("too_large", "is too large a number")
    if value == 0.0 and re.search(r"[1-9]", stripped.split("e")[0].split("E")[0]):
        raise NumberTextError("too_small", "is too small a number")
    return value


def read_integer(text: str) -> int:
    """A whole number in ASCII digits (``1950``, ``-3``). Raises ``ValueError``."""
    stripped = str(text).strip()
    if not _INTEGER.fullmatch(stripped):
        raise NumberTextError("not_whole", "is not a whole number", _why_not(stripped))
    return int(stripped.replace("−", "-"))


def read_numbers(text: str) -> list[float]:
    """Numbers separated by ``;`` or spaces, each as :func:`read_number` reads it but
    with a decimal point only: a comma in a list could be either, so it is refused."""
    stripped = str(text).strip()
    if "," in stripped:
        raise NumberTextError("ambiguous_list", "is ambiguous: in a list, separate the values "
                              "with ';' and write decimals with a point (0.5; 2)")
    tokens = [t for t in _LIST_SPLIT.split(stripped) if t]
    if not tokens:
        raise NumberTextError("empty_list", "is empty: type a number, or several separated "
                              "by ';'")
    try:
        return [read_number(t) for t in tokens]
    except ValueError:
        raise NumberTextError("not_a_list", "is not a list of numbers: separate them with "
                              "';'") from None


def _why_not(text: str) -> str:
    if any(c.isdigit() and not c.isascii() for c in text):
        return "type the digits 0-9"
    if "_" in text:
        return "no '_' between digits"
    return ""


def show_number(value: float) -> str:
    """``value`` as text that reads back to exactly ``value`` (``170``, ``0.1``, ``1e-05``)."""
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def show_numbers(values: Any) -> str:
    values = values if isinstance(values, list | tuple) else [values]
    return "; ".join(show_number(v) for v in values)


__all__ = ["NumberTextError", "read_integer", "read_number", "read_numbers", "show_number",
           "show_numbers"]
