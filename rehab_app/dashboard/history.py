"""The selected patient's history on a screen: the profile, the table of sessions, and
the progress plots across sessions.

Progress is drawn against the date and time of each session: the range of motion the
arm reached at each joint (its least and greatest angle), over the measured passive
range as a band, and the patient's mean resistance (``|τ_hum|``). The data come from
the clinic's index (:class:`rehab_app.clinic.RunRecord`), computed once when the
history changes; every screen shows the same.
"""

from __future__ import annotations

import datetime as _dt
import html

import numpy as np
import viser

from rehab_app.clinic import RunRecord
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.plots import (
    ANGLE_COLORS,
    JOINT_TITLES,
    LIMIT_FILL,
    TARGET_COLORS,
    series,
)
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.patients import Patient

_HEIGHT_PX = 220
MARGIN = 0.5
"""The plots run half a session beyond the first and the last."""
_LEGEND = viser.uplot.Legend(show=True, live=False)
_SESSIONS = viser.uplot.Scale(time=False, auto=True)
_WHOLE = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0)  # whole sessions
DATE = "%d.%m.%Y"
"""How the plots write a date (day first, as the clinic does)."""


def sessions_axis(when: np.ndarray) -> viser.uplot.Axis:
    """The x axis: session 1, 2, … in order, each at its own place however close in
    time; the label says the dates of the first and the last."""
    if len(when) == 0:
        return viser.uplot.Axis(label="session", incrs=_WHOLE)
    first, last = (_dt.datetime.fromtimestamp(t).strftime(DATE) for t in (when[0], when[-1]))
    span = first if first == last else f"{first} – {last}"
    return viser.uplot.Axis(label=f"session ({span})", incrs=_WHOLE)
_POINTS = viser.uplot.Series_Points(show=True, size=7)
_REACH_AXIS = viser.uplot.Axis(label="angle (°)", space=24)
_RESISTANCE_AXIS = viser.uplot.Axis(label="N·m", space=24)


def _dots(label: str, color: str) -> viser.uplot.Series:
    """A series of one value per session: a dot at each, joined by a line."""
    return series(label, color, width=2.0, points=_POINTS)


def profile_text(choice: str, patient: Patient | None) -> str:
    """Markdown under the picker: who the session is for."""
    if patient is not None:
        lines = [f"**{html.escape(patient.label)}**", html.escape(patient.summary())]
        for joint in JOINT_NAMES:
            allowed = patient.allowed_deg(joint)
            if allowed is not None:
                lines.append(f"{JOINT_TITLES[joint]}: protocols within "
                             f"{allowed[0]:g}–{allowed[1]:g}° (measured range less "
                             f"{patient.rom_margin_deg:g}°)")
        if patient.notes:
            lines.append(f"*{html.escape(patient.notes[:300])}*")
        return "  \n".join(lines)
    if choice == DEMO:
        return ("**Demo run**: no patient; the session is recorded as a demo, in no "
                "patient's history.")
    return f"Choose a patient (or *{DEMO}*) before starting."


def when_text(started_at: str) -> str:
    """When a session started, as the clinic writes it: ``22.12.2026 14:05`` (day first,
    24-hour clock); a time that does not parse is shown as recorded."""
    try:
        return _dt.datetime.fromisoformat(started_at).strftime(f"{DATE} %H:%M")
    except (TypeError, ValueError):
        return str(started_at)[:16].replace("T", " ")


def _when(record: RunRecord) -> str:
    return when_text(record.started_at)


def _pair(values: list[str]) -> str:
    return " / ".join(values)


def _num(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def history_table(records: tuple[RunRecord, ...]) -> str:
    """The history table (HTML), newest first; values per joint as shoulder / elbow."""
    if not records:
        return "<p>No sessions yet for this patient.</p>"
    head = ("<tr><th>Date</th><th>Protocol</th><th>Status</th><th>Reps</th>"
            "<th>Range reached (°)</th><th>RMSE (°)</th><th>Resistance (N·m)</th>"
            "<th>E-stops</th></tr>")
    rows = []
    for r in reversed(records):
        reps, ranges, rmse, resistance = [], [], [], []
        for j in r.joints:
            if j.repetitions_planned is None:
                reps.append("–")
            else:
                reps.append(f"{j.repetitions if j.repetitions is not None else '?'}/"
                            f"{j.repetitions_planned}")
            lo, hi = j.range_deg
            ranges.append("–" if lo is None or hi is None
                          else f"{round(lo) + 0:d}–{round(hi) + 0:d}")
            rmse.append(_num(j.rmse_deg, 2))
            resistance.append(_num(j.resistance_nm, 2))
        status = r.status + (f": {r.reason}" if r.reason and r.status != "completed" else "")
        rows.append(
            "<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in (
                _when(r), r.protocol, status, _pair(reps), _pair(ranges), _pair(rmse),
                _pair(resistance), str(r.emergency_stops))) + "</tr>")
    style = ("<style>.rehab-history{border-collapse:collapse;font-size:0.78em}"
             ".rehab-history td,.rehab-history th{border-bottom:1px solid #dee2e6;"
             "padding:2px 4px;text-align:left;vertical-align:top}</style>")
    caption = "<caption>Per joint: shoulder / elbow</caption>"
    return (f"{style}<table class='rehab-history'>{caption}<thead>{head}</thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def progress_data(records: tuple[RunRecord, ...], patient: Patient | None
                  ) -> dict[str, tuple[np.ndarray, ...]] | None:
    """The progress plots' data (x: the session's number, 1 the first; ``when``: their
    Unix times), or ``None`` if there is no session to draw."""
    records = tuple(r for r in records if r.joints)
    if not records:
        return None
    x = np.array([_dt.datetime.fromisoformat(r.started_at).timestamp() for r in records])
    order = np.argsort(x, kind="stable")
    x = x[order]
    ranged = [records[i] for i in order]
    reach, resistance = [], []
    for joint in JOINT_NAMES:
        results = [r.joint(joint) for r in ranged]
        lo = np.array([np.nan if j is None or j.range_deg[0] is None else j.range_deg[0]
                       for j in results])
        hi = np.array([np.nan if j is None or j.range_deg[1] is None else j.range_deg[1]
                       for j in results])
        rom = patient.rom(joint) if patient is not None else None
        band = [np.nan, np.nan] if rom is None else [rom.from_deg, rom.to_deg]
        # The band spans the whole plot, half a day beyond the first and last session.
        reach += [_pad(lo), _pad(hi), *(np.full(len(x) + 2, edge) for edge in band)]
        resistance.append(_pad(np.array([np.nan if j is None or j.resistance_nm is None
                                         else j.resistance_nm for j in results])))
    when = x
    x = np.arange(0.0, len(when) + 2.0)
    x[0], x[-1] = 1.0 - MARGIN, len(when) + MARGIN
    return {"reach": (x, *reach), "resistance": (x, *resistance), "when": (when,)}


