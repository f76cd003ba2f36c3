"""What the dashboard tells a therapist about an invalid input, in plain words.

The validators speak to engineers: ``protocol.elbow.range_deg[1] = 170.0: must be
within the elbow joint limits [-5, 145] deg`` names a JSON path, pydantic's wording and
a ``170.0``. A physiotherapist at the dashboard needs the input as it is labelled on
screen, the value as typed, with its unit, and what would be accepted:

    Elbow 'To' is 170°; this elbow moves between −5° and 145°

:func:`plain_problem` says that for one :class:`~rehab_app.errors.Problem`, and
:func:`technical_problem` keeps the engineer's line for a tooltip (the end of a session
is worded by :mod:`rehab_app.dashboard.endings`).

The sentences are made by recognising the validators' messages (see ``_PATTERNS``);
anything not recognised still gets a readable sentence built around the original text,
and no function here raises. Everything returned is plain text: escape
it (:func:`rehab_app.dashboard.text.escape`) before it goes into markdown.

Inputs, settings, numbers and units are named as :mod:`rehab_app.dashboard.wording`
names them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

from rehab_app.dashboard.fields import FIELDS, Field, Kind
from rehab_app.dashboard.wording import (
    MINUS,
    WHOLE_RANGES,
    bare_label,
    field_unit,
    find_field,
    input_name,
    is_real,
    joint_label,
    number,
    quantity,
    shown_value,
)
from rehab_app.errors import WHOLE, Problem
from rehab_app.exoskeleton import JOINT_NAMES

_NUMBER = r"[-+−]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_LIST = rf"\[\s*{_NUMBER}(?:\s*,\s*{_NUMBER})*\s*\]"


# -- problems --------------------------------------------------------------------------------


class _Context:
    """What every pattern's sentence is made of."""

    def __init__(self, problem: Problem, field: Field | None) -> None:
        self.problem = problem
        self.path = str(problem.field or "")
        self.field = field if field is not None else find_field(self.path)
        if self.field is not None and self.field.kind is Kind.FLAG and self.field.path != self.path:
            self.field = None  # a setting inside a joint's motion, not the tick box
        self.value = problem.value
        self.unit = field_unit(self.field, self.path)
        self.name = input_name(self.field, self.path)
        self.joint = (
            joint_label(self.field.key) if self.field is not None else ""
        ) or joint_label(self.path)

    @property
    def shown(self) -> str:
        return shown_value(self.value, self.unit, self.field, self.path)

    @property
    def subject(self) -> str:
        """``Elbow 'To' is 170°``; the name alone for a group (``Elbow motion``)."""
        if self.value is WHOLE:
            return self.name
        return f"{self.name} is {self.shown}"

    def q(self, text: str) -> str:
        """A number from the validator's text, with this input's unit."""
        return quantity(_to_number(text), self.unit)


def _to_number(text: str) -> Any:
    try:
        x = float(text.replace(MINUS, "-"))
    except ValueError:
        return text
    return int(x) if x.is_integer() and abs(x) < 1e15 else x


def _numbers_in(text: str) -> Any:
    """``"[40.0, 25.0]"`` → ``[40, 25]``; ``"120.0"`` → ``120``."""
    found = [_to_number(n) for n in re.findall(_NUMBER, text)]
    if text.strip().startswith("["):
        return found
    return found[0] if len(found) == 1 else text


def _not_a_number(c: _Context, m: re.Match) -> str:
    if c.value is None or (isinstance(c.value, str) and not c.value.strip()):
        return f"{c.name} is empty: type a number"
    if isinstance(c.value, str) and re.fullmatch(_NUMBER, c.value.strip()):
        return f"{c.subject}: a number is needed, not text (write it without quotes)"
    if isinstance(c.value, list | tuple):
        return f"{c.subject}: one number is needed"
    return f"{c.subject}: not a number"


def _finite(c: _Context, m: re.Match) -> str:
    return f"{c.subject}: a finite number is needed"


def _integer(c: _Context, m: re.Match) -> str:
    if is_real(c.value):
        return f"{c.subject}: a whole number is needed"
    return _not_a_number(c, m)


def _odd(c: _Context, m: re.Match) -> str:
    return f"{c.subject}; an odd whole number (1, 3, 5…)"


