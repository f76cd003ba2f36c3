"""How a session ended, in plain words: :func:`clinical_reason` gives a short headline
(what happened to the arm and why) and keeps the recorded reason as the technical detail.

The headlines are made by recognising the reasons the safety supervisor, the runner, the
live process and the dashboard record (``_ENDS``); a reason not recognised still gets a
headline from the status. Everything returned is plain text: escape it
(:func:`rehab_app.dashboard.text.escape`) before it goes into markdown.
"""

from __future__ import annotations

import re

from rehab_app.exoskeleton import JOINT_NAMES

# -- how a session ended ---------------------------------------------------------------------


_ENDS: tuple[tuple[re.Pattern[str], str], ...] = tuple(
    (re.compile(pattern, re.IGNORECASE), headline) for pattern, headline in (
        (r"no operator screen", "The operator screen was lost, so the arm was stopped safely."),
        (r"operator screen not responding",
         "The operator screen stopped responding, so the arm was stopped safely."),
        (r"could not be brought to rest",
         "The arm could not be brought to rest because of a software error: check the patient "
         "and the device, and please report it."),
        (r"^not brought to rest: the simulated .* sensors read it at rest",
         "The arm was still moving while its sensors read it at rest (a sensor fault?): "
         "check the patient and the device."),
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
        (r"^paused longer than",
         "The pause lasted longer than allowed, so the arm was brought to rest and the "
         "session ended."),
        (r"^duration reached$",
         "Session finished: the duration it was given was reached, and the arm was brought "
         "to rest."),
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


__all__ = ["COMPLETED", "STOPPED_SAFELY", "clinical_reason"]
