"""What the dashboard tells a therapist about an invalid input, in plain words.

The validators speak to engineers: ``protocol.elbow.range_deg[1] = 170.0: must be
within the elbow joint limits [-5, 145] deg`` names a JSON path, pydantic's wording and
a ``170.0``. A physiotherapist at the dashboard needs the input as it is labelled on
screen, the value as typed, with its unit, and what would be accepted:

    Elbow 'To' is 170°; this elbow moves between −5° and 145°

:func:`plain_problem` says that for one :class:`~rehab_app.errors.Problem`, and
:func:`technical_problem` keeps the engineer's line for a tooltip (the end of a session
is worded by :mod:`rehab_app.dashboard.endings`).

The sentences are made from what a problem is, as data: each of its causes has a kind
(pydantic's error type, such as ``greater_than_equal``, or one of ours, such as
``joint_limits``) and a context (the bound, the limits, the joint), and ``_SENTENCES`` words
each kind from its context; the validators' English is never read, so that a new pydantic
wording changes nothing here. A kind not in the table still gets a readable sentence built
around the engineer's text, and no function here raises. Everything returned is plain text: escape
it (:func:`rehab_app.dashboard.text.escape`) before it goes into markdown.

Inputs, settings, numbers and units are named as :mod:`rehab_app.dashboard.wording`
names them.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

from rehab_app.dashboard.fields import FIELDS, Field, Kind
from rehab_app.dashboard.wording import (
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
from rehab_app.errors import WHOLE, Cause, Problem
from rehab_app.exoskeleton import JOINT_NAMES

# -- problems --------------------------------------------------------------------------------


class _Context:
    """What every sentence is made of."""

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


Ctx = Mapping[str, Any]
Sentence = Callable[[_Context, Ctx], str]


def _not_a_number(c: _Context, ctx: Ctx) -> str:
    if c.value is None or (isinstance(c.value, str) and not c.value.strip()):
        return f"{c.name} is empty: type a number"
    if isinstance(c.value, str) and _looks_like_a_number(c.value):
        return f"{c.subject}: a number is needed, not text (write it without quotes)"
    if isinstance(c.value, list | tuple):
        return f"{c.subject}: one number is needed"
    return f"{c.subject}: not a number"


_NUMBER = re.compile(r"[-+−]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _looks_like_a_number(text: str) -> bool:
    """A number written in JSON as text (``"10"``)."""
    return _NUMBER.fullmatch(text.strip()) is not None


def _finite(c: _Context, ctx: Ctx) -> str:
    return f"{c.subject}: a finite number is needed"


def _integer(c: _Context, ctx: Ctx) -> str:
    if is_real(c.value):
        return f"{c.subject}: a whole number is needed"
    return _not_a_number(c, ctx)


def _odd(c: _Context, ctx: Ctx) -> str:
    return f"{c.subject}; an odd whole number (1, 3, 5…)"


def _bound(phrase: str, key: str) -> Sentence:
    def sentence(c: _Context, ctx: Ctx) -> str:
        whole = WHOLE_RANGES.get(c.path)
        if whole is not None and phrase in ("at least", "at most"):
            lo, hi = whole
            return f"{c.subject}; between {quantity(lo, c.unit)} and {quantity(hi, c.unit)}"
        return f"{c.subject}; {phrase} {quantity(ctx[key], c.unit)}"
    return sentence


def _joint_limits(c: _Context, ctx: Ctx) -> str:
    return (f"{c.subject}; this {ctx['joint']} moves between {quantity(ctx['low_deg'], '°')} "
            f"and {quantity(ctx['high_deg'], '°')}")


def _rounded_above(peak: float, limit: float) -> str:
    """The peak in whole units, unless rounding would hide that it is over the limit."""
    x = round(float(peak), 1)
    whole = round(x)
    return number(whole) if whole > limit else number(x)


def _peak(verb: str, comparison: str) -> Sentence:
    def sentence(c: _Context, ctx: Ctx) -> str:
        joint = c.joint.lower() or "joint"
        unit = ctx["unit"]
        advice = f": {ctx['advice']}" if ctx.get("advice") else ""
        return (f"{c.subject}; at this range the {joint} would {verb} "
                f"{_rounded_above(ctx['peak'], ctx['limit'])}{unit}, {comparison} the "
                f"{number(ctx['limit'])}{unit} allowed{advice}")
    return sentence


def _device_limit(c: _Context, ctx: Ctx) -> str:
    rule = {"at most": "at most", "at least": "at least", "exactly": "only"}[ctx["rule"]]
    return (f"{c.subject}; this device allows {rule} "
            f"{shown_value(ctx['bound'], c.unit, c.field, c.path)}: a session may only "
            "tighten the device's limits (change them in the device profile)")


def _span(c: _Context, ctx: Ctx) -> str:
    joint = c.joint or "joint"
    fields = {k: FIELDS.get(f"{joint.lower()}.{k}") for k in ("from_deg", "to_deg", "moves")}
    start = input_name(fields["from_deg"]) if fields["from_deg"] else f"{joint} 'From'"
    end = bare_label(fields["to_deg"].label) if fields["to_deg"] else "To"
    moves = bare_label(fields["moves"].label) if fields["moves"] else "Moves"
    return (f"{start} is {quantity(ctx['a'], '°')} and '{end}' is "
            f"{quantity(ctx['b'], '°')}; they must be at least "
            f"{quantity(ctx['min'], '°')} apart (untick '{moves}' to hold the "
            f"{joint.lower()} still)")


def _ramp(c: _Context, ctx: Ctx) -> str:
    joint = c.joint or "joint"
    ramp = FIELDS.get(f"{joint.lower()}.ramp_s")
    name = input_name(ramp) if ramp is not None else f"{joint} 'Ramp'"
    return (f"{name} is {quantity(ctx['ramp_s'], 's')}; the smooth start and end "
            f"(twice the ramp) must fit in the {quantity(ctx['active_s'], 's')} of "
            "movement (repetitions × cycle)")


def _no_motion(c: _Context, ctx: Ctx) -> str:
    joints = [f"the {j}" for j in JOINT_NAMES]
    either = ", ".join(joints[:-1]) + f", {joints[-1]}" if len(joints) > 1 else joints[0]
    return f"No joint moves: tick 'Moves' for {either} or both"


def _p_and_q(c: _Context, ctx: Ctx) -> str:
    text = (f"p is {number(int(ctx['p']))} and q is {number(int(ctx['q']))}; p must be "
            "greater than q")
    if ctx.get("erratum"):
        text += f" (the paper's '{ctx['erratum']}' is a known erratum: use {ctx['use']})"
    return text


def _choices(key: str) -> Sentence:
    def sentence(c: _Context, ctx: Ctx) -> str:
        options = ctx[key]
        if isinstance(options, str):  # pydantic's "'a', 'b' or 'c'"
            options = re.findall(r"'([^']*)'", options)
        options = [str(o) for o in options]
        if not options:
            return _generic(c)
        listed = (options[0] if len(options) == 1
                  else ", ".join(options[:-1]) + f" or {options[-1]}")
        return f"{c.subject}: choose {listed}"
    return sentence


def _count(want_phrase: str) -> Sentence:
    def sentence(c: _Context, ctx: Ctx) -> str:
        n = int(ctx["n"])
        got = f"{n} value" + ("" if n == 1 else "s")
        return f"{c.name} has {got}; {want_phrase.format(want=ctx['want'])} needed"
    return sentence


def _items(side: str, key: str) -> Sentence:
    def sentence(c: _Context, ctx: Ctx) -> str:
        n = int(ctx["actual_length"])
        return f"{c.name} has {n} value{'' if n == 1 else 's'}; at {side} {ctx[key]}"
    return sentence


def _ordered(c: _Context, ctx: Ctx) -> str:
    return f"{c.subject}; the smaller value comes first"


def _too_long(c: _Context, ctx: Ctx) -> str:
    return f"{c.name} is too long: at most {ctx['max_length']} characters"


def _list_needed(c: _Context, ctx: Ctx) -> str:
    count = re.search(r"\((\w+) values\)", c.field.label) if c.field is not None else None
    if count:
        return f"{c.subject}: {count.group(1)} values are needed"
    return f"{c.subject}: a list of numbers is needed"


def _list_text(c: _Context, ctx: Ctx) -> str:
    if isinstance(c.value, str) and not c.value.strip():
        return f"{c.name} is empty: type one number, or several separated by ';'"
    return f"{c.subject}: not numbers separated by ';'"


def _ambiguous_list(c: _Context, ctx: Ctx) -> str:
    return (f"{c.subject}: separate the values with ';' and write decimals with a point "
            "(0.5; 2)")


def _typed(what: str, rest: str = "") -> Sentence:
    """The form's own refusals of typed text (:mod:`rehab_app.number_text`)."""
    def sentence(c: _Context, ctx: Ctx) -> str:
        if c.value is None or (isinstance(c.value, str) and not c.value.strip()):
            return f"{c.name} is empty: type a number"
        more = rest or ctx.get("hint", "")
        return f"{c.subject}: {what}" + (f" ({more})" if more else "")
    return sentence


