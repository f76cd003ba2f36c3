"""Protocols and sessions: the pydantic models of session files.

A **protocol** says how each joint moves: a flexion/extension between two angles
(``range_deg``, degrees), ``period_s`` per cycle, ``repetitions``, a smooth start and end
(``ramp_s``) and optional holds at both ends (``hold_s``). A **session** is a protocol
plus everything else needed to run it: subject, patient condition, controller and
gains, plant and safety options, seed. Sessions are JSON files in ``sessions/`` with a
``format_version``. A session's ``name`` is its file name (safe on every system); its
optional ``title`` is the name as a person typed it, in any script, for showing.

The reference trajectory of each joint is described in :mod:`rehab_app.trajectory`: the
cycles between the two angles inside a smooth start and end (``q_d``, ``q̇_d`` and ``q̈_d``
continuous, starting and ending at rest, as the paper's Assumption 5 asks). A joint
without a motion holds its start posture. The session lasts until the longest joint
finishes, plus ``settle_s``.

Files are read and written by :mod:`rehab_app.session_files`; the checks that need the
device and the trajectory are :mod:`rehab_app.session_checks`.
"""

from __future__ import annotations

import unicodedata
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rehab_app.controllers import AitsmcConfig, ControllerConfig
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import NAME_RE, NAME_RULE, is_reserved
from rehab_app.human import Condition, Relaxed
from rehab_app.plant import PlantOptions
from rehab_app.safety import SafetyConfig
from rehab_app.session_checks import check_session
from rehab_app.subject import Subject
from rehab_app.validation import parse_model, refusal

FORMAT_VERSION = 1

MAX_TITLE_LENGTH = 120

class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class JointMotion(_Frozen):
    """Flexion/extension of one joint."""

    range_deg: tuple[float, float] = Field(
        description="[from, to]: each cycle goes from the first angle to the second and back"
    )
    period_s: float = Field(ge=1.0, le=600.0, description="Duration of one cycle (without holds)")
    repetitions: int = Field(ge=1, le=1000)
    ramp_s: float = Field(2.0, ge=0.2, le=60.0, description="Smooth start and smooth end")
    hold_s: float = Field(0.0, ge=0.0, le=60.0, description="Hold at each end of the range")

    @model_validator(mode="after")
    def _check(self) -> JointMotion:
        a, b = self.range_deg
        if abs(b - a) < 1.0:
            raise refusal(
                "range_span", f"range_deg {list(self.range_deg)} must span at least 1° (use "
                "no motion to hold)", a=a, b=b, min=1.0)
        if 2.0 * self.ramp_s > self.active_s:
            raise refusal(
                "ramp_too_long", f"ramp_s {self.ramp_s:g} s is too long: the smooth start and "
                f"end (2 × ramp_s) must fit in repetitions × cycle = {self.active_s:g} s",
                ramp_s=self.ramp_s, active_s=self.active_s)
        return self

    @property
    def cycle_s(self) -> float:
        return self.period_s + 2.0 * self.hold_s

    @property
    def active_s(self) -> float:
        return self.repetitions * self.cycle_s


class StartPosture(_Frozen):
    shoulder: float = 0.0
    elbow: float = 0.0

    def array_deg(self) -> np.ndarray:
        return np.array([getattr(self, j) for j in JOINT_NAMES], dtype=float)


class Protocol(_Frozen):
    """The exercise: one optional :class:`JointMotion` per joint."""

    start_posture_deg: StartPosture = StartPosture()
    shoulder: JointMotion | None = None
    elbow: JointMotion | None = None
    settle_s: float = Field(1.0, ge=0.0, le=60.0, description="Rest after the last motion")

    @model_validator(mode="after")
    def _some_motion(self) -> Protocol:
        if self.shoulder is None and self.elbow is None:
            raise refusal("no_motion",
                          "a protocol needs a motion for at least one joint (shoulder, elbow)")
        return self

    def motions(self) -> tuple[JointMotion | None, ...]:
        return tuple(getattr(self, j) for j in JOINT_NAMES)

    @property
    def duration_s(self) -> float:
        return max(m.active_s for m in self.motions() if m is not None) + self.settle_s

    def summary(self) -> str:
        parts = []
        for name, m in zip(JOINT_NAMES, self.motions(), strict=True):
            if m is not None:
                a, b = m.range_deg
                hold = f", hold {m.hold_s:g} s" if m.hold_s else ""
                parts.append(f"{name} {a:g}→{b:g}° × {m.repetitions} @ {m.period_s:g} s{hold}")
        return "; ".join(parts)


