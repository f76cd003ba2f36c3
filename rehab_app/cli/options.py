"""What the command line accepts: argparse types that name the allowed range of each
option (one line on stderr, exit 2), the exit codes and the default folders. Numbers are
read as the dashboard reads them (:mod:`rehab_app.number_text`: ASCII digits, a decimal
point or comma; no ``_``, no digits of other scripts)."""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import pathlib
import re
from collections.abc import Sequence

from rehab_app.errors import InvalidInputError
from rehab_app.number_text import read_integer, read_number

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2

DEFAULT_SESSIONS = pathlib.Path("sessions")
DEFAULT_RUNS = pathlib.Path("runs")

ROM_RE = re.compile(r"^\s*([A-Za-z_]+)\s*=\s*([^:]+?)\s*:\s*(.+?)\s*$")


EARLIEST_DAY = _dt.date(1900, 1, 1)
"""The earliest date of a measurement accepted (an earlier one is a typing error)."""


def positive_seconds(text: str) -> float:
    try:
        value = read_number(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or not 0.0 < value <= 86_400.0:
        raise argparse.ArgumentTypeError(f"{text} must be in (0, 86400] seconds")
    return value


def integer(low: int, high: int, note: str = ""):
    """An argparse type: an integer in ``[low, high]`` (``note`` explains the range)."""

    def parse(text: str) -> int:
        try:
            value = read_integer(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} must be in [{low}, {high}]{note}")
        return value

    return parse


seed = integer(0, 2**32 - 1)
port = integer(0, 65535, " (0: any free port)")


def grid(text: str):
    from rehab_app.sweeps import parse_grid

    try:
        return parse_grid(text)
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def patient_codes(text: str) -> list[str]:
    codes = [c.strip() for c in text.split(",") if c.strip()]
    if not codes or not all(re.fullmatch(r"all|[A-Z][A-Z0-9-]{0,15}", c) for c in codes):
        raise argparse.ArgumentTypeError(
            f"{text!r}: comma-separated patient codes (P-0001,P-0002) or all")
    return codes


def folder(text: str) -> pathlib.Path:
    """An argparse type: a folder path, not empty (``""`` would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder (it is empty)")
    return pathlib.Path(text)


def names(names: Sequence[str], what: str):
    """An argparse type: a comma-separated list of ``names``."""

    def parse(text: str) -> tuple[str, ...]:
        chosen = tuple(part.strip() for part in text.split(",") if part.strip())
        unknown = [c for c in chosen if c not in names]
        if unknown or not chosen:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(map(repr, unknown or [text]))}; choose from: "
                + ", ".join(names)
            )
        return chosen

    return parse


def counts(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated client counts in [0, 32]."""
    try:
        counts = tuple(read_integer(part) for part in text.split(",") if part.strip() != "")
    except ValueError:
        counts = ()
    if not counts or any(not 0 <= c <= 32 for c in counts):
        raise argparse.ArgumentTypeError(
            f"{text!r} must be comma-separated client counts in [0, 32], e.g. 0,1,3")
    return counts


def choice(names: Sequence[str], what: str):
    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {text!r}; choose one of: {', '.join(names)}"
            )
        return text

    return parse


def bounded(low: float, high: float, unit: str, digits: int = 2):
    """An argparse type: a finite number in ``[low, high]`` (``unit`` is shown)."""

    def parse(text: str) -> float:
        try:
            value = read_number(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r} {exc} ({unit})") from None
        if not math.isfinite(value) or not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"{text} must be in [{low:.{digits}f}, {high:.{digits}f}] {unit}")
        return value

    return parse


def number(unit: str):
    """An argparse type: a number (``unit`` is shown); its range is checked where it is
    used."""

    def parse(text: str) -> float:
        try:
            return read_number(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r} {exc} ({unit})") from None

    return parse


def patient_code(text: str) -> str:
    from rehab_app.patients import CODE_RE, CODE_RULE

    if not CODE_RE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"{text!r} {CODE_RULE}")
    return text


def day(text: str) -> str:
    try:
        day = _dt.date.fromisoformat(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be a date YYYY-MM-DD") from None
    if not EARLIEST_DAY <= day <= _dt.date.today():
        raise argparse.ArgumentTypeError(
            f"{text} must be a date from {EARLIEST_DAY.isoformat()} to today "
            f"({_dt.date.today().isoformat()}): "
            + ("not in the future" if day > _dt.date.today() else "not before 1900"))
    return day.isoformat()


def birth_year(text: str) -> int:
    this_year = _dt.date.today().year
    try:
        value = read_integer(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a year") from None
    if not 1900 <= value <= this_year:
        raise argparse.ArgumentTypeError(f"{text} must be in [1900, {this_year}]")
    return value


def rom(text: str) -> tuple[str, float, float]:
    """An argparse type: ``JOINT=FROM:TO`` in degrees, within the joint's mechanical limits."""
    from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES

    match = ROM_RE.fullmatch(text)
    if match is None:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be JOINT=FROM:TO in degrees, e.g. shoulder=0:120 or elbow=5:130")
    joint, low, high = match.group(1).lower(), match.group(2), match.group(3)
    if joint not in JOINT_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown joint {match.group(1)!r} in {text!r}; choose from: "
            + ", ".join(JOINT_NAMES))
    try:
        lo, hi = read_number(low), read_number(high)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: FROM and TO must be numbers of degrees, e.g. {joint}=0:120") from None
    limits = DEFAULT_EXOSKELETON.joints[JOINT_NAMES.index(joint)]
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < limits.lower_deg \
            or hi > limits.upper_deg:
        raise argparse.ArgumentTypeError(
            f"{text!r}: the {joint} range must be within the {joint} joint limits "
            f"[{limits.lower_deg:g}, {limits.upper_deg:g}]°")
    if hi - lo < 1.0:
        raise argparse.ArgumentTypeError(
            f"{text!r}: FROM ({lo:g}°) must be at least 1° below TO ({hi:g}°)")
    return joint, lo, hi


def text(what: str, limit: int):
    def parse(text: str) -> str:
        if len(text) > limit:
            raise argparse.ArgumentTypeError(
                f"must be at most {limit} characters ({what}; got {len(text)})")
        return text

    return parse