def _one_per_joint(c: _Context, ctx: Ctx) -> str:
    return f"{c.subject}: give one value, or one per joint ({'; '.join(ctx['joints'])})"


def _required(c: _Context, ctx: Ctx) -> str:
    why = f" ({ctx['discriminator']} selects the kind)" if ctx.get("discriminator") else ""
    return f"{c.name} is missing: it is required{why}"


def _unknown(c: _Context, ctx: Ctx) -> str:
    return f"'{c.path}' is not a setting this software knows (remove it from the file)"


_NUMBER_TYPES = frozenset({"float_type", "float_parsing", "int_type", "int_parsing",
                           "int_from_float", "finite_number", "bool_type"})
_LIST_TYPES = frozenset({"list_type", "tuple_type", "sequence_type", "iterable_type"})

_SENTENCES: dict[str, Sentence] = {
    # pydantic's own error types (https://docs.pydantic.dev/latest/errors/validation_errors/)
    "greater_than_equal": _bound("at least", "ge"),
    "less_than_equal": _bound("at most", "le"),
    "greater_than": _bound("more than", "gt"),
    "less_than": _bound("less than", "lt"),
    "int_type": _integer,
    "int_parsing": _integer,
    "int_from_float": _integer,
    "finite_number": _finite,
    "float_type": _not_a_number,
    "float_parsing": _not_a_number,
    **{kind: _list_needed for kind in _LIST_TYPES},
    "too_long": _items("most", "max_length"),
    "too_short": _items("least", "min_length"),
    "string_too_long": _too_long,
    "literal_error": _choices("expected"),
    "union_tag_invalid": _choices("expected_tags"),
    "missing": _required,
    "union_tag_not_found": _required,
    "extra_forbidden": _unknown,
    # this software's validators (rehab_app.validation.refusal, and Problems made directly)
    "joint_limits": _joint_limits,
    "peak_speed": _peak("move at", "faster than"),
    "peak_acceleration": _peak("accelerate at", "more than"),
    "loosens_device": _device_limit,
    "range_span": _span,
    "ramp_too_long": _ramp,
    "no_motion": _no_motion,
    "p_not_above_q": _p_and_q,
    "odd_integer": _odd,
    "entries": _count("{want} are"),
    "one_or_entries": _count("one or {want} are"),
    "unordered": _ordered,
    "unknown_name": _choices("known"),
    # the form's reading of typed numbers (rehab_app.number_text)
    "empty": _typed("a number is needed"),
    "not_a_number": _typed("not a number"),
    "not_whole": _typed("not a whole number"),
    "mixed_separators": _typed("not a number", "use a decimal point or a decimal comma, "
                                               "not both"),
    "too_large": _typed("too large a number"),
    "too_small": _typed("too small a number"),
    "empty_list": _list_text,
    "not_a_list": _list_text,
    "ambiguous_list": _ambiguous_list,
    "one_per_joint": _one_per_joint,
}
"""Each kind of refusal worded from its context."""


