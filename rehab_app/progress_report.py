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
  linked beside the page as the session report's are
  (:func:`rehab_app.report.self_contained_html` inlines them into one file).

Sessions on the same day are separate points: the x axis is the full date and time, as
recorded (the wall clock of the workstation that ran the session). A patient without
sessions gets a page that says so, and no figures. It prints on A4 portrait like the
session report (the same style sheet). Only matplotlib's object-oriented API is used.
"""

from __future__ import annotations

import datetime as _dt
import html
import math
import pathlib
from collections.abc import Sequence
from typing import Any

from rehab_app.clinic import Clinic, RunRecord
from rehab_app.errors import RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_bytes, atomic_write_text, display_name
from rehab_app.patients import Patient, RangeOfMotion
from rehab_app.report import PAGE_CSS, patient_rows, range_text, when_text

PROGRESS_SUFFIX = "-progress.html"
FIGURE_KINDS = ("range", "resistance")

_STATUS_TEXT = {
    "completed": "Completed",
    "stopped": "Stopped",
    "fault": "Fault",
    "incomplete": "Incomplete (interrupted)",
}
_JOINT_COLOUR = {"shoulder": "#1f77b4", "elbow": "#d62728"}
_EXTRA_CSS = """
table.history{font-size:.85rem} table.history td div{white-space:nowrap}
table.history th,table.history td{padding:.3rem .4rem}
table.history small{color:#5f6368;overflow-wrap:anywhere}
table.rom td.num,table.history td.num{text-align:right}
@media print{table.history{font-size:7.5pt}
table.history th,table.history td{padding:.15rem .25rem}}
"""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _finite(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def _num(value: Any, digits: int) -> str:
    return f"{value:.{digits}f}" if _finite(value) else "–"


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
            if _finite(lo) and _finite(hi):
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
            if when is not None and result is not None and _finite(result.resistance_nm):
                points.append((when, result.resistance_nm))
        if points:
            series[joint] = points
    if not series:
        return None
    fig = Figure(figsize=(9.0, 3.4), layout="constrained")
    ax = fig.subplots()
    for joint, points in series.items():
        ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", lw=1.2,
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


def _png(fig) -> bytes:
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


# -- page ------------------------------------------------------------------------------------


def _per_joint(run: RunRecord, text) -> str:
    """One line per joint (the lines of a row's joint cells align)."""
    return "".join(f"<div>{_e(text(result))}</div>" for result in run.joints) or "–"


def _reps(result) -> str:
    if result.repetitions_planned is None:
        return "held still"
    done = "–" if result.repetitions is None else result.repetitions
    return f"{done} / {result.repetitions_planned}"


def _outcome(run: RunRecord) -> str:
    text = _STATUS_TEXT.get(run.status, run.status.capitalize())
    return f"{text}: {run.reason}" if run.reason and run.status != "completed" else text


def history_table(history: Sequence[RunRecord]) -> str:
    """One row (``<tr class='run'>``) per session, oldest first."""
    rows = []
    for run in history:
        duration = f", {_num(run.duration_s, 1)} s" if _finite(run.duration_s) else ""
        note = (f"<span class='note'>{_e(run.note)}</span>" if run.note
                else "<span class='muted'>No note</span>")
        paused = f"{_num(run.paused_s, 1)} s" if _finite(run.paused_s) else "–"
        day, _, clock = when_text(run.started_at).partition(" ")
        rows.append(
            "<tr class='run'>"
            f"<td>{_e(day)}<br>{_e(clock)}</td>"
            f"<td>{_e(run.session_name)}{_e(duration)}<br><small>{_e(run.protocol)}</small>"
            f"<br><small><code>{_e(run.folder.name)}</code></small></td>"
            f"<td>{_e(_outcome(run))}</td>"
            f"<td>{_per_joint(run, lambda j: j.joint)}</td>"
            f"<td class='num'>{_per_joint(run, _reps)}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: range_text(*j.range_deg))}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: _num(j.rmse_deg, 3))}</td>"
            f"<td class='num'>{_per_joint(run, lambda j: _num(j.resistance_nm, 2))}</td>"
            f"<td class='num'>{run.emergency_stops}</td>"
            f"<td class='num'>{_e(paused)}</td>"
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
        f"<tr><td>{_e(day)}</td><td>{_e(joint)}</td><td class='num'>{lo:g}°</td>"
        f"<td class='num'>{hi:g}°</td></tr>" for day, joint, lo, hi in rom_history)
    return ("<table class='rom'><thead><tr><th>measured on</th><th>joint</th><th>from</th>"
            f"<th>to</th></tr></thead><tbody>{rows}</tbody></table>")


def _page(patient: Patient, history: Sequence[RunRecord],
          rom_history: Sequence[tuple[str, str, float, float]],
          figures: Sequence[tuple[str, str]]) -> str:
    profile = [("Code", patient.code)]
    if patient.display_name:
        profile.append(("Name", patient.display_name))
    profile += patient_rows(patient)
    header = "".join(f"<tr><th scope='row'>{_e(k)}</th><td>{_e(v)}</td></tr>"
                     for k, v in profile)
    if patient.notes:
        header += (f"<tr><th scope='row'>Notes</th><td><span class='note'>"
                   f"{_e(patient.notes)}</span></td></tr>")
    if history:
        first, last = when_text(history[0].started_at), when_text(history[-1].started_at)
        count = f"{len(history)} session{'' if len(history) == 1 else 's'}"
        sessions = (f"<p>{_e(count)}, from {_e(first)} to {_e(last)}.</p>"
                    f"{history_table(history)}")
        figure_html = "".join(
            f"<figure><img src='{_e(file)}' alt='{_e(caption)}'>"
            f"<figcaption>{_e(caption)}</figcaption></figure>" for file, caption in figures
        ) or "<p>No figures: the sessions recorded no range or resistance.</p>"
        progress = f"<h2>Progress</h2>{figure_html}"
    else:
        sessions = "<p class='empty'>No sessions recorded for this patient yet.</p>"
        progress = ""
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>Progress report: {_e(patient.label)}</title>"
        f"<style>{PAGE_CSS}{_EXTRA_CSS}</style></head><body>"
        f"<h1>Progress report: {_e(patient.label)}</h1>"
        f"<p class='muted'>Written {_e(when_text(_now()))}.</p>"
        f"<h2>Patient</h2><table class='clinical'>{header}</table>"
        f"<h3>Measured passive range of motion</h3>{_rom_table(rom_history)}"
        f"<h2>Sessions</h2>{sessions}"
        f"{progress}"
        "</body></html>\n"
    )


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def progress_file_names(code: str) -> tuple[str, dict[str, str]]:
    """The page's name and its figures' names (by kind) for patient ``code``."""
    return (f"{code}{PROGRESS_SUFFIX}",
            {kind: f"{code}-progress-{kind}.png" for kind in FIGURE_KINDS})


def write_progress_report(clinic: Clinic, code: str,
                          out_dir: pathlib.Path | str) -> pathlib.Path:
    """Write the progress report of patient ``code`` into ``out_dir`` (created if
    needed); returns the page's path, ``out_dir/<code>-progress.html``.

    Raises:
        UnknownNameError: the clinic has no patient ``code``.
        RecordingError: the files cannot be written.
    """
    patient = clinic.patient(code)
    history = clinic.history(code)
    rom_history = clinic.rom_history(code)
    out = pathlib.Path(out_dir)
    page_name, png_names = progress_file_names(patient.code)
    written: list[tuple[str, str]] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        figures = _figures(patient, history, rom_history) if history else []
        for kind, caption, fig in figures:
            atomic_write_bytes(out / png_names[kind], _png(fig))
            written.append((png_names[kind], caption))
        shown = {name for name, _ in written}
        for name in png_names.values():  # figures of an earlier report that has more
            if name not in shown:
                (out / name).unlink(missing_ok=True)
        path = out / page_name
        atomic_write_text(path, _page(patient, history, rom_history, written))
    except OSError as exc:
        raise RecordingError(f"cannot write the progress report into "
                             f"{display_name(str(out))}: {exc.strerror or exc}") from None
    return path


__all__ = ["PROGRESS_SUFFIX", "latest_rom", "progress_file_names", "write_progress_report"]
