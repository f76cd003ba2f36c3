"""The editable fields of the dashboard: what each GUI input edits in a session file.

Every input has a :class:`Field`: a unique ``key`` (the GUI handle and the form value are
stored under it), the ``label`` shown next to it (with units), the ``path`` of the value
in the session's JSON data (``protocol.elbow.period_s``), and its ``kind``. Errors from
validating the session name the same paths, which is how each error is shown next to its
input.

The gains' inputs are made from the controllers' models (:func:`gain_fields`): a gain
declared there, with its title, unit and description, is an input here.

Angles are in degrees here, as in session files: this is the human edge. Number inputs
are text boxes (:mod:`rehab_app.dashboard.field_values` reads them): a decimal comma is a
decimal point, and several values are separated by ``;``.
"""

from __future__ import annotations

import dataclasses
import enum
import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from rehab_app.controllers import CONFIGS, CONTROLLER_NAMES, GainInfo
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import CONDITION_KINDS
from rehab_app.subject import HEIGHT_RANGE_M, MASS_RANGE_KG, Subject


class Kind(enum.Enum):
    NUMBER = "number"
    INTEGER = "integer"
    PER_JOINT = "per_joint"  # "shoulder; elbow", or one value for both
    NUMBERS = "numbers"  # values separated by ";", or one number
    CHOICE = "choice"
    FLAG = "flag"


@dataclasses.dataclass(frozen=True)
class Field:
    """One GUI input and the session value it edits.

    Attributes:
        key: Unique name of the input (and of its form value).
        label: Text next to the input, with units.
        path: Where the value goes in the session's JSON data; ``""`` for inputs that
            only drive other inputs (the subject preset).
        kind: How the GUI value becomes JSON.
        choices: Allowed values of a ``CHOICE``.
        step: Increment of a number input (also fixes how many decimals can be typed).
        hint: Tooltip.
    """

    key: str
    label: str
    path: str
    kind: Kind
    choices: tuple[str, ...] = ()
    step: float | None = None
    hint: str | None = None

    def matches(self, problem_field: str) -> bool:
        """Whether an error about ``problem_field`` is about this input."""
        p = self.path
        return bool(p) and (
            problem_field == p or problem_field.startswith((p + ".", p + "["))
        )


JOINT_TITLES = {"shoulder": "Shoulder", "elbow": "Elbow"}

DEFAULT_MOTION: dict[str, dict[str, Any]] = {
    # The paper's motions (section 4), offered when a joint is switched on.
    "shoulder": {"range_deg": [0.0, 60.0], "period_s": 10.0, "repetitions": 3,
                 "ramp_s": 2.0, "hold_s": 0.0},
    "elbow": {"range_deg": [5.0, 85.0], "period_s": 10.0, "repetitions": 3,
              "ramp_s": 2.0, "hold_s": 0.0},
}


def protocol_fields(joint: str) -> tuple[Field, ...]:
    """The motion of one joint: on/off, range, period, repetitions, ramp, hold."""
    base = f"protocol.{joint}"
    return (
        Field(f"{joint}.moves", "Moves", base, Kind.FLAG,
              hint=f"Untick to hold the {joint} at its start posture"),
        Field(f"{joint}.from_deg", "From (deg)", f"{base}.range_deg[0]", Kind.NUMBER, step=0.5,
              hint="Each cycle goes from this angle to the next and back"),
        Field(f"{joint}.to_deg", "To (deg)", f"{base}.range_deg[1]", Kind.NUMBER, step=0.5),
        Field(f"{joint}.period_s", "Period (s)", f"{base}.period_s", Kind.NUMBER, step=0.5,
              hint="Duration of one cycle, without holds"),
        Field(f"{joint}.repetitions", "Repetitions", f"{base}.repetitions", Kind.INTEGER,
              step=1),
        Field(f"{joint}.ramp_s", "Ramp (s)", f"{base}.ramp_s", Kind.NUMBER, step=0.1,
              hint="Smooth start and smooth end"),
        Field(f"{joint}.hold_s", "Hold (s)", f"{base}.hold_s", Kind.NUMBER, step=0.1,
              hint="Pause at each end of the range"),
    )


PROTOCOL_FIELDS: dict[str, tuple[Field, ...]] = {j: protocol_fields(j) for j in JOINT_NAMES}

SUBJECT_PRESETS: dict[str, Subject] = {
    "Paper subject (1.69 m, 73 kg, male)": Subject(),
    "Small woman (1.55 m, 50 kg)": Subject(height_m=1.55, mass_kg=50.0, sex="female"),
    "Average woman (1.64 m, 62 kg)": Subject(height_m=1.64, mass_kg=62.0, sex="female"),
    "Average man (1.76 m, 78 kg)": Subject(height_m=1.76, mass_kg=78.0, sex="male"),
    "Tall man (1.92 m, 95 kg)": Subject(height_m=1.92, mass_kg=95.0, sex="male"),
}
CUSTOM_SUBJECT = "Custom"

