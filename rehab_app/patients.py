"""The patient record, and what it means for a session.

A patient is known by a pseudonymous code (``P-0001``); a display name is optional.
The record holds what the model of the arm needs (sex, height, mass, measured segment
lengths that override the anthropometric tables), the clinical context (birth year,
affected side, diagnosis, notes: free text, kept as typed) and the **measured passive
range of motion** of each joint, with the date it was measured.

A session run for a patient (:func:`prepare`) takes its arm model from the record, and is
refused if its protocol would move a joint beyond the measured range less the margin the
therapist set (``rom_margin_deg``, 5° by default): the message names the joint, the
protocol's range and the patient's limit. The arm's start posture (where it rests before
the protocol begins) is moved into that range.

Plain data: the clinic's database (:mod:`rehab_app.clinic`) stores the records.
"""

from __future__ import annotations

import datetime as _dt
import re
import unicodedata
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from rehab_app.errors import InvalidInputError, Problem
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.protocols import Session
from rehab_app.subject import (
    FOREARM_RANGE_M,
    HEIGHT_RANGE_M,
    MASS_RANGE_KG,
    UPPER_ARM_RANGE_M,
    Sex,
    Subject,
)
from rehab_app.validation import parse_model

CODE_RE = re.compile(r"^[A-Z][A-Z0-9-]{0,15}$")
CODE_RULE = "must be 1-16 capital letters, digits or '-', starting with a letter (e.g. P-0001)"
CODE_PREFIX = "P-"
DEFAULT_ROM_MARGIN_DEG = 5.0
TEXT_LIMITS = {"display_name": 120, "diagnosis": 200, "notes": 5000}
"""Free-text fields of the record and their longest length, in characters."""
Side = Literal["left", "right", "both"]
SIDES: tuple[str, ...] = ("right", "left", "both")
SEXES: tuple[str, ...] = ("female", "male")


def _field_name(info: ValidationInfo) -> str:
    """The field a field validator is checking (pydantic gives it to field validators)."""
    if info.field_name is None:
        raise TypeError("a field validator called without its field's name")
    return info.field_name


def _text(value: str, limit: int, field: str) -> str:
    """Free text as typed (NFC), stripped; control characters other than line breaks and
    tabs are refused."""
    text = unicodedata.normalize("NFC", value).strip()
    bad = next((c for c in text if not (c.isprintable() or c in "\n\t")), None)
    if bad is not None:
        raise ValueError(f"must be printable text ({field} holds the control character "
                         f"{bad!r})")
    if len(text) > limit:
        raise ValueError(f"must be at most {limit} characters (got {len(text)})")
    return text


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class RangeOfMotion(_Frozen):
    """A joint's passive range of motion as measured (goniometer), in degrees."""

    from_deg: float = Field(ge=-90.0, le=180.0)
    to_deg: float = Field(ge=-90.0, le=180.0)
    measured_on: str = Field(description="Date of the measurement (YYYY-MM-DD)")

    @field_validator("measured_on")
    @classmethod
    def _date(cls, value: str) -> str:
        try:
            day = _dt.date.fromisoformat(value)
        except ValueError:
            raise ValueError("must be a date YYYY-MM-DD") from None
        if day > _dt.date.today() + _dt.timedelta(days=1):
            raise ValueError("must not be in the future")
        if day.year < 1900:
            raise ValueError("must be a date from 1900 on")
        return day.isoformat()

    @model_validator(mode="after")
    def _ordered(self) -> RangeOfMotion:
        if self.to_deg - self.from_deg < 1.0:
            raise ValueError(f"from_deg {self.from_deg:g} must be at least 1° below to_deg "
                             f"{self.to_deg:g}")
        return self

    def text(self) -> str:
        return f"{self.from_deg:g}–{self.to_deg:g}° ({self.measured_on})"


