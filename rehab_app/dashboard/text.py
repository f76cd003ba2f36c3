"""What the panels say: status, progress, problems, metrics and run summaries as markdown.

The words are for a therapist (:mod:`rehab_app.dashboard.messages`); the technical
detail stays one click away (an HTML disclosure, or a tooltip). viser renders markdown
with raw HTML, so every piece of text that comes from a user or a file (names, values,
reasons) goes through :func:`escape`. Angles are in degrees, torques in N·m, times in s.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from rehab_app.dashboard.control import SILENT_WARNING_S, Latch, Takeover, client_name
from rehab_app.dashboard.endings import clinical_reason
from rehab_app.dashboard.fields import field_for_problem
from rehab_app.dashboard.messages import is_type_refusal, plain_problem
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import Problem
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import Metrics, PerJoint, ran_as_planned
from rehab_app.protocols import Protocol, Session
from rehab_app.recording import RunInfo

RED = "#c92a2a"
ORANGE = "#d9480f"
GREEN = "#2b8a3e"

STATUS_COLORS = {
    Status.COMPLETED: GREEN,
    Status.STOPPED: ORANGE,
    Status.STOPPING: ORANGE,
    Status.FAULT: RED,
}

SECTIONS = ("session", "protocol", "controller")
"""Folders that show problems not shown at an input: the protocol's, the gains'
(``controller``), the rest."""


def escape(text: Any) -> str:
    """Text safe inside viser's markdown: no HTML, no table or emphasis markup."""
    return html.escape(str(text)).replace("|", "&#124;").replace("*", "&#42;")


def colored(text: str, color: str) -> str:
    return f'<span style="color:{color}">{text}</span>'


def details(summary: str, body: str) -> str:
    """A disclosure: ``summary`` shown, ``body`` (already escaped) on a click."""
    return (f"<details><summary>{summary}</summary>"
            f'<div style="font-size:0.85em">{body}</div></details>')


def number(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}"


# -- problems --------------------------------------------------------------------------------


def field_problems(problems: tuple[Problem, ...],
                   controller: str) -> tuple[dict[str, tuple[str, str]], dict[str, str]]:
    """The problems, sorted: ``(by input key: (plain words, technical line)``, ``by
    section: markdown`` for those that belong to no input)."""
    by_field: dict[str, tuple[str, str]] = {}
    lines: dict[str, list[str]] = {section: [] for section in SECTIONS}
    paths = [p.field for p in problems]
    for problem in problems:
        # A union's "not a number" next to an error about one of its items is noise.
        if is_type_refusal(problem) and any(
            other.startswith(problem.field + "[") for other in paths
        ):
            continue
        field = field_for_problem(problem.field, controller)
        plain = plain_problem(problem, field)
        if field is not None:
            if field.key not in by_field:
                by_field[field.key] = (plain, str(problem))
            continue
        root = problem.field.split(".")[0].split("[")[0]
        section = root if root in SECTIONS else "session"
        lines[section].append(f'<span title="{escape(problem)}">⚠ {escape(plain)}</span>')
    sections = {
        section: colored("  \n".join(found), RED) if found else ""
        for section, found in lines.items()
    }
    return by_field, sections


def upload_problems(problems: tuple[Problem, ...]) -> str:
    """Every problem of a refused file, one per line, in plain words."""
    lines = []
    for problem in problems:
        field = field_for_problem(problem.field, "")
        lines.append(f"- {escape(plain_problem(problem, field))}  \n"
                     f'  <span style="font-size:0.8em;color:#868e96">'
                     f"{escape(problem)}</span>")
    return "\n".join(lines)


# -- status and progress ---------------------------------------------------------------------


PAUSE_REMINDER_S = 15.0
"""A pause is reminded of this long before its limit brings the arm to rest."""


