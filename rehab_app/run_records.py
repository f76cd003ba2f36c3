"""What the clinic's index knows of a run, read from its run folder: the session, the
outcome and, per joint, the repetitions done, the range reached, the error, the peak torque
and the patient's resistance; and the therapist's note kept beside it."""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import pathlib
from dataclasses import dataclass
from typing import Any

from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import read_json_file
from rehab_app.run_folders import run_state
from rehab_app.session_files import session_from_data
from rehab_app.trajectory import repetitions_done

NOTE_FILE = "therapist-note.json"
"""A therapist's note on a run, kept in its folder (the database indexes it)."""


@dataclass(frozen=True)
class JointResult:
    joint: str
    repetitions: int | None
    repetitions_planned: int | None
    range_deg: tuple[float | None, float | None]
    rmse_deg: float | None
    peak_torque_nm: float | None
    resistance_nm: float | None


@dataclass(frozen=True)
class RunRecord:
    """One indexed run: what a history table shows."""

    folder: pathlib.Path
    patient: str | None
    session_name: str
    protocol: str
    started_at: str
    duration_s: float | None
    status: str
    reason: str
    emergency_stops: int
    paused_s: float | None
    note: str
    joints: tuple[JointResult, ...]

    @property
    def day(self) -> str:
        return self.started_at[:10]

    def joint(self, name: str) -> JointResult | None:
        return next((j for j in self.joints if j.joint == name), None)


def note_text(note: str) -> str:
    """A therapist's note as stored: stripped, at most 5000 characters."""
    if not isinstance(note, str):
        raise InvalidInputError.single("note", note, "must be text")
    text = note.strip()
    if len(text) > 5000:
        raise InvalidInputError.single("note", f"{len(text)} characters",
                                       "must be at most 5000 characters")
    return text


def _number(values: Any, i: int) -> float | None:
    if isinstance(values, tuple) and i < len(values):
        value = values[i]
        if isinstance(value, int | float) and not isinstance(value, bool) \
                and math.isfinite(value):
            return float(value)
    return None


def read_note(folder: pathlib.Path) -> str:
    """The therapist's note kept in a run folder ("" if none, or unreadable)."""
    with contextlib.suppress(InvalidInputError, KeyError, TypeError, OSError):
        stored = read_json_file(pathlib.Path(folder) / NOTE_FILE)["note"]
        if isinstance(stored, str):
            return stored
    return ""


def run_from_folder(folder: pathlib.Path) -> RunRecord | None:
    """What the index holds of one run folder, read from its files (``None``: its session
    cannot be read); a damaged one (:func:`rehab_app.run_folders.run_state`) is indexed
    as such, with why."""
    try:
        data = read_json_file(folder / "session.json")
        session = session_from_data(data["session"])
    except (InvalidInputError, KeyError, TypeError):
        return None
    info = run_state(folder)
    metrics = info.metrics
    started = data.get("started_at") if isinstance(data.get("started_at"), str) else None
    if started is None:
        started = _dt.datetime.fromtimestamp((folder / "session.json").stat().st_mtime) \
            .astimezone().isoformat(timespec="seconds")
    reason = metrics.reason or info.problem or ""
    stops = sum(1 for e in metrics.events if e.get("kind") == "emergency stop")
    protocol_t = metrics.protocol_t_s
    done = (repetitions_done(session.protocol, float(protocol_t), session.plant.dt_s)
            if isinstance(protocol_t, int | float) else [None] * len(JOINT_NAMES))
    reached = metrics.range_reached_deg
    joints = []
    for i, (joint, motion) in enumerate(zip(JOINT_NAMES, session.protocol.motions(),
                                            strict=True)):
        pair = reached[i] if reached is not None and i < len(reached) else None
        joints.append(JointResult(
            joint=joint,
            repetitions=done[i],
            repetitions_planned=None if motion is None else motion.repetitions,
            range_deg=(_number(pair, 0), _number(pair, 1)),
            rmse_deg=_number(metrics.rmse_deg, i),
            peak_torque_nm=_number(metrics.peak_torque_nm, i),
            resistance_nm=_number(metrics.resistance_nm, i),
        ))
    note = read_note(folder)
    paused = metrics.paused_s
    duration = metrics.duration_s
    return RunRecord(
        folder=folder,
        patient=session.patient or None,
        session_name=session.name,
        protocol=session.protocol.summary(),
        started_at=started,
        duration_s=float(duration) if isinstance(duration, int | float) else None,
        status=info.status,
        reason=str(reason),
        emergency_stops=stops,
        paused_s=float(paused) if isinstance(paused, int | float) else None,
        note=note,
        joints=tuple(joints),
    )


__all__ = ["NOTE_FILE", "JointResult", "RunRecord", "note_text", "read_note", "run_from_folder"]