class Patient(_Frozen):
    """A patient's record (see the module docstring)."""

    code: str = Field(description="Pseudonymous code, unique in the clinic (P-0001)")
    display_name: str = Field("", description="Optional; shown next to the code")
    birth_year: int | None = Field(None, ge=1900)
    sex: Sex
    height_m: float = Field(ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1])
    mass_kg: float = Field(ge=MASS_RANGE_KG[0], le=MASS_RANGE_KG[1])
    affected_side: Side = "right"
    diagnosis: str = ""
    notes: str = ""
    upper_arm_length_m: float | None = Field(
        None, ge=UPPER_ARM_RANGE_M[0], le=UPPER_ARM_RANGE_M[1],
        description="Measured; overrides the anthropometric table")
    forearm_length_m: float | None = Field(
        None, ge=FOREARM_RANGE_M[0], le=FOREARM_RANGE_M[1],
        description="Measured; overrides the anthropometric table")
    rom_shoulder: RangeOfMotion | None = None
    rom_elbow: RangeOfMotion | None = None
    rom_margin_deg: float = Field(DEFAULT_ROM_MARGIN_DEG, ge=0.0, le=30.0,
                                  description="Protocols stay this far inside the measured "
                                  "range")

    @field_validator("code")
    @classmethod
    def _code(cls, value: str) -> str:
        if not CODE_RE.fullmatch(value):
            raise ValueError(CODE_RULE)
        return value

    @field_validator(*TEXT_LIMITS)
    @classmethod
    def _free_text(cls, value: str, info: ValidationInfo) -> str:
        name = _field_name(info)
        return _text(value, TEXT_LIMITS[name], name)

    @field_validator("birth_year")
    @classmethod
    def _born(cls, value: int | None) -> int | None:
        if value is not None and value > _dt.date.today().year:
            raise ValueError(f"must be at most {_dt.date.today().year}")
        return value

    @field_validator("rom_shoulder", "rom_elbow")
    @classmethod
    def _rom_within_the_device(cls, rom: RangeOfMotion | None,
                               info: ValidationInfo) -> RangeOfMotion | None:
        joint = _field_name(info).removeprefix("rom_")
        limits = DEFAULT_EXOSKELETON.joints[JOINT_NAMES.index(joint)]
        if rom is not None and (rom.from_deg < limits.lower_deg - 1e-9
                                or rom.to_deg > limits.upper_deg + 1e-9):
            raise ValueError(
                f"{rom.from_deg:g}–{rom.to_deg:g}° must be within the {joint} joint limits "
                f"[{limits.lower_deg:g}, {limits.upper_deg:g}]°")
        return rom

    # -- reading ------------------------------------------------------------------------------

    def rom(self, joint: str) -> RangeOfMotion | None:
        return getattr(self, f"rom_{joint}")

    @property
    def label(self) -> str:
        """The code, with the display name if there is one."""
        return f"{self.code} · {self.display_name}" if self.display_name else self.code

    def subject(self) -> Subject:
        """The arm model's input: the record's body and measured segment lengths."""
        return Subject(height_m=self.height_m, mass_kg=self.mass_kg, sex=self.sex,
                       upper_arm_length_m=self.upper_arm_length_m,
                       forearm_length_m=self.forearm_length_m)

    def allowed_deg(self, joint: str) -> tuple[float, float] | None:
        """The angles a protocol may reach at ``joint``: the measured range less the
        margin (``None``: not measured, the device's limits apply)."""
        rom = self.rom(joint)
        if rom is None:
            return None
        lo, hi = rom.from_deg + self.rom_margin_deg, rom.to_deg - self.rom_margin_deg
        return (lo, hi) if lo <= hi else (lo, lo)

    def summary(self) -> str:
        """One line: sex, height, mass, side, diagnosis, measured ranges."""
        parts = [f"{self.sex}", f"{self.height_m:.2f} m", f"{self.mass_kg:g} kg",
                 f"{self.affected_side} side"]
        if self.birth_year is not None:
            parts.insert(0, f"born {self.birth_year}")
        if self.diagnosis:
            parts.append(self.diagnosis)
        for joint in JOINT_NAMES:
            rom = self.rom(joint)
            if rom is not None:
                parts.append(f"{joint} {rom.from_deg:g}–{rom.to_deg:g}°")
        return ", ".join(parts)


def patient_from_data(data: Any, source: str | None = None, prefix: str = "") -> Patient:
    """A validated :class:`Patient`; every problem is named by field
    (:class:`InvalidInputError`; ``prefix``: where the record is in a file)."""
    return parse_model(Patient, data, prefix=prefix, source=source)


def patient_to_json_data(patient: Patient) -> dict[str, Any]:
    return patient.model_dump(mode="json")


def rom_problems(session: Session, patient: Patient) -> list[Problem]:
    """Where the session's protocol would move a joint beyond the patient's measured range
    less the margin."""
    problems: list[Problem] = []
    protocol = session.protocol
    for joint, motion in zip(JOINT_NAMES, protocol.motions(), strict=True):
        rom, allowed = patient.rom(joint), patient.allowed_deg(joint)
        if rom is None or allowed is None:  # not measured: the device's limits apply
            continue
        lo, hi = allowed
        limit = (f"{patient.code}'s measured passive range of the {joint} is "
                 f"{rom.from_deg:g}–{rom.to_deg:g}° ({rom.measured_on}); with the "
                 f"{patient.rom_margin_deg:g}° margin a protocol must stay within "
                 f"[{lo:g}, {hi:g}]°")
        if motion is None:
            continue
        for k, angle in enumerate(motion.range_deg):
            if not lo - 1e-9 <= angle <= hi + 1e-9:
                problems.append(Problem(f"protocol.{joint}.range_deg[{k}]", angle,
                                        f"goes beyond the patient's range: {limit}"))
    return problems


def start_posture_for(session: Session, patient: Patient) -> dict[str, float]:
    """The session's start posture moved, joint by joint, to the nearest angle inside the
    patient's allowed range (the arm rests there before the protocol begins)."""
    posture = session.protocol.start_posture_deg
    moved = {}
    for joint in JOINT_NAMES:
        angle = getattr(posture, joint)
        allowed = patient.allowed_deg(joint)
        moved[joint] = angle if allowed is None else min(max(angle, allowed[0]), allowed[1])
    return moved


def prepare(session: Session, patient: Patient | None) -> Session:
    """The session as run for ``patient``: its arm model from the record, the patient's
    code recorded; refused (:class:`InvalidInputError`, every problem) if the protocol
    leaves the measured range. ``None`` is a demo: the session as it is, with no code."""
    if patient is None:
        return session if not session.patient else session.with_changes(patient="")
    problems = rom_problems(session, patient)
    if problems:
        raise InvalidInputError(problems)
    protocol = session.protocol.model_dump(mode="json")
    protocol["start_posture_deg"] = start_posture_for(session, patient)
    return session.with_changes(subject=patient.subject(), patient=patient.code,
                                protocol=protocol)


__all__ = [
    "CODE_PREFIX",
    "CODE_RE",
    "DEFAULT_ROM_MARGIN_DEG",
    "SEXES",
    "SIDES",
    "Patient",
    "RangeOfMotion",
    "patient_from_data",
    "patient_to_json_data",
    "prepare",
    "rom_problems",
]