def status_text(snapshot: Snapshot | None, valid: bool, pausing: bool = False,
                latch: Latch | None = None, pause_left_s: float | None = None) -> str:
    """The status: ready / not ready before a run; then the run's state (a pause
    ``pause_left_s`` from its limit reminded in its last :data:`PAUSE_REMINDER_S`); at
    its end a clinical headline with the technical reason behind a disclosure. A latched
    emergency stop comes first, whatever else is true."""
    lines = []
    if latch is not None:
        lines.append(colored(f"**Emergency stop** (pressed on {escape(client_name(latch.by))}):"
                             " the arm is stopped and held. Acknowledge to continue.", RED))
    if snapshot is None:
        if latch is None:
            lines.append("**Ready**" if valid else
                         colored("**Not ready**: fix the fields marked in red", RED))
        return "  \n".join(lines)
    status = snapshot.status
    if not status.finished:
        if status == Status.STOPPING:
            lines.append(colored("**Stopping safely…**", ORANGE))
        elif status == Status.PAUSED:
            lines.append("**Paused**: the arm is held")
            if pause_left_s is not None and pause_left_s <= PAUSE_REMINDER_S:
                left = max(0, math.ceil(pause_left_s))
                lines.append(colored(f"**Resume within {left} s**, or the arm is brought to "
                                     "rest and the session ends", ORANGE))
        elif pausing:
            lines.append("**Pausing…**")
        else:
            lines.append("**Running**")
        return "  \n".join(lines)
    headline, detail = clinical_reason(snapshot.reason, status.value)
    if latch is None or "emergency stop" not in (snapshot.reason or "").lower():
        planned = ran_as_planned(status.value, snapshot.reason)  # e.g. its duration reached
        color = GREEN if planned else STATUS_COLORS.get(status)
        text = f"**{escape(headline)}**"
        lines.append(colored(text, color) if color else text)
    technical = []
    if detail:
        technical.append(escape(detail))
    if snapshot.run_dir is not None:
        technical.append(f"Recorded in <code>{escape(snapshot.run_dir.name)}</code>")
    if technical:
        lines.append(details("Details", "<br>".join(technical)))
    return "  \n".join(lines)


def watchdog_text(without_operator_s: float | None, timeout_s: float,
                  silent_s: float | None = None) -> str:
    """The warning while a running session has no operator screen, or one that has been
    silent for :data:`~rehab_app.dashboard.control.SILENT_WARNING_S` or more."""
    if without_operator_s is not None:
        left = max(0.0, timeout_s - without_operator_s)
        return colored(f"**No operator screen**: the session stops in {math.ceil(left):d} s "
                       "unless a screen takes control", RED)
    if silent_s is not None and silent_s >= SILENT_WARNING_S:
        left = max(0.0, timeout_s - silent_s)
        return colored(f"**Operator screen not responding**: the session stops in "
                       f"{math.ceil(left):d} s unless it responds again", RED)
    return ""


