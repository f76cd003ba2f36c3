"""Protocols and sessions: pydantic models, their files, and the reference trajectories.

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
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import unicodedata
from typing import Any, TypeVar

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from rehab_app.controllers import AitsmcConfig, ControllerConfig
from rehab_app.errors import MISSING, WHOLE, InvalidInputError, Problem
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.files import (
    NAME_RE,
    NAME_RULE,
    display_name,
    inside,
    is_reserved,
    read_json_file,
    write_json,
)
from rehab_app.human import Condition, Relaxed
from rehab_app.plant import PlantOptions
from rehab_app.safety import SafetyConfig, loosening, over
from rehab_app.subject import Subject
from rehab_app.trajectory import peaks

BaseModelT = TypeVar("BaseModelT", bound=BaseModel)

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
            raise ValueError(
                f"range_deg {list(self.range_deg)} must span at least 1° (use no motion to hold)"
            )
        if 2.0 * self.ramp_s > self.active_s:
            raise ValueError(
                f"ramp_s {self.ramp_s:g} s is too long: the smooth start and end (2 × ramp_s) "
                f"must fit in repetitions × cycle = {self.active_s:g} s"
            )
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
            raise ValueError("a protocol needs a motion for at least one joint (shoulder, elbow)")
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
        return session_from_data(data)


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


# -- validation ------------------------------------------------------------------------------


def check_session(session: Session) -> None:
    """Checks that need the device and the trajectory (pydantic has done the rest).

    - the session's safety settings only tighten the device profile's;
    - the start posture and every range inside the device's hard joint limits;
    - peak reference speed and acceleration under the session's safety limits.
    """
    from rehab_app.device import current

    device = current()
    problems: list[Problem] = loosening(device.safety, session.safety)
    if problems:
        raise InvalidInputError(problems)
    limits = DEFAULT_EXOSKELETON.joints
    protocol = session.protocol
    posture = protocol.start_posture_deg
    for name, joint in zip(JOINT_NAMES, limits, strict=True):
        value = getattr(posture, name)
        if not joint.lower_deg <= value <= joint.upper_deg:
            problems.append(
                Problem(
                    f"protocol.start_posture_deg.{name}", value,
                    f"must be within the {name} joint limits [{joint.lower_deg:g}, "
                    f"{joint.upper_deg:g}] deg",
                )
            )
    for name, joint, motion in zip(JOINT_NAMES, limits, protocol.motions(), strict=True):
        if motion is None:
            continue
        for k, value in enumerate(motion.range_deg):
            if not joint.lower_deg <= value <= joint.upper_deg:
                problems.append(
                    Problem(
                        f"protocol.{name}.range_deg[{k}]", value,
                        f"must be within the {name} joint limits [{joint.lower_deg:g}, "
                        f"{joint.upper_deg:g}] deg",
                    )
                )
    if problems:
        raise InvalidInputError(problems)

    safety = over(device.safety, session.safety)
    peak = peaks(protocol)
    peak_speed = np.degrees(peak.speed_rad_s)
    peak_accel = np.degrees(peak.acceleration_rad_s2)
    for i, name in enumerate(JOINT_NAMES):
        if peak_speed[i] > safety.max_reference_speed_deg_s:
            problems.append(
                Problem(
                    f"protocol.{name}.period_s", getattr(protocol, name).period_s,
                    f"gives a peak speed of {peak_speed[i]:.1f}°/s; the limit "
                    f"(safety.max_reference_speed_deg_s) is "
                    f"{safety.max_reference_speed_deg_s:g}°/s: use a longer period, a "
                    "smaller range or a longer ramp",
                )
            )
        elif peak_accel[i] > safety.max_reference_accel_deg_s2:
            problems.append(
                Problem(
                    f"protocol.{name}.period_s", getattr(protocol, name).period_s,
                    f"gives a peak acceleration of {peak_accel[i]:.1f}°/s²; the limit "
                    f"(safety.max_reference_accel_deg_s2) is "
                    f"{safety.max_reference_accel_deg_s2:g}°/s²: use a longer period or ramp",
                )
            )
    if problems:
        raise InvalidInputError(problems)


def soft_limits_rad(session: Session) -> tuple[np.ndarray, np.ndarray]:
    """Range-of-motion window of a session: its range and start posture ± the margin."""
    from rehab_app.device import limits_of

    margin = limits_of(session).soft_limit_margin_deg
    protocol = session.protocol
    lower, upper = [], []
    for name, motion in zip(JOINT_NAMES, protocol.motions(), strict=True):
        angles = [getattr(protocol.start_posture_deg, name)]
        if motion is not None:
            angles += list(motion.range_deg)
        lower.append(min(angles) - margin)
        upper.append(max(angles) + margin)
    return np.radians(lower), np.radians(upper)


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
        ctx = err.get("ctx", {})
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
            if message not in merged[path].allowed:
                merged[path].allowed += f", or {message}"
        else:
            merged[path] = Problem(path, value, message)
    return list(merged.values())


def parse_model(model: type[BaseModelT], data: Any, prefix: str = "",
                source: str | None = None) -> BaseModelT:
    """Validate ``data`` (parsed JSON, or the same built in Python) as ``model``, strictly:
    as JSON text, so that ``true`` is not a number and ``"10"`` not an integer. Errors are
    an :class:`InvalidInputError` whose field paths start with ``prefix``."""
    try:
        return model.model_validate_json(_json_text(data))
    except ValidationError as exc:
        problems = pydantic_problems(exc, data)
        if prefix:
            for p in problems:
                p.field = f"{prefix}.{p.field}" if p.field else prefix
        raise InvalidInputError(problems, source=source) from None


def _json_text(data: Any) -> str:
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


# -- files -----------------------------------------------------------------------------------


def session_from_data(data: Any, source: str | None = None) -> Session:
    """Validate parsed JSON as a :class:`Session`; every problem names its field."""
    if not isinstance(data, dict):
        raise InvalidInputError.single(
            "(file)", type(data).__name__, "must be a JSON object (a session)", source=source
        )
    version = data.get("format_version", MISSING)
    if version is MISSING:
        raise InvalidInputError.single(
            "format_version", MISSING, f"this software reads format_version {FORMAT_VERSION}",
            source=source,
        )
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InvalidInputError.single(
            "format_version", version, f"must be the integer {FORMAT_VERSION}", source=source
        )
    if version > FORMAT_VERSION:
        raise InvalidInputError.single(
            "format_version", version,
            f"is newer than this software reads ({FORMAT_VERSION}): upgrade rehab_app",
            source=source,
        )
    try:
        session = Session.model_validate_json(_json_text(data))
    except ValidationError as exc:
        raise InvalidInputError(pydantic_problems(exc, data), source=source) from None
    try:
        check_session(session)
    except InvalidInputError as exc:  # the session's, unless it is the device profile's
        if exc.source is not None:
            raise
        raise InvalidInputError(exc.problems, source=source) from None
    return session


def load_session(path: pathlib.Path | str) -> Session:
    """Read, parse and fully validate a session file."""
    path = pathlib.Path(path)
    return session_from_data(read_json_file(path), source=str(path))


def session_to_json_data(session: Session) -> dict[str, Any]:
    """The session as JSON data; an empty title is left out, so that a session without
    one is written as it was before titles existed."""
    data = session.model_dump(mode="json", exclude_none=True)
    if not data.get("title"):
        data.pop("title", None)
    return data


def save_session(
    session: Session, folder: pathlib.Path, name: str | None = None, overwrite: bool = False
) -> pathlib.Path:
    """Write ``session`` atomically as ``folder/<name>.json`` and return the path.

    Raises :class:`FileExistsError` if the file exists and ``overwrite`` is false.
    """
    name = name if name is not None else session.name
    path = inside(pathlib.Path(folder), name, ".json")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    if session.name != name:
        session = session.model_copy(update={"name": name})
    check_session(session)
    write_json(path, session_to_json_data(session))
    return path


@dataclasses.dataclass(frozen=True)
class SessionFile:
    """One entry of a sessions folder: a valid session, or why it is not."""

    path: pathlib.Path
    session: Session | None
    error: str | None

    @property
    def name(self) -> str:
        """The file's name without ``.json``, as text that can be shown anywhere."""
        return display_name(self.path.stem)


def list_sessions(folder: pathlib.Path) -> list[SessionFile]:
    """Every ``*.json`` in ``folder``, sorted by name, each loaded or with its error."""
    entries = []
    try:
        paths = sorted(pathlib.Path(folder).glob("*.json"))
    except OSError:
        return []
    for path in paths:
        try:
            entries.append(SessionFile(path, load_session(path), None))
        except InvalidInputError as exc:
            entries.append(SessionFile(path, None, str(exc)))
    return entries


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

