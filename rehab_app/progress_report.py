"""The progress report of one patient: every indexed session, and how range and resistance
changed over them.

:func:`write_progress_report` reads the clinic's database (:class:`rehab_app.clinic.Clinic`:
the patient's record, measured ranges of motion and run history) and writes into
``out_dir``

- ``<code>-progress-range.png``: per joint, the range reached in each session (minimum and
  maximum angle) against the session's date and time, over the latest measured passive
  range of motion (shaded);
- ``<code>-progress-resistance.png``: per joint, the patient's resistance (mean
  ``|τ_hum|``, N·m) in each session against its date and time;
- ``<code>-progress.html``: a page without external resources: the patient's header
  (code, name, profile, measured range history), the history table (one row per session:
  date, protocol, outcome and reason, repetitions, reached range, RMSE, resistance,
  emergency stops, time paused, the therapist's note) and the two figures. The figures are
  linked beside the page as the session report's are (:func:`write_progress_download`
  also returns the page as one file, the figures inlined).

Sessions on the same day are separate points: the x axis is the full date and time, as
recorded (the wall clock of the workstation that ran the session). A patient without
sessions gets a page that says so, and no figures. It prints on A4 portrait like the
session report (the same page, :mod:`rehab_app.report_page`). Only matplotlib's
object-oriented API is used.
"""

from __future__ import annotations

import datetime as _dt
import math
import pathlib
from collections.abc import Sequence
from typing import Any

from rehab_app.clinic import Clinic, RunRecord
from rehab_app.errors import RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import display_name
from rehab_app.patients import Patient, RangeOfMotion
from rehab_app.report_page import (
    STATUS_TEXT,
    Figure,
    Figures,
    Page,
    escape,
    finite,
    number,
    patient_rows,
    png,
    range_text,
    row_table,
    when_text,
)

PROGRESS_SUFFIX = "-progress.html"
FIGURE_KINDS = ("range", "resistance")

_JOINT_COLOUR = {"shoulder": "#1f77b4", "elbow": "#d62728"}
_EXTRA_CSS = """
table.history{font-size:.85rem} table.history td div{white-space:nowrap}
table.history th,table.history td{padding:.3rem .4rem}
table.history small{color:#5f6368;overflow-wrap:anywhere}
table.rom td.num,table.history td.num{text-align:right}
@media print{table.history{font-size:7.5pt}
table.history th,table.history td{padding:.15rem .25rem}}
"""


def _when(run: RunRecord) -> _dt.datetime | None:
    """The run's start as recorded (wall clock of its workstation; naive, for the axis)."""
    try:
        return _dt.datetime.fromisoformat(run.started_at).replace(tzinfo=None)
    except (TypeError, ValueError):
        return None


def latest_rom(patient: Patient, rom_history: Sequence[tuple[str, str, float, float]],
               joint: str) -> RangeOfMotion | None:
    """The latest measured passive range of ``joint``: the newest date of the history (the
    patient's current record among measurements of that day), else the record's."""
    current = patient.rom(joint)
    measured = [row for row in rom_history if row[1] == joint]
    if not measured:
        return current
    day = max(row[0] for row in measured)
    if current is not None and current.measured_on == day:
        return current
    on_day = [row for row in measured if row[0] == day]
    _, _, lo, hi = on_day[-1]
    return RangeOfMotion(from_deg=float(lo), to_deg=float(hi), measured_on=day)


# -- figures ---------------------------------------------------------------------------------


def _date_axis(ax) -> None:
    from matplotlib.dates import AutoDateLocator, ConciseDateFormatter

    locator = AutoDateLocator(minticks=3, maxticks=8)
    ax.xaxis.set_major_locator(locator)
    ax.xaxis.set_major_formatter(ConciseDateFormatter(locator))
    ax.grid(True, alpha=0.3)
    first, last = ax.dataLim.intervalx  # in days; one session alone is not 4 years wide
    if math.isfinite(first) and math.isfinite(last) and first <= last:
        pad = max(0.5, 0.05 * (last - first))
        ax.set_xlim(first - pad, last + pad)


