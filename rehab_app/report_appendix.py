"""The session report's appendix, for engineers: the session's settings (subject,
condition, controller and gains, seed, duration, computation, software), the metrics
table per joint, the supervisor's warnings and the events with who asked for them.
"""

from __future__ import annotations

from typing import Any

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import Metrics
from rehab_app.report_data import RunRecord
from rehab_app.report_page import escape, number, row_table

_METRIC_ROWS = (
    ("rmse_deg", "RMSE", "°", 3),
    ("rmse_steady_deg", "RMSE after the first cycle", "°", 3),
    ("first_cycle_max_error_deg", "Max |error| in the first cycle", "°", 3),
    ("max_abs_error_deg", "Max |error|", "°", 3),
    ("peak_torque_nm", "Peak |torque|", "N·m", 2),
    ("rms_torque_nm", "RMS torque", "N·m", 2),
    ("chattering_rms_nm", "Chattering (RMS of the alternating part of u)", "N·m", 3),
    ("chattering_nm_per_s", "Total variation of u per second", "N·m/s", 1),
    ("energy_j", "Energy ∫|u·q̇|dt", "J", 2),
)
_SESSION_METRIC_ROWS = (
    ("paused_s", "Time held paused", "s", 2),
    ("pauses", "Pauses", "", 0),
)
"""Metrics of the whole session (one value, not one per joint)."""


def _metrics_table(metrics: Metrics) -> str:
    joints = metrics.joints
    head = "".join(f"<th>{escape(j)}</th>" for j in joints)
    rows = []
    for key, label, unit, digits in _METRIC_ROWS:
        values = getattr(metrics, key)
        if values is None:
            continue
        cells = "".join(f"<td>{number(v, digits)}</td>" for v in values)
        rows.append(f"<tr><th scope='row'>{escape(label)}</th><td>{escape(unit)}</td>{cells}</tr>")
    for key, label, unit, digits in _SESSION_METRIC_ROWS:
        if (value := getattr(metrics, key)) is not None:
            rows.append(f"<tr><th scope='row'>{escape(label)}</th><td>{escape(unit)}</td>"
                        f"<td colspan='{len(joints)}'>{number(value, digits)}</td></tr>")
    if not rows:
        return "<p>No metrics: no samples were recorded.</p>"
    return (f"<table class='metrics'><thead><tr><th>metric</th><th>unit</th>{head}</tr>"
            f"</thead><tbody>{''.join(rows)}</tbody></table>")


def _events_table(events: Any) -> str:
    """The session's events (``metrics.json``'s ``events``) as a table, or nothing."""
    if not isinstance(events, list | tuple):
        return ""
    rows = "".join(
        f"<tr><td>{number(e.get('t_s'), 3)}</td><td>{escape(e.get('kind', ''))}</td>"
        f"<td>{escape(e.get('detail', ''))}</td><td>{escape(e.get('source') or '–')}</td></tr>"
        for e in events if isinstance(e, dict))
    if not rows:
        return ""
    return ("<h3>Events</h3><table class='events'><thead><tr><th>time (s)</th><th>what</th>"
            f"<th>detail</th><th>who asked</th></tr></thead><tbody>{rows}</tbody></table>")


def _summary_rows(run: RunRecord) -> list[tuple[str, str]]:
    s = run.session
    m = run.metrics
    rows: list[tuple[str, str]] = []
    if s.get("title") and s.get("name"):  # the heading shows the title
        rows.append(("Session file", f"{s['name']}.json"))
    if s.get("description"):
        rows.append(("Description", str(s["description"])))
    protocol = s.get("protocol", {})
    moves = []
    for joint in JOINT_NAMES:
        motion = protocol.get(joint)
        if isinstance(motion, dict):
            a, b = motion.get("range_deg", ("?", "?"))
            moves.append(f"{joint} {a}→{b}° × {motion.get('repetitions', '?')} @ "
                         f"{motion.get('period_s', '?')} s")
    if moves:
        rows.append(("Protocol", "; ".join(moves)))
    subject = s.get("subject", {})
    if subject:
        rows.append(("Subject", f"{subject.get('height_m', '?')} m, {subject.get('mass_kg', '?')} "
                     f"kg, {subject.get('sex', '?')} ({subject.get('anthropometry', '?')} tables)"))
    condition = s.get("condition", {})
    if condition:
        severity = f", severity {condition['severity']}" if "severity" in condition else ""
        rows.append(("Condition", f"{condition.get('kind', '?')}{severity}"))
    controller = s.get("controller", {})
    if controller:
        gains = controller.get("gains", {})
        text = ", ".join(f"{k} = {v}" for k, v in gains.items())
        mismatch = controller.get("nominal_mismatch")
        extra = (f"; nominal model mass error {mismatch:g}"
                 if isinstance(mismatch, int | float) else "")
        rows.append(("Controller", f"{controller.get('name', '?')} ({text}){extra}"))
    rows.append(("Seed", str(s.get("seed", run.record.get("seed", "?")))))
    planned = m.protocol_duration_s
    rows.append(("Duration", f"{number(m.duration_s, 2)} s simulated"
                 + (f" of {number(planned, 2)} s planned" if planned is not None else "")
                 + f", {run.n_samples} samples"))
    if m.wall_time_s is not None:
        rows.append(("Computation", f"{number(m.wall_time_s, 2)} s wall time "
                     f"({number(m.realtime_factor, 1)}× real time)"))
    if run.record.get("started_at"):
        rows.append(("Started", str(run.record["started_at"])))
    software = run.record.get("software", {})
    if software:
        rows.append(("Software", ", ".join(f"{k} {v}" for k, v in software.items())))
    return rows


def appendix(run: RunRecord) -> str:
    """The appendix: the session's settings, the metrics, warnings and events."""
    m = run.metrics
    summary = [(k, escape(v)) for k, v in _summary_rows(run)]
    warning_html = ""
    if m.warnings:
        items = "".join(
            f"<li>t = {number(w.get('t_s'), 3)} s: {escape(w.get('message', ''))}</li>"
            for w in m.warnings if isinstance(w, dict))
        warning_html = f"<h3>Warnings</h3><ul>{items}</ul>"
    return ("<section class='appendix'><h2>Appendix: engineering detail</h2>"
            f"<h3>Session</h3>{row_table(summary)}"
            f"<h3>Metrics</h3>{_metrics_table(m)}"
            "<p>Angles in degrees, torques in N·m; e = q_d − q. Tracking metrics cover the "
            "protocol while it moves (not while held paused, nor the safe stop); torque "
            "metrics cover every recorded step.</p>"
            f"{warning_html}{_events_table(m.events)}</section>")


__all__ = ["appendix"]