class Session(_Frozen):
    """Everything a run needs; the content of a session file."""

    format_version: int = Field(FORMAT_VERSION, ge=1)
    name: str = "session"
    title: str = Field("", description="The name as typed, for showing (any script); "
                                        "empty: the name is shown")
    description: str = Field("", max_length=2000)
    protocol: Protocol
    subject: Subject = Subject()
    condition: Condition = Relaxed()
    controller: ControllerConfig = AitsmcConfig()
    plant: PlantOptions = PlantOptions()
    safety: SafetyConfig = SafetyConfig()
    seed: int = Field(0, ge=0, le=2**32 - 1)
    duration_s: float | None = Field(
        None, gt=0.0, le=86_400.0, description="Run this long instead of the protocol's length"
    )
    patient: str = Field(
        "", max_length=16, pattern=r"^([A-Z][A-Z0-9-]{0,15})?$",
        description="Code of the patient the run is for (the clinic's record); empty: a demo")

    @field_validator("name")
    @classmethod
    def _check_name(cls, name: str) -> str:
        if not NAME_RE.fullmatch(name) or ".." in name or is_reserved(name):
            raise ValueError(NAME_RULE)
        return name

    @field_validator("title")
    @classmethod
    def _check_title(cls, title: str) -> str:
        """NFC-normalised and stripped of surrounding spaces; control and other invisible
        characters (tabs, line breaks, zero-width and direction marks) are refused, since a
        title is shown on one line and two titles that look alike should be alike."""
        title = unicodedata.normalize("NFC", title)
        for k, c in enumerate(title):
            if not (c.isprintable() or c == " "):
                raise ValueError(
                    f"must be printable text on one line: character {k + 1} "
                    f"({repr(c)[1:-1]}, {unicodedata.name(c, 'a control character')}) "
                    "is not"
                )
        title = title.strip(" ")
        if len(title) > MAX_TITLE_LENGTH:
            raise ValueError(
                f"must be at most {MAX_TITLE_LENGTH} characters (it has {len(title)})"
            )
        return title

    @property
    def display_name(self) -> str:
        """What to call the session on screen and in reports: its title, or its name."""
        return self.title or self.name

    @property
    def run_duration_s(self) -> float:
        return self.duration_s if self.duration_s is not None else self.protocol.duration_s

    def summary(self) -> str:
        return (
            f"{self.protocol.summary()} | {self.controller.name} | {self.condition.summary()}"
            f" | {self.run_duration_s:g} s"
        )

    def with_changes(self, **changes: Any) -> Session:
        """A copy with some top-level fields replaced, validated again."""
        data = self.model_dump(mode="json")
        for key, value in changes.items():
            data[key] = value.model_dump(mode="json") if isinstance(value, BaseModel) else value
        session = parse_model(Session, data)
        check_session(session)
        return session


def describe(session: Session) -> str:
    """A one-line plain description of ``session`` made from its own values: subject,
    condition, protocol and controller (what a saved session's ``description`` says, so
    that it never describes other values than the file holds)."""
    subject = session.subject
    return (
        f"Subject {subject.height_m:g} m, {subject.mass_kg:g} kg, {subject.sex}; "
        f"condition {session.condition.summary()}; {session.protocol.summary()}; "
        f"controller {session.controller.name}."
    )


def paper_reproduction() -> Session:
    """The paper's experiment as closely as the text allows (the embedded default).

    Section 4 gives the subject (1.69 m, 73 kg), the gains, 1 kHz and RK4, and shows
    sinusoidal flexion/extension of the shoulder and elbow from the hanging posture; the
    amplitudes and the period are read off figures 2–4 only approximately: shoulder
    0°→60°, elbow 5°→85°, 10 s per cycle.

    The controller is the robust ``aitsmc`` (:mod:`rehab_app.controllers.aitsmc`): the
    paper's own adaptation law (``aitsmc-paper``) starts to chatter at about 18 s in a
    1 kHz loop and the supervisor stops it; run it with ``--controller aitsmc-paper`` to
    see that.
    """
    return Session(
        name="paper-reproduction",
        description=(
            "The paper's experiment (section 4): shoulder and elbow flexion/extension, "
            "1.69 m / 73 kg subject, AITSMC with p = 9, q = 7 (erratum E1) and the robust "
            "law for a 1 kHz loop with real sensors: a faster sliding surface (alpha = 10, "
            "beta = 25 where the paper has 3 and 1), the layer sized from the sampling "
            "limit and no adaptation inside it; use --controller aitsmc-paper for the "
            "paper's own law and gains."
        ),
        protocol=Protocol(
            shoulder=JointMotion(range_deg=(0.0, 60.0), period_s=10.0, repetitions=3, ramp_s=2.0),
            elbow=JointMotion(range_deg=(5.0, 85.0), period_s=10.0, repetitions=3, ramp_s=2.0),
        ),
    )