def _range_figure(patient: Patient, history: Sequence[RunRecord],
                  rom_history: Sequence[tuple[str, str, float, float]]):
    from matplotlib.figure import Figure

    series = {}
    for joint in JOINT_NAMES:
        points = []
        for run in history:
            when, result = _when(run), run.joint(joint)
            if when is None or result is None:
                continue
            lo, hi = result.range_deg
            if finite(lo) and finite(hi):
                points.append((when, lo, hi))
        if points:
            series[joint] = points
    if not series:
        return None
    fig = Figure(figsize=(9.0, 2.9 * len(series) + 0.6), layout="constrained")
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (joint, points) in zip(axes, series.items(), strict=True):
        dates = [p[0] for p in points]
        lows, highs = [p[1] for p in points], [p[2] for p in points]
        rom = latest_rom(patient, rom_history, joint)
        if rom is not None:
            ax.axhspan(rom.from_deg, rom.to_deg, color="#2f7d32", alpha=0.12, lw=0,
                       label=f"measured passive range {rom.from_deg:g}–{rom.to_deg:g}° "
                             f"({rom.measured_on})")
        colour = _JOINT_COLOUR.get(joint, "#202124")
        ax.vlines(dates, lows, highs, color=colour, alpha=0.25, lw=4)
        ax.plot(dates, highs, marker="^", color=colour, lw=1.2, label="maximum reached")
        ax.plot(dates, lows, marker="v", color=colour, lw=1.2, ls="--",
                label="minimum reached")
        ax.set_ylabel(f"{joint}\nangle (°)")
        ax.legend(loc="best", fontsize=8)
        _date_axis(ax)
    axes[-1].set_xlabel("session date and time")
    fig.suptitle("Range reached per session", fontsize=11)
    return fig


def _resistance_figure(history: Sequence[RunRecord]):
    from matplotlib.figure import Figure

    series = {}
    for joint in JOINT_NAMES:
        points = []
        for run in history:
            when, result = _when(run), run.joint(joint)
            if when is not None and result is not None and finite(result.resistance_nm):
                points.append((when, result.resistance_nm))
        if points:
            series[joint] = points
    if not series:
        return None
    fig = Figure(figsize=(9.0, 3.4), layout="constrained")
    ax = fig.subplots()
    for joint, points in series.items():
        dates, values = [p[0] for p in points], [p[1] for p in points]
        # matplotlib plots datetimes through its date converter; its stubs take numbers only.
        ax.plot(dates, values, marker="o", lw=1.2,  # type: ignore[arg-type]
                color=_JOINT_COLOUR.get(joint), label=joint)
    ax.set_ylabel("mean |patient torque| (N·m)")
    ax.set_xlabel("session date and time")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="best", fontsize=8)
    _date_axis(ax)
    fig.suptitle("Patient's resistance per session", fontsize=11)
    return fig


def _figures(patient: Patient, history: Sequence[RunRecord],
             rom_history: Sequence[tuple[str, str, float, float]]) -> list[tuple[str, str, Any]]:
    """``(kind, caption, Figure)`` of the figures that have something to show."""
    out = []
    fig = _range_figure(patient, history, rom_history)
    if fig is not None:
        out.append(("range", "Range reached in each session (minimum and maximum angle); "
                    "shaded: the latest measured passive range of motion.", fig))
    fig = _resistance_figure(history)
    if fig is not None:
        out.append(("resistance", "Resistance in each session: the mean magnitude of the "
                    "patient's torque against the exoskeleton.", fig))
    return out


# -- page ------------------------------------------------------------------------------------


def _per_joint(run: RunRecord, text) -> str:
    """One line per joint (the lines of a row's joint cells align)."""
    return "".join(f"<div>{escape(text(result))}</div>" for result in run.joints) or "–"


def _reps(result) -> str:
    if result.repetitions_planned is None:
        return "held still"
    done = "–" if result.repetitions is None else result.repetitions
    return f"{done} / {result.repetitions_planned}"


def _outcome(run: RunRecord) -> str:
    text = STATUS_TEXT.get(run.status, run.status.capitalize())
    return f"{text}: {run.reason}" if run.reason and run.status != "completed" else text