def _pad(values: np.ndarray) -> np.ndarray:
    return np.concatenate(([np.nan], values, [np.nan]))


def scales_for(data: tuple[np.ndarray, ...], floor: float | None = None
               ) -> dict[str, viser.uplot.Scale]:
    """Fixed x and y ranges for ``data`` (its x already runs half a session beyond the first
    and last session), y over the finite values with a margin: uPlot's own ranging turns
    the NaN of the margins, of a joint that did not move or of a range not measured into
    a blank plot."""
    x, *series = data
    values = np.concatenate([np.asarray(v, dtype=float) for v in series])
    values = values[np.isfinite(values)]
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
    pad = max(0.1 * (hi - lo), 1e-3 if floor is not None else 1.0)
    low = lo - pad if floor is None else max(floor, lo - pad)
    return {"x": viser.uplot.Scale(time=False, auto=False, range=(float(x[0]), float(x[-1]))),
            "y": viser.uplot.Scale(auto=False, range=(low, hi + pad))}


class ProgressPlots:
    """Range reached over the measured passive range (a band), and resistance, per joint
    against the session's date."""

    def __init__(self, gui: viser.GuiApi) -> None:
        reach, bands, resistance = [], [], []
        for i, joint in enumerate(JOINT_NAMES):
            title = JOINT_TITLES[joint]
            reach += [_dots(f"{title} least", ANGLE_COLORS[joint]),
                      _dots(f"{title} greatest", ANGLE_COLORS[joint]),
                      series(f"{title} passive from", TARGET_COLORS[joint], dash=True, width=1.0),
                      series(f"{title} passive to", TARGET_COLORS[joint], dash=True, width=1.0)]
            first = 1 + 4 * i
            bands.append(viser.uplot.Band(series=(first + 3, first + 2),
                                          fill=LIMIT_FILL[joint]))
            resistance.append(_dots(title, ANGLE_COLORS[joint]))
        x = viser.uplot.Series(label="session")
        n = len(JOINT_NAMES)
        self.empty = gui.add_markdown("No sessions to plot yet.")
        self.reach = gui.add_uplot(
            _placeholder(1 + 4 * n), (x, *reach), bands=tuple(bands),
            title="Range of motion reached (°); measured passive range: band",
            scales={"x": _SESSIONS}, legend=_LEGEND, height=_HEIGHT_PX, visible=False,
            axes=(sessions_axis(np.array([])), _REACH_AXIS))
        self.resistance = gui.add_uplot(
            _placeholder(1 + n), (x, *resistance),
            title="Resistance: mean |patient torque| (N·m)",
            scales={"x": _SESSIONS}, legend=_LEGEND, height=_HEIGHT_PX, visible=False,
            axes=(sessions_axis(np.array([])), _RESISTANCE_AXIS))

    def show(self, data: dict[str, tuple[np.ndarray, ...]] | None) -> None:
        drawn = data is not None
        self.empty.visible = not drawn
        self.reach.visible = self.resistance.visible = drawn
        if data is not None:
            axis = sessions_axis(data["when"][0])
            self.reach.axes = (axis, _REACH_AXIS)
            self.resistance.axes = (axis, _RESISTANCE_AXIS)
            self.reach.scales = scales_for(data["reach"])
            self.reach.data = data["reach"]
            self.resistance.scales = scales_for(data["resistance"], floor=0.0)
            self.resistance.data = data["resistance"]


def _placeholder(n: int) -> tuple[np.ndarray, ...]:
    return (np.array([1.0 - MARGIN, 1.0 + MARGIN]), *(np.full(2, np.nan) for _ in range(n - 1)))


__all__ = ["DATE", "ProgressPlots", "history_table", "profile_text", "progress_data", "scales_for",
           "sessions_axis"]