def repetitions(protocol: Protocol, t_s: float) -> dict[str, tuple[int, int]]:
    """Per moving joint: the repetition under way at protocol time ``t_s`` and how many."""
    done = {}
    for joint in JOINT_NAMES:
        motion = getattr(protocol, joint)
        if motion is None:
            continue
        k = min(int(max(t_s, 0.0) // motion.cycle_s) + 1, motion.repetitions)
        done[joint] = (k, motion.repetitions)
    return done


def progress_text(snapshot: Snapshot, session: Session) -> str:
    """Each joint's repetition, and the time left."""
    parts = [f"{joint.capitalize()} {k}/{n}"
             for joint, (k, n) in repetitions(session.protocol, snapshot.protocol_t_s).items()]
    left = max(0.0, snapshot.duration_s - snapshot.protocol_t_s)
    if snapshot.status.finished:
        parts.append(f"{snapshot.protocol_t_s:.0f} s of {snapshot.duration_s:.0f} s")
    else:
        parts.append(f"{left:.0f} s left")
    return " · ".join(parts)


def role_text(client: int, operator: int | None, takeover: Takeover | None) -> str:
    """Who operates, as this screen sees it."""
    if operator == client:
        text = "You operate this session from this screen."
        if takeover is not None:
            text += colored(f" {escape(client_name(takeover.by))} asks to take control.",
                            ORANGE)
        return text
    if operator is None:
        return colored("Nobody operates: take control to run a session.", ORANGE)
    text = f"Viewing: {escape(client_name(operator))} operates."
    if takeover is not None and takeover.by == client:
        text += " Waiting for its answer…"
    return text


def protocol_summary(session: Session | None) -> str:
    if session is None:
        return ""
    return f"Duration {session.run_duration_s:g} s: {escape(session.protocol.summary())}"


def loaded_note(source: str, unsaved: bool, invalid_files: tuple[str, ...]) -> str:
    """What is loaded, whether it has been changed since, and the files not offered."""
    text = f"Loaded: **{escape(source)}**"
    if unsaved:
        text += " " + colored("● unsaved changes", ORANGE)
    lines = [text]
    if invalid_files:
        lines.append(colored(
            "Invalid files in the sessions folder (not offered): "
            + ", ".join(escape(name) for name in invalid_files), RED))
    return "  \n".join(lines)


# -- metrics ---------------------------------------------------------------------------------


def _row(label: str, values: PerJoint | None, significant: bool = False) -> str:
    """One table row per joint, to 2 decimals; ``significant``: values below 0.01 to 3
    significant digits (tracking errors of a few thousandths of a degree are not 0.00)."""
    cells = [(f"{v:.3g}" if significant and isinstance(v, int | float) and 0 < abs(v) < 0.01
              else number(v)) for v in (values or [None] * len(JOINT_NAMES))]
    return f"| {label} | " + " | ".join(cells) + " |"


def joint_table(metrics: Metrics) -> list[str]:
    """RMSE and max error (deg) and peak torque (N·m) per joint, as table rows."""
    return [
        "| | " + " | ".join(JOINT_NAMES) + " |",
        "|:--|" + "--:|" * len(JOINT_NAMES),
        _row("RMSE (°)", metrics.rmse_deg, significant=True),
        _row("largest error (°)", metrics.max_abs_error_deg, significant=True),
        _row("peak torque (N·m)", metrics.peak_torque_nm),
    ]


def paused_line(metrics: Metrics) -> str:
    paused = metrics.paused_s
    if not paused:
        return ""
    return (f"Paused {paused:.1f} s in all (tracking is measured while the arm moves "
            "only).")


def live_metrics(snapshot: Snapshot) -> str:
    """Metrics so far."""
    lines = [*joint_table(snapshot.metrics)]
    paused = paused_line(snapshot.metrics)
    if paused:
        lines += ["", paused]
    return "\n".join(lines)


def final_metrics(metrics: Metrics) -> str:
    """The record's metrics at the end."""
    lines = [*joint_table(metrics)]
    paused = paused_line(metrics)
    if paused:
        lines += ["", paused]
    return "\n".join(lines)


def loop_text(snapshot: Snapshot | None, metrics: Metrics | None = None) -> str:
    """The 1 kHz loop's timing (the engineer's view), live or at the end."""
    if metrics is not None:
        wall = metrics.wall_time_s or 0.0
        steps = metrics.steps or 0
        text = (f"Final: {metrics.duration_s or 0.0:.1f} s simulated in {wall:.1f} s "
                f"wall time ({steps / wall if wall else 0.0:.0f} steps/s)")
        lag = metrics.lag
        if lag:
            text += (f"; lag p50 {1000.0 * lag.get('p50_s', 0.0):.1f} ms, "
                     f"p99 {1000.0 * lag.get('p99_s', 0.0):.1f} ms, "
                     f"max {1000.0 * lag.get('max_s', 0.0):.1f} ms")
        bus = metrics.bus
        if bus and bus.get("cycles"):  # a run over a device's drives
            text += (f"  \nBus (SYNC → TPDOs → RPDO): median "
                     f"{1000.0 * bus.get('round_trip_median_s', 0.0):.2f} ms, p95 "
                     f"{1000.0 * bus.get('round_trip_p95_s', 0.0):.2f} ms, max "
                     f"{1000.0 * bus.get('round_trip_max_s', 0.0):.2f} ms; "
                     f"{bus.get('late_cycles', 0):g} late of {bus.get('cycles', 0):g} cycles")
        warnings = metrics.warnings
        if warnings:
            text += f"  \n{len(warnings)} warning(s); last: {escape(warnings[-1]['message'])}"
        return text
    if snapshot is None:
        return "No session yet."
    text = (f"Loop: {snapshot.t_s:.1f} s simulated, lag behind wall clock "
            f"{1000.0 * snapshot.lag_s:.1f} ms, {snapshot.steps_per_s:.0f} steps/s")
    if snapshot.warnings:
        t, message = snapshot.warnings[-1]
        text += (f"  \n{len(snapshot.warnings)} warning(s); last at {t:.1f} s: "
                 f"{escape(message)}")
    return text


def run_summary(run: RunInfo) -> str:
    """One recorded run: name, outcome in plain words, its per-joint metrics."""
    if run.damaged:
        return colored(f"**{escape(run.label)}**: damaged — {escape(run.problem)}", RED)
    m = run.metrics
    reason = m.fault_reason or m.stop_reason
    if run.status == "incomplete":
        headline = "Interrupted: the record has no end"
    else:
        headline, _ = clinical_reason(reason, run.status)
    text = f"**{escape(run.name)}**: {escape(headline)}"
    if reason:
        text += "  \n" + details("Details", escape(reason))
    if m.rmse_deg is not None:
        text += "\n\n" + "\n".join(joint_table(m))
    return text