def _bound(phrase: str) -> Callable[[_Context, re.Match], str]:
    def sentence(c: _Context, m: re.Match) -> str:
        whole = WHOLE_RANGES.get(c.path)
        if whole is not None and phrase in ("at least", "at most"):
            lo, hi = whole
            return f"{c.subject}; between {quantity(lo, c.unit)} and {quantity(hi, c.unit)}"
        return f"{c.subject}; {phrase} {c.q(m['x'])}"
    return sentence


def _between(c: _Context, m: re.Match) -> str:
    return f"{c.subject}; between {c.q(m['lo'])} and {c.q(m['hi'])}"


def _joint_limits(c: _Context, m: re.Match) -> str:
    joint = m["joint"]
    return (f"{c.subject}; this {joint} moves between {quantity(_to_number(m['lo']), '°')} "
            f"and {quantity(_to_number(m['hi']), '°')}")


def _rounded_above(peak: str, limit: str) -> str:
    """The peak in whole units, unless rounding would hide that it is over the limit."""
    x, lim = float(peak), float(limit)
    whole = round(x)
    return number(whole) if whole > lim else number(x)


def _peak(verb: str, unit: str, comparison: str) -> Callable[[_Context, re.Match], str]:
    def sentence(c: _Context, m: re.Match) -> str:
        joint = c.joint.lower() or "joint"
        advice = f": {m['advice']}" if m["advice"] else ""
        return (f"{c.subject}; at this range the {joint} would {verb} "
                f"{_rounded_above(m['peak'], m['limit'])}{unit}, {comparison} the "
                f"{number(_to_number(m['limit']))}{unit} allowed{advice}")
    return sentence


def _device_limit(c: _Context, m: re.Match) -> str:
    rule = {"at most": "at most", "at least": "at least", "exactly": "only"}[m["rule"]]
    bound = _numbers_in(m["bound"])
    shown = (shown_value(bound, c.unit, c.field, c.path) if not isinstance(bound, str)
             else bound)
    return (f"{c.subject}; this device allows {rule} {shown}: a session may only tighten "
            "the device's limits (change them in the device profile)")


def _span(c: _Context, m: re.Match) -> str:
    joint = c.joint or "joint"
    fields = {k: FIELDS.get(f"{joint.lower()}.{k}") for k in ("from_deg", "to_deg", "moves")}
    start = input_name(fields["from_deg"]) if fields["from_deg"] else f"{joint} 'From'"
    end = bare_label(fields["to_deg"].label) if fields["to_deg"] else "To"
    moves = bare_label(fields["moves"].label) if fields["moves"] else "Moves"
    return (f"{start} is {quantity(_to_number(m['a']), '°')} and '{end}' is "
            f"{quantity(_to_number(m['b']), '°')}; they must be at least "
            f"{quantity(_to_number(m['min']), '°')} apart (untick '{moves}' to hold the "
            f"{joint.lower()} still)")


def _ramp(c: _Context, m: re.Match) -> str:
    joint = c.joint or "joint"
    ramp = FIELDS.get(f"{joint.lower()}.ramp_s")
    name = input_name(ramp) if ramp is not None else f"{joint} 'Ramp'"
    return (f"{name} is {quantity(_to_number(m['ramp']), 's')}; the smooth start and end "
            f"(twice the ramp) must fit in the {quantity(_to_number(m['active']), 's')} of "
            "movement (repetitions × cycle)")


def _no_motion(c: _Context, m: re.Match) -> str:
    joints = [f"the {j}" for j in JOINT_NAMES]
    either = ", ".join(joints[:-1]) + f", {joints[-1]}" if len(joints) > 1 else joints[0]
    return f"No joint moves: tick 'Moves' for {either} or both"


def _p_and_q(c: _Context, m: re.Match) -> str:
    hint = re.search(r"the paper's '([^']*)' is a known erratum, use ([^;]*)$", m["rest"])
    text = f"p is {number(int(m['p']))} and q is {number(int(m['q']))}; p must be greater than q"
    if hint:
        text += f" (the paper's '{hint.group(1)}' is a known erratum: use {hint.group(2)})"
    return text


def _choices(c: _Context, m: re.Match) -> str:
    options = re.findall(r"'([^']*)'", m["options"])
    if not options:
        return _generic(c)
    listed = options[0] if len(options) == 1 else ", ".join(options[:-1]) + f" or {options[-1]}"
    return f"{c.subject}: choose {listed}"