SUBJECT_FIELDS: tuple[Field, ...] = (
    Field("subject.preset", "Subject", "", Kind.CHOICE,
          choices=(*SUBJECT_PRESETS, CUSTOM_SUBJECT)),
    Field("subject.height_m", "Height (m)", "subject.height_m", Kind.NUMBER, step=0.01,
          hint=f"{HEIGHT_RANGE_M[0]:g}–{HEIGHT_RANGE_M[1]:g} m"),
    Field("subject.mass_kg", "Mass (kg)", "subject.mass_kg", Kind.NUMBER, step=0.5,
          hint=f"{MASS_RANGE_KG[0]:g}–{MASS_RANGE_KG[1]:g} kg"),
    Field("subject.sex", "Sex", "subject.sex", Kind.CHOICE, choices=("male", "female")),
    Field("subject.anthropometry", "Anthropometry", "subject.anthropometry", Kind.CHOICE,
          choices=("winter", "de_leva"),
          hint="Segment table: Winter (unisex) or de Leva (by sex)"),
)

CONDITION_FIELDS: tuple[Field, ...] = (
    Field("condition.kind", "Condition", "condition.kind", Kind.CHOICE,
          choices=CONDITION_KINDS),
    Field("condition.severity", "Severity", "condition.severity", Kind.NUMBER, step=0.1,
          hint="Scales the pathological part: 0 (none) to 3"),
)

CONTROLLER_FIELD = Field("controller.name", "Controller", "controller.name", Kind.CHOICE,
                         choices=CONTROLLER_NAMES)


def _input_kind(annotation: Any) -> tuple[Kind, tuple[str, ...]]:
    """How a model field's type is edited: a dropdown for a ``Literal``, one number, one
    per joint for ``x | tuple[x, x]``, a list for a ``tuple[x, ...]``."""
    if typing.get_origin(annotation) is typing.Literal:
        return Kind.CHOICE, tuple(str(a) for a in typing.get_args(annotation))
    if annotation is int:
        return Kind.INTEGER, ()
    if annotation is float:
        return Kind.NUMBER, ()
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    for member in typing.get_args(annotation) if union else (annotation,):
        if typing.get_origin(member) is tuple:
            entries = typing.get_args(member)
            if len(entries) == len(JOINT_NAMES) and Ellipsis not in entries:
                return Kind.PER_JOINT, ()
            return Kind.NUMBERS, ()
    raise TypeError(f"no input for a gain of type {annotation}")


def gain_field(controller: str, name: str, info: FieldInfo, under: str = "gains") -> Field:
    """The input of one field of a controller's model (``under`` its ``gains``, or of
    the configuration itself with ``under=""``), from what the model declares of it
    (:func:`rehab_app.controllers.gain`): the title as the label, with
    "(shoulder; elbow)" for a per-joint gain and the unit in parentheses; the
    description as the tooltip."""
    meta = GainInfo.of(name, info)
    kind, choices = _input_kind(info.annotation)
    label = meta.title
    if kind is Kind.PER_JOINT:
        label += f" ({'; '.join(JOINT_NAMES)})"
    if meta.unit:
        label += f" ({meta.unit})"
    path = f"controller.{under}.{name}" if under else f"controller.{name}"
    return Field(f"{controller}.{name}", label, path, kind, choices, meta.step,
                 meta.description)


def gain_fields(controller: str, config: type[BaseModel]) -> tuple[Field, ...]:
    """The inputs of a controller: every field of its gains model, then the
    configuration's own (the nominal model's mass error)."""
    gains = config.model_fields["gains"].annotation
    if not (isinstance(gains, type) and issubclass(gains, BaseModel)):
        raise TypeError(f"{config.__name__}.gains is not annotated with a pydantic model")
    return (
        *(gain_field(controller, name, info) for name, info in gains.model_fields.items()),
        *(gain_field(controller, name, info, under="")
          for name, info in config.model_fields.items() if name not in ("name", "gains")),
    )


GAIN_FIELDS: dict[str, tuple[Field, ...]] = {
    name: gain_fields(name, config) for name, config in CONFIGS.items()
}
"""Gains of each controller, with the paper's names (the defaults are the paper's)."""


def all_fields() -> tuple[Field, ...]:
    fields: list[Field] = [*SUBJECT_FIELDS, *CONDITION_FIELDS, CONTROLLER_FIELD]
    for joint in JOINT_NAMES:
        fields.extend(PROTOCOL_FIELDS[joint])
    for controller in CONTROLLER_NAMES:
        fields.extend(GAIN_FIELDS[controller])
    return tuple(fields)


FIELDS: dict[str, Field] = {f.key: f for f in all_fields()}


def field_for_problem(problem_field: str, controller: str) -> Field | None:
    """The input an error is about: the one with the longest matching path (gains of the
    selected ``controller`` only)."""
    best: Field | None = None
    for field in FIELDS.values():
        if field.path.startswith("controller.") and not field.key.startswith(controller + "."):
            continue
        if field.matches(problem_field) and (best is None or len(field.path) > len(best.path)):
            best = field
    return best


def describe(field: Field) -> str:
    """A label that says where the input is (``Elbow · Period (s)``)."""
    joint = field.key.split(".")[0]
    if joint in JOINT_TITLES:
        if field.kind is Kind.FLAG:
            return f"{JOINT_TITLES[joint]} motion"
        return f"{JOINT_TITLES[joint]} · {field.label}"
    return field.label
