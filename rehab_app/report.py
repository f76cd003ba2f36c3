"""The session report: figures and metrics of one recorded run, for therapists and papers.

:func:`write_report` reads a run folder (:mod:`rehab_app.recording`) and writes, into the
same folder,

- ``report-position.png``, ``report-velocity.png``, ``report-torque.png``: desired and
  measured joint angle and speed, and the applied torque ``u`` with the patient's
  ``τ_hum``, per joint (the paper's figures 2–4);
- ``report-error.png``: the tracking error ``e = q_d − q`` per joint;
- ``report-gain.png``: the switching gain ``θ̂ᵀφ``, for controllers that have one;
- ``report.html``: a page without external resources but those figures, laid out as a
  clinic would file it: a clinical summary first (patient, date and time, session, the
  protocol in plain words, what was achieved per joint, time paused, emergency stops and
  stops with their reasons, the outcome, the therapist's note from
  ``therapist-note.json``), then the figures above, then an appendix of engineering
  detail (gains, seed, software, the metrics table, the events with who asked, loop
  timing). It prints on A4 portrait.

The patient's details come from the caller (``write_report(run_dir, patient)``); the
report reads nothing but the run folder, so without a record it shows the patient's code
alone (and a demo run says so).

A run that ended in a fault or a stop is marked: the time of the stop is drawn on every
figure, the safe stop that followed is shaded, and the reason is shown. A run that was
interrupted (``metrics.json`` still ``incomplete``) is reported from the samples that
reached the disk, its metrics recomputed from them, and the page says so.

Every file is written atomically; figures first, then the page.
:func:`write_report_download` also returns the page as one file, its figures inlined, to
download. Only matplotlib's object-oriented API is used (no ``pyplot`` state), so the
dashboard may call :func:`write_report` from any thread.

This module writes the clinical part of the page; the run folder is read by
:mod:`rehab_app.report_data`, the figures drawn by :mod:`rehab_app.report_figures`, the
appendix written by :mod:`rehab_app.report_appendix`, and the page itself (style, A4
print rules, tables, figures) is :mod:`rehab_app.report_page`, which the progress report
shares.
"""

from __future__ import annotations

import pathlib
from typing import Any

from rehab_app.errors import InvalidInputError, RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import display_name
from rehab_app.patients import Patient
from rehab_app.report_appendix import appendix
from rehab_app.report_data import RunRecord, read_run_record, therapist_note
from rehab_app.report_figures import figures
from rehab_app.report_page import (
    STATUS_TEXT,
    Figures,
    Page,
    escape,
    number,
    patient_rows,
    range_text,
    row_table,
    self_contained_html,
    when_text,
)
from rehab_app.session_files import session_from_data
from rehab_app.trajectory import repetitions_done

REPORT_FILE = "report.html"

_STATUS_COLOUR = {"completed": "#2f7d32", "stopped": "#b26a00", "fault": "#b00020",
                  "incomplete": "#5f6368"}


# -- clinical summary ------------------------------------------------------------------------

_STOP_KINDS = {"emergency stop": "Emergency stop", "stop": "Stop"}
_STOP_SOURCES = {"cli": "the command line"}


def protocol_words(protocol: Any) -> str:
    """The protocol of a session (``session.json``'s ``protocol``) in plain words."""
    if not isinstance(protocol, dict):
        return "–"
    parts = []
    for joint in JOINT_NAMES:
        motion = protocol.get(joint)
        if not isinstance(motion, dict):
            parts.append(f"{joint} held still")
            continue
        try:
            a, b = (float(x) for x in motion["range_deg"])
            reps, period = int(motion["repetitions"]), float(motion["period_s"])
            hold = float(motion.get("hold_s") or 0.0)
        except (KeyError, TypeError, ValueError):
            parts.append(f"{joint}: (unreadable motion)")
            continue
        text = (f"{joint} from {a:g}° to {b:g}° and back, {reps} "
                f"repetition{'' if reps == 1 else 's'} of {period:g} s")
        if hold:
            text += f", holding {hold:g} s at each end"
        parts.append(text)
    text = "; ".join(parts)
    return text[:1].upper() + text[1:] + "."