def _count(want_phrase: str) -> Callable[[_Context, re.Match], str]:
    def sentence(c: _Context, m: re.Match) -> str:
        n = int(m["n"])
        got = f"{n} value" + ("" if n == 1 else "s")
        return f"{c.name} has {got}; {want_phrase.format(**m.groupdict())} needed"
    return sentence


def _items(c: _Context, m: re.Match) -> str:
    n = int(m["n"])
    return f"{c.name} has {n} value{'' if n == 1 else 's'}; at {m['side']} {m['want']}"


def _ordered(c: _Context, m: re.Match) -> str:
    return f"{c.subject}; the smaller value comes first"


def _too_long(c: _Context, m: re.Match) -> str:
    return f"{c.name} is too long: at most {m['n']} characters"


def _list_needed(c: _Context, m: re.Match) -> str:
    count = re.search(r"\((\w+) values\)", c.field.label) if c.field is not None else None
    if count:
        return f"{c.subject}: {count.group(1)} values are needed"
    return f"{c.subject}: a list of numbers is needed"


def _list_text(c: _Context, m: re.Match) -> str:
    if isinstance(c.value, str) and not c.value.strip():
        return f"{c.name} is empty: type one number, or several separated by {m['sep']}"
    comma = " (a comma is read as a decimal point)" if "decimal point" in m.string else ""
    return f"{c.subject}: not numbers separated by {m['sep']}{comma}"


def _form_text(c: _Context, m: re.Match) -> str:
    """The form's own messages about typed text ("is not a number: use a decimal point
    or a decimal comma, not both")."""
    if m["what"] is None or c.value is None or (
            isinstance(c.value, str) and not c.value.strip()):
        return f"{c.name} is empty: type a number"
    rest = m["rest"].removeprefix(":").strip()
    return f"{c.subject}: {m['what']}" + (f" ({rest})" if rest else "")


def _one_per_joint(c: _Context, m: re.Match) -> str:
    return f"{c.subject}: give one value, or one per joint ({m['joints']})"


def _required(c: _Context, m: re.Match) -> str:
    why = f" ({m['why']})" if m["why"] else ""
    return f"{c.name} is missing: it is required{why}"


def _unknown(c: _Context, m: re.Match) -> str:
    return f"'{c.path}' is not a setting this software knows (remove it from the file)"


_PATTERNS: tuple[tuple[re.Pattern[str], Callable[[_Context, re.Match], str]], ...] = tuple(
    (re.compile(pattern), sentence) for pattern, sentence in (
        (r"must be within the (?P<joint>\w+) joint limits "
         rf"\[(?P<lo>{_NUMBER}), (?P<hi>{_NUMBER})\] deg", _joint_limits),
        (rf"gives a peak speed of (?P<peak>{_NUMBER})°/s; the limit (?:\([^)]*\) )?is "
         rf"(?P<limit>{_NUMBER})°/s(?:: (?P<advice>.*))?$", _peak("move at", "°/s", "faster than")),
        (rf"gives a peak acceleration of (?P<peak>{_NUMBER})°/s²; the limit (?:\([^)]*\) )?is "
         rf"(?P<limit>{_NUMBER})°/s²(?:: (?P<advice>.*))?$",
         _peak("accelerate at", "°/s²", "more than")),
        (r"must be (?P<rule>at most|at least|exactly) the device's "
         rf"(?P<bound>{_LIST}|{_NUMBER}) \(a session may only tighten", _device_limit),
        (rf"range_deg \[(?P<a>{_NUMBER}), (?P<b>{_NUMBER})\] must span at least "
         rf"(?P<min>{_NUMBER})°", _span),
        (rf"ramp_s (?P<ramp>{_NUMBER}) s is too long: .*= (?P<active>{_NUMBER}) s", _ramp),
        (r"a protocol needs a motion for at least one joint", _no_motion),
        (r"p must be greater than q \(got p=(?P<p>-?\d+), q=(?P<q>-?\d+)\)(?P<rest>.*)$",
         _p_and_q),
        (r"must be an odd integer", _odd),
        (rf"^(?:input should be |must be )?greater than or equal to (?P<x>{_NUMBER})$",
         _bound("at least")),
        (rf"^(?:input should be |must be )?less than or equal to (?P<x>{_NUMBER})$",
         _bound("at most")),
        (rf"^(?:input should be |must be )?greater than (?P<x>{_NUMBER})$", _bound("more than")),
        (rf"^(?:input should be |must be )?less than (?P<x>{_NUMBER})$", _bound("less than")),
        (rf"must be in \[(?P<lo>{_NUMBER}), (?P<hi>{_NUMBER})\]", _between),
        (r"^input should be a valid integer", _integer),
        (r"^input should be a finite number", _finite),
        (r"^input should be a valid number", _not_a_number),
        (r"^input should be a valid (?:array|list|tuple)", _list_needed),
        (r"^must be numbers separated by (?P<sep>commas|';')", _list_text),
        (r"^is not a list of numbers: separate them with (?P<sep>';')", _list_text),
        (r"^is empty: type a number, or several separated by (?P<sep>';')", _list_text),
        (r"^(?:is empty|is (?P<what>not a number|too large a number))(?P<rest>.*)$", _form_text),
        (r"^must be one value, or one per joint \((?P<joints>[^)]*)\)", _one_per_joint),
        (r"must have (?P<want>\w+) entries.*got (?P<n>\d+)", _count("{want} are")),
        (r"must be one value or (?P<want>\w+) .*got (?P<n>\d+)", _count("one or {want} are")),
        (r"should have at (?P<side>most|least) (?P<want>\d+) items?.*, not (?P<n>\d+)", _items),
        (r"string should have at most (?P<n>\d+) characters", _too_long),
        (r"must be \[min, max\] with min <= max", _ordered),
        (r"^(?:input should be (?=')|must be one of: ?)(?P<options>'.*)$", _choices),
        (r"^required field(?: \((?P<why>.*)\))?$", _required),
        (r"^unknown field", _unknown),
    )
)
"""The validators' messages this module words, most specific first (the texts are in
:mod:`rehab_app.protocols`, :mod:`rehab_app.safety`, the controllers' gains, the form
and pydantic's own)."""


