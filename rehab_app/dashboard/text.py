"""What the panels say: status, progress, problems, metrics and run summaries as markdown.

viser renders markdown with raw HTML, so every piece of text that comes from a user or a
file (names, values, reasons) goes through :func:`escape`. Angles are in degrees,
torques in N·m, times in s.
"""

from __future__ import annotations

import html
from typing import Any

import numpy as np

from rehab_app.dashboard.fields import describe, field_for_problem
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import Problem
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session
from rehab_app.recording import RunInfo

RED = "#e03131"
ORANGE = "#e8590c"
GREEN = "#2f9e44"

STATUS_COLORS = {
    Status.COMPLETED: GREEN,
    Status.STOPPED: ORANGE,
    Status.STOPPING: ORANGE,
    Status.FAULT: RED,
}

SECTIONS = ("session", "protocol", "controller")
"""Folders that show problems: the protocol's, the gains' (``controller``), the rest."""


def escape(text: Any) -> str:
    """Text safe inside viser's markdown: no HTML, no table or emphasis markup."""
    return html.escape(str(text)).replace("|", "&#124;").replace("*", "&#42;")


def colored(text: str, color: str) -> str:
    return f'<span style="color:{color}">{text}</span>'


def number(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}"


# -- problems --------------------------------------------------------------------------------


def problem_sections(problems: tuple[Problem, ...], controller: str) -> dict[str, str]:
    """The problems as red lines under the folder that holds each one's input, each
    naming the input, the field path, the value and what is allowed."""
    lines: dict[str, list[str]] = {section: [] for section in SECTIONS}
    paths = [p.field for p in problems]
    for problem in problems:
        # A union's "not a number" next to an error about one of its items is noise.
        if "valid number" in problem.allowed and any(
            other.startswith(problem.field + "[") for other in paths
        ):
            continue
        root = problem.field.split(".")[0].split("[")[0]
        section = root if root in SECTIONS else "session"
        field = field_for_problem(problem.field, controller)
        label = describe(field) if field is not None else problem.field or "file"
        lines[section].append(f"⚠ **{escape(label)}**: {escape(problem)}")
    return {
        section: colored("  \n".join(found), RED) if found else ""
        for section, found in lines.items()
    }


# -- status and progress ---------------------------------------------------------------------


def status_text(snapshot: Snapshot | None, valid: bool, pausing: bool = False) -> str:
    """The status line: ready / not ready before a run; then the run's status, its
    reason and, once finished, its run folder."""
    if snapshot is None:
        if valid:
            return "**Status: ready**"
        return colored("**Status: not ready**: fix the fields marked below", RED)
    status = snapshot.status
    label = "pausing" if status == Status.RUNNING and pausing else status.value
    text = f"**Status: {label}**"
    if snapshot.reason:
        text += f" — {escape(snapshot.reason)}"
    if status.finished and snapshot.run_dir is not None:
        text += f"  \nRecorded in `{escape(snapshot.run_dir.name)}`"
    color = STATUS_COLORS.get(status)
    return colored(text, color) if color else text


def progress_text(snapshot: Snapshot) -> str:
    k, n = snapshot.repetition
    return (f"Repetition {k}/{n} · {snapshot.protocol_t_s:.1f} s / "
            f"{snapshot.duration_s:.1f} s")


def protocol_summary(session: Session | None) -> str:
    if session is None:
        return ""
    return f"Duration {session.run_duration_s:g} s: {escape(session.protocol.summary())}"


def files_note(source: str, invalid_files: tuple[str, ...]) -> str:
    lines = [f"Loaded: {escape(source)}"]
    if invalid_files:
        lines.append(colored(
            "Invalid files in the sessions folder (not offered): "
            + ", ".join(escape(name) for name in invalid_files), RED))
    return "  \n".join(lines)


# -- metrics ---------------------------------------------------------------------------------


def _row(label: str, values: list[Any] | None) -> str:
    cells = [number(v) for v in (values or [None] * len(JOINT_NAMES))]
    return f"| {label} | " + " | ".join(cells) + " |"


def joint_table(metrics: dict[str, Any]) -> list[str]:
    """RMSE and max error (deg) and peak torque (N·m) per joint, as table rows."""
    return [
        "| | " + " | ".join(JOINT_NAMES) + " |",
        "|:--|" + "--:|" * len(JOINT_NAMES),
        _row("RMSE (deg)", metrics.get("rmse_deg")),
        _row("max &#124;e&#124; (deg)", metrics.get("max_abs_error_deg")),
        _row("peak &#124;u&#124; (N·m)", metrics.get("peak_torque_nm")),
    ]


def live_metrics(snapshot: Snapshot) -> str:
    """Metrics so far and the loop's health: simulated-time lag behind the wall clock
    and steps per second."""
    lines = [*joint_table(snapshot.metrics), ""]
    lines.append(
        f"Loop: {snapshot.t_s:.1f} s simulated, lag behind wall clock "
        f"{1000.0 * snapshot.lag_s:.1f} ms, {snapshot.steps_per_s:.0f} steps/s"
    )
    if snapshot.warnings:
        t, message = snapshot.warnings[-1]
        lines.append(f"  \n{len(snapshot.warnings)} warning(s); last at {t:.1f} s: "
                     f"{escape(message)}")
    return "\n".join(lines)


def final_metrics(metrics: dict[str, Any]) -> str:
    """The record's metrics at the end: tracking, torque, and the lag statistics."""
    lines = [*joint_table(metrics), ""]
    wall = metrics.get("wall_time_s") or 0.0
    steps = metrics.get("steps", 0)
    loop = (
        f"Final: {metrics.get('duration_s', 0.0):.1f} s simulated in {wall:.1f} s wall time"
        f" ({steps / wall if wall else 0.0:.0f} steps/s)"
    )
    lag = metrics.get("lag")
    if lag:
        loop += (f"; lag p50 {1000.0 * lag.get('p50_s', 0.0):.1f} ms, "
                 f"p99 {1000.0 * lag.get('p99_s', 0.0):.1f} ms, "
                 f"max {1000.0 * lag.get('max_s', 0.0):.1f} ms")
    lines.append(loop)
    warnings = metrics.get("warnings") or []
    if warnings:
        lines.append(f"  \n{len(warnings)} warning(s); last: "
                     f"{escape(warnings[-1]['message'])}")
    return "\n".join(lines)


def run_summary(run: RunInfo) -> str:
    """One recorded run: name, status, reason and its per-joint metrics."""
    if run.damaged:
        return colored(f"**{escape(run.label)}**: damaged — {escape(run.problem)}", RED)
    m = run.metrics
    reason = m.get("fault_reason") or m.get("stop_reason")
    text = f"**{escape(run.name)}**: {escape(run.status)}"
    if reason:
        text += f" — {escape(reason)}"
    if "rmse_deg" in m:
        text += "\n\n" + "\n".join(joint_table(m))
    return text