def _repetitions(run: RunRecord) -> list[int | None] | None:
    """Repetitions completed per joint (``None``: cannot be told)."""
    t = run.metrics.protocol_t_s
    if isinstance(t, bool) or not isinstance(t, int | float):
        return None
    try:
        session = session_from_data(run.session)
    except InvalidInputError:
        return None
    return repetitions_done(session.protocol, float(t), step_s=session.plant.dt_s)


def _pair(values: Any, i: int) -> tuple[Any, Any]:
    pair = values[i] if isinstance(values, list | tuple) and i < len(values) else None
    return (pair[0], pair[1]) if isinstance(pair, list | tuple) and len(pair) == 2 else (None, None)


def _at(values: Any, i: int) -> Any:
    return values[i] if isinstance(values, list | tuple) and i < len(values) else None


def _achieved_table(run: RunRecord) -> str:
    m = run.metrics
    done = _repetitions(run)
    protocol = run.session.get("protocol")
    rows = []
    for i, joint in enumerate(JOINT_NAMES):
        motion = protocol.get(joint) if isinstance(protocol, dict) else None
        planned = motion.get("repetitions") if isinstance(motion, dict) else None
        if planned is None:
            reps = "held still"
        else:
            reps = f"{'–' if done is None or done[i] is None else done[i]} / {planned}"
        rows.append(
            f"<tr><th scope='row'>{escape(joint)}</th><td class='num'>{escape(reps)}</td>"
            f"<td class='num'>{escape(range_text(*_pair(m.range_reached_deg, i)))}</td>"
            f"<td class='num'>{number(_at(m.rmse_deg, i), 3)}</td>"
            f"<td class='num'>{number(_at(m.resistance_nm, i), 2)}</td></tr>")
    return ("<table class='achieved'><thead><tr><th>joint</th><th>repetitions done / "
            "planned</th><th>achieved range (min–max)</th><th>RMSE (°)</th><th>resistance, "
            "mean |patient torque| (N·m)</th></tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def _stops(run: RunRecord) -> tuple[int, str]:
    """The number of emergency stops, and the stops (HTML list, or ``None``) from the
    events."""
    events = run.metrics.events
    items, emergency = [], 0
    for event in events:
        if not isinstance(event, dict) or event.get("kind") not in _STOP_KINDS:
            continue
        emergency += event["kind"] == "emergency stop"
        source = str(event.get("source") or "")
        who = f" (asked by {escape(_STOP_SOURCES.get(source, source))})" if source else ""
        reason = str(event.get("detail") or "no reason recorded")
        items.append(f"<li>t = {number(event.get('t_s'), 2)} s: "
                     f"{_STOP_KINDS[event['kind']]}: {escape(reason)}{who}</li>")
    return emergency, (f"<ul class='stops'>{''.join(items)}</ul>" if items else "None")


def _outcome(run: RunRecord) -> str:
    text = STATUS_TEXT.get(run.status, run.status)
    if run.status in ("fault", "stopped"):
        return f"{text}: {run.reason or 'no reason recorded'}"
    return text


def _clinical_summary(run: RunRecord, patient: Patient | None) -> str:
    s, m = run.session, run.metrics
    code = str(s.get("patient") or "")
    rows: list[tuple[str, str]] = []  # (label, HTML)
    notice = ""
    if not code:
        rows.append(("Patient", "Demo run (no patient)"))
    elif patient is not None and patient.code == code:
        rows.append(("Patient", escape(patient.label)))
        rows += [(k, escape(v)) for k, v in patient_rows(patient)]
    else:
        rows.append(("Patient", escape(code)))
    if patient is not None and patient.code != code:
        notice = ("<div class='notice' style='border-color:#b26a00'>The patient record given "
                  f"({escape(patient.code)}) is not this run's patient; its details are not "
                  "shown.</div>")
    rows.append(("Date and time", escape(when_text(run.record.get("started_at")))))
    rows.append(("Session", escape(s.get("title") or s.get("name", run.path.name))))
    rows.append(("Protocol", escape(protocol_words(s.get("protocol")))))
    rows.append(("Outcome", escape(_outcome(run))))
    paused, pauses = m.paused_s, m.pauses
    if number(paused) == "–":
        rows.append(("Time paused", "–"))
    else:
        count = (f" ({pauses} pause{'' if pauses == 1 else 's'})"
                 if isinstance(pauses, int) and not isinstance(pauses, bool) else "")
        rows.append(("Time paused", f"{number(paused, 1)} s{count}"))
    emergency, stops = _stops(run)
    rows.append(("Emergency stops", str(emergency)))
    rows.append(("Stops", stops))
    note = therapist_note(run.path)
    rows.append(("Therapist's note", f"<span class='note'>{escape(note)}</span>" if note
                 else "<span class='muted'>No note</span>"))
    return (f"<h2>Clinical summary</h2>{notice}{row_table(rows, 'clinical')}"
            f"<h3>Achieved</h3>{_achieved_table(run)}")


def _header(run: RunRecord) -> str:
    """The outcome's badge and the run folder, then why the run ended early, if it did."""
    status = run.status
    colour = _STATUS_COLOUR.get(status, "#5f6368")
    notices = []
    if status in ("fault", "stopped"):
        at = f" at t = {run.stop_time_s:.3f} s" if run.stop_time_s is not None else ""
        what = "A fault stopped the session" if status == "fault" else "The session was stopped"
        notices.append(
            f"{what}{at}: <strong>{escape(run.reason or 'no reason recorded')}</strong>. "
            "The safe stop then brought the arm to rest (shaded in the figures); metrics "
            "of tracking cover the protocol up to the stop.")
    if status == "incomplete":
        last = f" up to t = {run.samples['t'][-1]:.3f} s" if run.n_samples else ""
        notices.append(
            "This run is <strong>incomplete</strong>: it was interrupted before it ended "
            f"(metrics.json was never finalised). The report shows the {run.n_samples} "
            f"samples that reached the disk{last}; the metrics below are computed from them.")
    return (f"<p><span class='status' style='background:{colour}'>"
            f"{escape(STATUS_TEXT.get(status, status))}</span> &nbsp;run folder "
            f"<code>{escape(run.path.name)}</code></p>"
            + "".join(f"<div class='notice' style='border-color:{colour}'>{text}</div>"
                      for text in notices))


def report_page(run: RunRecord, patient: Patient | None = None) -> Page:
    """The report of ``run``: header, clinical summary, figures (drawn here), appendix."""
    name = run.session.get("title") or run.session.get("name", run.path.name)
    drawn = figures(run) if run.n_samples else []
    return Page(f"Session report: {name}", (
        _header(run), _clinical_summary(run, patient), "<h2>Figures</h2>",
        Figures(tuple(drawn), "<p>No figures: no samples were recorded.</p>"),
        appendix(run)))


def _write(run_dir: pathlib.Path | str, patient: Patient | None) -> tuple[pathlib.Path, Page]:
    run = read_run_record(run_dir)
    page = report_page(run, patient)
    try:
        return page.write(run.path / REPORT_FILE), page
    except OSError as exc:
        raise RecordingError(f"cannot write the report into {display_name(str(run.path))}: "
                             f"{exc.strerror or exc}") from None


def write_report(run_dir: pathlib.Path | str, patient: Patient | None = None) -> pathlib.Path:
    """Write the report of the run folder ``run_dir`` into it (the figures, then the page
    that links them); returns the page's path.

    ``patient`` is the record of the run's patient (the code in ``session.json``), for the
    header's profile and measured ranges; without it the code alone is shown. A record of
    another patient is not shown (the page says so).

    Raises:
        InvalidInputError: ``run_dir`` is not a readable run folder.
        RecordingError: the files cannot be written.
    """
    return _write(run_dir, patient)[0]


def write_report_download(run_dir: pathlib.Path | str,
                          patient: Patient | None = None) -> tuple[pathlib.Path, str]:
    """:func:`write_report`, and the same page as one file (its figures inlined as
    ``data:`` URIs) to download or mail on its own: ``(path written, page)``."""
    path, page = _write(run_dir, patient)
    return path, page.html(inline=True)


__all__ = [
    "REPORT_FILE",
    "protocol_words",
    "report_page",
    "self_contained_html",
    "write_report",
    "write_report_download",
]