def _alternatives(allowed: str, value: Any) -> list[str]:
    """The parts of a union's merged message (``A, or B``) that are about ``value``: a
    number's bound, not "should be a valid array" (and the reverse for a list)."""
    parts = [p.strip() for p in re.split(r", or (?=input should )", allowed)]
    if len(parts) == 1:
        return parts
    about_lists = re.compile(r"valid (?:array|list|tuple)")
    if isinstance(value, list | tuple):
        kept = [p for p in parts if not re.search(r"valid number", p)]
    else:
        kept = [p for p in parts if not about_lists.search(p)]
    return kept or parts


def _generic(c: _Context) -> str:
    allowed = re.sub(r"\binput should be\b", "must be", str(c.problem.allowed))
    allowed = allowed.replace("Input should be", "Must be")
    if c.value is WHOLE:
        return f"{c.name}: {allowed}"
    if allowed.startswith("is "):  # "is newer than this software reads (1): …"
        return f"{c.subject}, which {allowed}"
    return f"{c.subject}: {allowed}"


def plain_problem(problem: Problem, field: Field | None) -> str:
    """One sentence about ``problem`` for a therapist: the input as labelled on screen
    (``field``; found from the problem's path if ``None``), the value typed with its unit,
    and what is allowed. Never raises: a message it does not know is kept as it is,
    after the input's name and value.

    >>> plain_problem(Problem("protocol.elbow.range_deg[1]", 170.0,
    ...     "must be within the elbow joint limits [-5, 145] deg"), FIELDS["elbow.to_deg"])
    "Elbow 'To' is 170°; this elbow moves between −5° and 145°"
    """
    try:
        context = _Context(problem, field)
    except Exception:  # a Problem built by hand with odd contents
        return technical_problem(problem)
    try:
        for allowed in _alternatives(str(problem.allowed), problem.value):
            for pattern, sentence in _PATTERNS:
                found = pattern.search(allowed)
                if found:
                    return sentence(context, found)
        return _generic(context)
    except Exception:  # never let wording hide the problem itself
        try:
            return _generic(context)
        except Exception:
            return technical_problem(problem)


def technical_problem(problem: Problem) -> str:
    """The engineer's line: field path, value and what is allowed
    (``protocol.elbow.range_deg[1] = 170.0: must be within …``), for a tooltip."""
    try:
        return str(problem)
    except Exception:
        return repr(problem)


__all__ = ["plain_problem", "technical_problem"]
