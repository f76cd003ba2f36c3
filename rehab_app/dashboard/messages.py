"""What the dashboard tells a therapist, in plain words: invalid inputs and session ends.

The validators speak to engineers: ``protocol.elbow.range_deg[1] = 170.0: must be
within the elbow joint limits [-5, 145] deg`` names a JSON path, pydantic's wording and
a ``170.0``. A physiotherapist at the dashboard needs the input as it is labelled on
screen, the value as typed, with its unit, and what would be accepted:

    Elbow 'To' is 170°; this elbow moves between −5° and 145°

:func:`plain_problem` says that for one :class:`~rehab_app.errors.Problem`, and
:func:`technical_problem` keeps the engineer's line for a tooltip. :func:`clinical_reason`
does the same for the end of a session: a short headline (what happened to the arm and
why) and the recorded reason as the technical detail.

The sentences are made by recognising the validators' messages (see ``_PATTERNS`` and
``_ENDS``); anything not recognised still gets a readable sentence built around the
original text, and no function here raises. Everything returned is plain text: escape
it (:func:`rehab_app.dashboard.text.escape`) before it goes into markdown.

Numbers are shown compactly (``170``, not ``170.0``) with a real minus sign (``−5``) and
their unit (``170°``, ``1.5 s``).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel

from rehab_app.controllers import CONTROLLER_NAMES, ItsmConfig
from rehab_app.dashboard.fields import FIELDS, JOINT_TITLES, Field, Kind, field_for_problem
from rehab_app.errors import MISSING, WHOLE, Problem
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import Spastic
from rehab_app.subject import HEIGHT_RANGE_M, MASS_RANGE_KG

MINUS = "\N{MINUS SIGN}"


def _declared_range(model: type[BaseModel], name: str) -> tuple[float, float]:
    """The ``ge``/``le`` bounds pydantic checks for ``model.name``."""
    lo = hi = math.nan
    for bound in model.model_fields[name].metadata:
        lo = getattr(bound, "ge", lo)
        hi = getattr(bound, "le", hi)
    return lo, hi


WHOLE_RANGES: dict[str, tuple[float, float]] = {
    "subject.height_m": HEIGHT_RANGE_M,
    "subject.mass_kg": MASS_RANGE_KG,
    "condition.severity": _declared_range(Spastic, "severity"),
    "controller.nominal_mismatch": _declared_range(ItsmConfig, "nominal_mismatch"),
}
"""Inputs whose whole range is the answer when either end is crossed ("between 1.4 m and
2.1 m"): the subject's anthropometric range, the severity scale, the mass error. Other
inputs name only the bound crossed ("at least 1"): their other end is a sanity cap
(1000 repetitions, a 600 s period) that would only distract."""

SETTING_NAMES: dict[str, str] = {
    "safety.torque_limit_nm": "Torque limit",
    "safety.saturation_fault_s": "Time allowed at full torque",
    "safety.soft_limit_margin_deg": "Range-of-motion margin",
    "safety.velocity_limit_deg_s": "Speed limit",
    "safety.acceleration_limit_deg_s2": "Acceleration limit",
    "safety.tracking_error_deg": "Tracking error limit",
    "safety.tracking_error_window_s": "Time allowed off track",
    "safety.estimate_norm_max": "Bound of the adaptive estimates",
    "safety.chattering_nm": "Chattering limit",
    "safety.chattering_window_s": "Chattering window",
    "safety.lag_warning_s": "Loop lag warning",
    "safety.lag_fault_s": "Loop lag limit",
    "safety.max_reference_speed_deg_s": "Highest planned speed",
    "safety.max_reference_accel_deg_s2": "Highest planned acceleration",
    "safety.operator_timeout_s": "Time allowed without an operator screen",
    "safety.safe_stop.decel_s": "Safe-stop deceleration time",
    "safety.safe_stop.emergency_decel_s": "Emergency-stop deceleration time",
    "safety.safe_stop.hold_s": "Safe-stop hold time",
    "safety.safe_stop.kp_nm_per_rad": "Safe-stop stiffness K_p",
    "safety.safe_stop.kd_nms_per_rad": "Safe-stop damping K_d",
    "safety.safe_stop.rest_speed_deg_s": "Speed counted as at rest",
    "safety.safe_stop.max_duration_s": "Time allowed to come to rest",
    "protocol.settle_s": "Rest after the last motion",
    "condition.duration_s": "Length of the resistance bursts",
    "condition.mean_interval_s": "Time between resistance bursts",
    "duration_s": "Session duration",
    "(file)": "The file",
    "": "The file",
}
"""Plain names of session settings that have no input on the dashboard (they come from
a session file or the device profile)."""

_UNITS = {"deg": "°"}
"""Units as shown after a value, where they differ from the label's."""

_PATH_UNITS = (  # longest suffix first
    ("_nms_per_rad", "N·m·s/rad"), ("_nm_per_rad", "N·m/rad"), ("_deg_s2", "°/s²"),
    ("_deg_s", "°/s"), ("_rad_s", "rad/s"), ("_per_s", "1/s"), ("_nm_s", "N·m/s"),
    ("_deg", "°"), ("_nm", "N·m"), ("_hz", "Hz"), ("_kg", "kg"), ("_m", "m"), ("_s", "s"),
)
"""Units read off a setting's name (``velocity_limit_deg_s``: °/s), for settings
without an input."""

_NUMBER = r"[-+−]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_LIST = rf"\[\s*{_NUMBER}(?:\s*,\s*{_NUMBER})*\s*\]"


# -- names, numbers and units ----------------------------------------------------------------


def joint_label(joint: str) -> str:
    """The joint as a title: ``"elbow"`` → ``"Elbow"`` (also from a field key or path
    naming it: ``"elbow.period_s"``, ``"protocol.elbow.period_s"``); ``""`` if none."""
    for part in re.split(r"[.\[\]]", str(joint)):
        if part in JOINT_TITLES:
            return JOINT_TITLES[part]
    return ""


def number(value: Any) -> str:
    """A number as a therapist reads it: ``170`` (not ``170.0``), ``−5`` with a real minus
    sign, ``0.25``, ``1e−05``; ``NaN`` and ``∞`` for the non-finite."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        text = str(int(value))
    elif isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            return "∞" if x > 0 else MINUS + "∞"
        text = str(int(x)) if x.is_integer() and abs(x) < 1e15 else f"{x:.6g}"
    else:
        return str(value)
    return text.replace("-", MINUS)


def quantity(value: Any, unit: str = "") -> str:
    """A number with its unit: ``170°``, ``1.5 s``, ``84°/s`` (degrees stick to the
    number); a list as ``[20, 100] N·m``."""
    if isinstance(value, list | tuple):
        text = "[" + ", ".join(number(v) for v in value) + "]"
    else:
        text = number(value)
    if not unit:
        return text
    return text + unit if unit.startswith("°") else f"{text} {unit}"


def field_unit(field: Field | None, path: str = "") -> str:
    """The unit of an input's values: its label's parenthesis (``Period (s)`` → ``s``,
    ``From (deg)`` → ``°``), else the unit in the setting's name (``_deg_s`` → ``°/s``);
    ``""`` for a pure number."""
    if field is not None:
        found = re.search(r"\(([^()]*)\)\s*$", field.label)
        if found and _is_unit(found.group(1)):
            return _UNITS.get(found.group(1), found.group(1))
        if field.path:
            return ""
    parts = [p for p in re.split(r"[.\[\]]", path) if p and not p.isdigit()]
    for part in reversed(parts[-2:]):
        for suffix, unit in _PATH_UNITS:
            if part.endswith(suffix):
                return unit
    return ""


def _is_unit(text: str) -> bool:
    return bool(re.fullmatch(r"[A-Za-z°·/²0-9]+", text)) and any(c.isalpha() for c in text)


def input_name(field: Field | None, path: str = "") -> str:
    """The input as the therapist sees it, without its unit: ``Elbow 'To'``, ``Height``,
    ``ε boundary layer``, ``α (elbow)`` for one joint's entry of a per-joint gain. Without
    an input, a plain name of the setting at ``path``."""
    item = re.search(r"\[(\d+)\]$", path)
    if field is None:
        return _setting_name(path)
    joint = field.key.split(".")[0]
    if joint in JOINT_TITLES:
        if field.kind is Kind.FLAG:
            return f"{JOINT_TITLES[joint]} motion"
        return f"{JOINT_TITLES[joint]} '{_bare_label(field.label)}'"
    name = _bare_label(field.label)
    if item and field.kind is Kind.PER_JOINT and path != field.path:
        k = int(item.group(1))
        if k < len(JOINT_NAMES):
            name += f" ({JOINT_NAMES[k]})"
    return name


def _bare_label(label: str) -> str:
    """``K_p (shoulder; elbow) (N·m/rad)`` → ``K_p``; ``p (odd, > q)`` → ``p``."""
    bare = label
    while True:
        stripped = re.sub(r"\s*(\([^()]*\)|\[[^\[\]]*\])\s*$", "", bare)
        if stripped == bare or not stripped:
            return bare.strip()
        bare = stripped


def _setting_name(path: str) -> str:
    if path in SETTING_NAMES:
        return SETTING_NAMES[path]
    posture = re.fullmatch(r"protocol\.start_posture_deg\.(\w+)", path)
    if posture and posture.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[posture.group(1)]} start posture"
    motion_range = re.fullmatch(r"protocol\.(\w+)\.range_deg", path)
    if motion_range and motion_range.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[motion_range.group(1)]} range"
    motion = re.fullmatch(r"protocol\.(\w+)", path)
    if motion and motion.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[motion.group(1)]} motion"
    parts = [p for p in re.split(r"[.\[\]]", path) if p and not p.isdigit()]
    if not parts:
        return "The file"
    name = parts[-1]
    for suffix, _ in _PATH_UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    words = name.replace("_", " ").strip()
    joint = joint_label(".".join(parts[:-1]))
    if joint and words in JOINT_NAMES:
        words = f"{joint} {words}"
    return (words[:1].upper() + words[1:]) or "The file"


def _find_field(path: str) -> Field | None:
    """The input a problem is about when the caller had none: the one with that path
    (the controller's dropdown, which ``field_for_problem`` skips), else the first
    controller's whose gains have it (the gains' labels are the same in every
    controller)."""
    for field in FIELDS.values():
        if field.path and field.path == path:
            return field
    for controller in CONTROLLER_NAMES:
        found = field_for_problem(path, controller)
        if found is not None:
            return found
    return None


def _text(value: str, limit: int = 40) -> str:
    shown = "".join(c if c.isprintable() else "�" for c in value)
    if len(shown) > limit:
        shown = shown[: limit - 1] + "…"
    return f"'{shown}'"


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _per_joint(value: Any, field: Field | None, path: str) -> bool:
    if not (isinstance(value, list | tuple) and len(value) == len(JOINT_NAMES)):
        return False
    if not all(_is_real(v) for v in value):
        return False
    return (field.kind is Kind.PER_JOINT) if field is not None else path.startswith("safety.")


def _shown_value(value: Any, unit: str, field: Field | None, path: str) -> str:
    """What follows "is": ``170°``, ``'abc'``, ``empty``, ``missing``, per-joint values
    as ``20 N·m (shoulder), 100 N·m (elbow)``."""
    if value is MISSING:
        return "missing"
    if isinstance(value, str):
        return "empty" if not value.strip() else _text(value)
    if value is None:
        return "empty"
    if isinstance(value, bool):
        return number(value)
    if _per_joint(value, field, path):
        return ", ".join(f"{quantity(v, unit)} ({j})"
                         for v, j in zip(value, JOINT_NAMES, strict=True))
    if isinstance(value, list | tuple):
        if all(_is_real(v) for v in value):
            return quantity(value, unit)
        return _text(str(list(value)))
    if _is_real(value):
        return quantity(value, unit)
    return _text(repr(value))


# -- problems --------------------------------------------------------------------------------


class _Context:
    """What every pattern's sentence is made of."""

    def __init__(self, problem: Problem, field: Field | None) -> None:
        self.problem = problem
        self.path = str(problem.field or "")
        self.field = field if field is not None else _find_field(self.path)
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
        return _shown_value(self.value, self.unit, self.field, self.path)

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
    if _is_real(c.value):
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
    shown = (_shown_value(bound, c.unit, c.field, c.path) if not isinstance(bound, str)
             else bound)
    return (f"{c.subject}; this device allows {rule} {shown}: a session may only tighten "
            "the device's limits (change them in the device profile)")


def _span(c: _Context, m: re.Match) -> str:
    joint = c.joint or "joint"
    fields = {k: FIELDS.get(f"{joint.lower()}.{k}") for k in ("from_deg", "to_deg", "moves")}
    start = input_name(fields["from_deg"]) if fields["from_deg"] else f"{joint} 'From'"
    end = _bare_label(fields["to_deg"].label) if fields["to_deg"] else "To"
    moves = _bare_label(fields["moves"].label) if fields["moves"] else "Moves"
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


# -- how a session ended ---------------------------------------------------------------------


_ENDS: tuple[tuple[re.Pattern[str], str], ...] = tuple(
    (re.compile(pattern, re.IGNORECASE), headline) for pattern, headline in (
        (r"no operator screen", "The operator screen was lost, so the arm was stopped safely."),
        (r"could not be brought to rest",
         "The arm could not be brought to rest because of a software error: check the patient "
         "and the device, and please report it."),
        (r"^not brought to rest",
         "The arm could not be brought to rest: check the patient and the device."),
        (r"^simulation unstable",
         "The simulation of {the_joint} became unstable, so it was stopped safely: the "
         "patient's or the plant's settings are beyond what it can compute."),
        (r"^range of motion",
         "{The_joint} reached the edge of its allowed range of motion, so it was stopped "
         "safely."),
        (r"^\w+ speed .*exceeds", "{The_joint} moved faster than allowed, so it was stopped "
         "safely."),
        (r"^\w+ acceleration .*exceeds",
         "The measured acceleration of {the_joint} was implausible (a sensor fault?), so the "
         "arm was stopped safely."),
        (r"^tracking error",
         "The arm did not follow the planned movement{_joint}, so it was stopped safely."),
        (r"^torque saturated",
         "The robot needed more force than allowed{at_joint}, so it was stopped safely."),
        (r"^torque chattering",
         "The controller was unsteady{at_joint} (its torque buzzed), so the arm was "
         "stopped safely."),
        (r"adaptive estimates|commanded torque",
         "The controller became unstable, so the arm was stopped safely."),
        (r"joint state", "The joint readings became invalid, so the arm was stopped at once."),
        (r"^loop overrun",
         "The control loop fell behind real time, so the arm was stopped safely."),
        (r"^record incomplete: disk full",
         "The session stopped safely because its record could not be written (disk full)."),
        (r"^record incomplete",
         "The session stopped safely because its record could not be written."),
        (r"emergency stop", "Emergency stop: the arm was stopped at once and is held."),
        (r"^stopped from the dashboard",
         "Stopped from the dashboard: the arm was brought to rest and held."),
        (r"^stopped by|pressed stop", "Stopped: the arm was brought to rest and held."),
        (r"^the dashboard was (?:shut down|stopped)",
         "The dashboard was shut down, so the session was stopped safely."),
        (r"^the dashboard's process ended",
         "The dashboard stopped unexpectedly, so the session was stopped safely."),
        (r"^the session's process was ended",
         "The session was ended from outside the dashboard, so the arm was stopped safely."),
        (r"^the session's process ended unexpectedly",
         "The session's program ended unexpectedly: check the patient and the device, and "
         "please report it."),
        (r"(?:did not|could not) start", "The session could not start; the arm did not move."),
        (r"internal error",
         "The session stopped safely because of a software error; please report it."),
        (r"^(?:interrupted|terminated|hung up)",
         "The session was interrupted from the terminal, so it was stopped safely."),
    )
)
"""Headlines of the reasons a session ends with, most specific first (the reasons are
:func:`rehab_app.safety.fault_message`'s, the runner's, the live process's and the
dashboard's). ``{The_joint}``, ``{the_joint}``, ``{_joint}`` and ``{at_joint}`` name the
joint found in the reason (``The elbow``, ``the elbow``, `` (elbow)``, `` at the elbow``),
or the arm."""

STOPPED_SAFELY = "The session was stopped safely."
COMPLETED = "Session completed."

_RECORD = re.compile(r";\s*(record incomplete:.*)$", re.IGNORECASE | re.DOTALL)
_AFTER = re.compile(r"\s*\(safe stop after: .*\)$", re.IGNORECASE | re.DOTALL)


def _joint_words(reason: str) -> dict[str, str]:
    found = re.search(r"\b(" + "|".join(map(re.escape, JOINT_NAMES)) + r")\b", reason)
    joint = found.group(1) if found else ""
    return {
        "The_joint": f"The {joint}" if joint else "The arm",
        "the_joint": f"the {joint}" if joint else "the arm",
        "_joint": f" ({joint})" if joint else "",
        "at_joint": f" at the {joint}" if joint else "",
    }


def _record_note(record: str) -> str:
    disk_full = "disk full" in record.lower()
    return "its record is incomplete" + (" (disk full)" if disk_full else "")


def clinical_reason(reason: str | None, status: str) -> tuple[str, str]:
    """How a session ended, for a therapist: ``(headline, detail)``.

    The headline says in clinical words what happened to the arm and why (``"The arm did
    not follow the planned movement (elbow), so it was stopped safely."``); the detail is
    the recorded ``reason`` as it is, for whoever investigates. ``status`` is the run's
    (``completed``, ``stopped``, ``fault``). Never raises: an unknown reason gets
    ``"The session was stopped safely."``.

    A reason may carry two causes: ``… (safe stop after: …)`` (the stop under way could
    not finish: the headline is about that) and ``…; record incomplete: …`` (added to the
    headline).
    """
    try:
        return _clinical_reason(reason, status)
    except Exception:
        return STOPPED_SAFELY, str(reason or "")


def _clinical_reason(reason: str | None, status: str) -> tuple[str, str]:
    state = str(getattr(status, "value", status) or "").lower()
    detail = str(reason).strip() if reason else ""
    record = _RECORD.search(detail)
    primary = detail[: record.start()].strip() if record else detail
    primary = _AFTER.sub("", primary).strip()
    if state == "completed":
        if record or primary.lower().startswith("record incomplete"):
            note = _record_note(record.group(1) if record else primary)
            return f"Session completed, but {note}.", detail
        return COMPLETED, detail if primary.lower() not in ("", "completed") else ""
    if record and primary.lower() in ("", "stopped", "fault", "completed"):
        primary, record = record.group(1), None
    if not detail and state not in ("", "stopped", "fault"):
        return f"Session {state}.", ""  # not ended (running, paused…): nothing to explain
    headline = STOPPED_SAFELY
    for pattern, template in _ENDS:
        if pattern.search(primary):
            headline = template.format(**_joint_words(primary))
            break
    if record:
        note = _record_note(record.group(1))
        headline = f"{headline} Also, {note}."
    return headline, detail


__all__ = [
    "COMPLETED",
    "MINUS",
    "SETTING_NAMES",
    "STOPPED_SAFELY",
    "WHOLE_RANGES",
    "clinical_reason",
    "field_unit",
    "input_name",
    "joint_label",
    "number",
    "plain_problem",
    "quantity",
    "technical_problem",
]