def _relevant(problem: Problem) -> list[Cause]:
    """The causes of a union's refusal that are about its value: a number's bound, not
    "a list is needed" (and the reverse for a list)."""
    causes = list(problem.causes)
    if len(causes) == 1:
        return causes
    if isinstance(problem.value, list | tuple):
        kept = [c for c in causes if c.kind not in _NUMBER_TYPES]
    else:
        kept = [c for c in causes if c.kind not in _LIST_TYPES]
    return kept or causes


def is_type_refusal(problem: Problem) -> bool:
    """Whether ``problem`` only says its value is not a number (a union's echo beside
    the refusal of one of its items)."""
    return any(c.kind in _NUMBER_TYPES for c in problem.causes)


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
    ...     "must be within the elbow joint limits [-5, 145] deg", "joint_limits",
    ...     {"joint": "elbow", "low_deg": -5.0, "high_deg": 145.0}), FIELDS["elbow.to_deg"])
    "Elbow 'To' is 170°; this elbow moves between −5° and 145°"
    """
    try:
        context = _Context(problem, field)
    except Exception:  # a Problem built by hand with odd contents
        return technical_problem(problem)
    try:
        for cause in _relevant(problem):
            sentence = _SENTENCES.get(cause.kind)
            if sentence is not None:
                return sentence(context, cause.ctx)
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


__all__ = ["is_type_refusal", "plain_problem", "technical_problem"]