def history_table(history: Sequence[RunRecord]) -> str:
    """One row (``<tr class='run'>``) per session, oldest first."""
    rows = []
    for run in history:
        duration = f", {number(run.duration_s, 1)} s" if finite(run.duration_s) else ""
        note = (f"<span class='note'>{escape(run.note)}</span>" if run.note
                else "<span class='muted'>No note</span>")
        paused = f"{number(run.paused_s, 1)} s" if finite(run.paused_s) else "–"
        day, _, clock = when_text(run.started_at).partition(" ")
        rows.append(
            "<tr class='run'>"
            f"<td>{escape(day)}<br>{escape(clock)}</td>"
            f"<td>{escape(run.session_name)}{escape(duration)}<br><small>{escape(run.protocol)}</small>"
            f"<br><small><code>{escape(run.folder.name)}</code></small></td>"
            f"<td>{escape(_outcome(run))}</td>"
            f"<td>{_per_joint(run, lambda j: j.joint)}</td>"
            f"<td class='num'>{_per_joint(run, _reps)}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: range_text(*j.range_deg))}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: number(j.rmse_deg, 3))}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: number(j.resistance_nm, 2))}</td>"
            f"<td class='num'>{run.emergency_stops}</td>"
            f"<td class='num'>{escape(paused)}</td>"
            f"<td>{note}</td></tr>")
    return ("<table class='history'><thead><tr><th>date</th><th>session</th>"
            "<th>outcome</th><th>joint</th><th>reps done / planned</th><th>range reached</th>"
            "<th>RMSE (°)</th><th>resist&shy;ance (N·m)</th><th>emer&shy;gency stops</th>"
            "<th>paused</th><th>therapist's note</th></tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def _rom_table(rom_history: Sequence[tuple[str, str, float, float]]) -> str:
    if not rom_history:
        return "<p>No range of motion measured.</p>"
    rows = "".join(
        f"<tr><td>{escape(day)}</td><td>{escape(joint)}</td><td class='num'>{lo:g}°</td>"
        f"<td class='num'>{hi:g}°</td></tr>" for day, joint, lo, hi in rom_history)
    return ("<table class='rom'><thead><tr><th>measured on</th><th>joint</th><th>from</th>"
            f"<th>to</th></tr></thead><tbody>{rows}</tbody></table>")


def progress_page(patient: Patient, history: Sequence[RunRecord],
                  rom_history: Sequence[tuple[str, str, float, float]],
                  figures: Sequence[Figure]) -> Page:
    """The page: the patient, the measured ranges, the sessions and their ``figures``."""
    profile = [("Code", escape(patient.code))]
    if patient.display_name:
        profile.append(("Name", escape(patient.display_name)))
    profile += [(k, escape(v)) for k, v in patient_rows(patient)]
    if patient.notes:
        profile.append(("Notes", f"<span class='note'>{escape(patient.notes)}</span>"))
    sections: list[str | Figures] = [
        f"<p class='muted'>Written {escape(when_text(_now()))}.</p>",
        f"<h2>Patient</h2>{row_table(profile, 'clinical')}",
        f"<h3>Measured passive range of motion</h3>{_rom_table(rom_history)}",
    ]
    if history:
        first, last = when_text(history[0].started_at), when_text(history[-1].started_at)
        count = f"{len(history)} session{'' if len(history) == 1 else 's'}"
        sections += [
            f"<h2>Sessions</h2><p>{escape(count)}, from {escape(first)} to {escape(last)}.</p>"
            f"{history_table(history)}",
            "<h2>Progress</h2>",
            Figures(tuple(figures),
                    "<p>No figures: the sessions recorded no range or resistance.</p>"),
        ]
    else:
        sections.append("<h2>Sessions</h2>"
                        "<p class='empty'>No sessions recorded for this patient yet.</p>")
    return Page(f"Progress report: {patient.label}", tuple(sections), extra_css=_EXTRA_CSS)


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def progress_file_names(code: str) -> tuple[str, dict[str, str]]:
    """The page's name and its figures' names (by kind) for patient ``code``."""
    return (f"{code}{PROGRESS_SUFFIX}",
            {kind: f"{code}-progress-{kind}.png" for kind in FIGURE_KINDS})


def _write(clinic: Clinic, code: str, out_dir: pathlib.Path | str) -> tuple[pathlib.Path, Page]:
    patient = clinic.patient(code)
    history = clinic.history(code)
    rom_history = clinic.rom_history(code)
    out = pathlib.Path(out_dir)
    page_name, png_names = progress_file_names(patient.code)
    try:
        out.mkdir(parents=True, exist_ok=True)
        drawn = _figures(patient, history, rom_history) if history else []
        figures = [Figure(png_names[kind], caption, png(fig)) for kind, caption, fig in drawn]
        shown = {figure.file for figure in figures}
        for name in png_names.values():  # figures of an earlier report that has more
            if name not in shown:
                (out / name).unlink(missing_ok=True)
        page = progress_page(patient, history, rom_history, figures)
        return page.write(out / page_name), page
    except OSError as exc:
        raise RecordingError(f"cannot write the progress report into "
                             f"{display_name(str(out))}: {exc.strerror or exc}") from None


def write_progress_report(clinic: Clinic, code: str,
                          out_dir: pathlib.Path | str) -> pathlib.Path:
    """Write the progress report of patient ``code`` into ``out_dir`` (created if
    needed): its figures, then the page that links them; returns the page's path,
    ``out_dir/<code>-progress.html``.

    Raises:
        UnknownNameError: the clinic has no patient ``code``.
        RecordingError: the files cannot be written.
    """
    return _write(clinic, code, out_dir)[0]


def write_progress_download(clinic: Clinic, code: str,
                            out_dir: pathlib.Path | str) -> tuple[pathlib.Path, str]:
    """:func:`write_progress_report`, and the same page as one file (its figures inlined
    as ``data:`` URIs) to download or mail on its own: ``(path written, page)``."""
    path, page = _write(clinic, code, out_dir)
    return path, page.html(inline=True)


__all__ = [
    "PROGRESS_SUFFIX",
    "latest_rom",
    "progress_file_names",
    "progress_page",
    "write_progress_download",
    "write_progress_report",
]
