"""The session report: figures and metrics of one recorded run, for therapists and papers.

:func:`write_report` reads a run folder (:mod:`rehab_app.recording`) and writes, into the
same folder,

- ``report-position.png``, ``report-velocity.png``, ``report-torque.png``: desired and
  measured joint angle and speed, and the applied torque ``u`` with the patient's
  ``τ_hum``, per joint (the paper's figures 2–4);
- ``report-error.png``: the tracking error ``e = q_d − q`` per joint;
- ``report-gain.png``: the switching gain ``θ̂ᵀφ``, for controllers that have one;
- ``report.html``: a page without external resources, laid out as a clinic would file
  it: a clinical summary first (patient, date and time, session, the protocol in plain
  words, what was achieved per joint, time paused, emergency stops and stops with their
  reasons, the outcome, the therapist's note from ``therapist-note.json``), then the
  figures above, then an appendix of engineering detail (gains, seed, software, the
  metrics table, the events with who asked, loop timing). It prints on A4 portrait.

The patient's details come from the caller (``write_report(run_dir, patient)``); the
report reads nothing but the run folder, so without a record it shows the patient's code
alone (and a demo run says so).

A run that ended in a fault or a stop is marked: the time of the stop is drawn on every
figure, the safe stop that followed is shaded, and the reason is shown. A run that was
interrupted (``metrics.json`` still ``incomplete``) is reported from the samples that
reached the disk, its metrics recomputed from them, and the page says so.

Every file is written atomically; figures first, then the page. Only matplotlib's
object-oriented API is used (no ``pyplot`` state), so the dashboard may call
:func:`write_report` from any thread.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import datetime as _dt
import html
import io
import math
import pathlib
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.clinic import NOTE_FILE
from rehab_app.engine.jit import records
from rehab_app.engine.kernels.metrics import METRICS, add_rows
from rehab_app.engine.layout import LAYOUT, MODE_SAFE_STOP
from rehab_app.errors import InvalidInputError, RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_bytes, atomic_write_text, display_name, read_json_file
from rehab_app.patients import Patient
from rehab_app.session_files import session_from_data
from rehab_app.recording import load_samples, metrics_summary, read_run
from rehab_app.trajectory import repetitions_done

REPORT_FILE = "report.html"
MAX_PLOT_POINTS = 20_000
"""Longer series are drawn as a min/max envelope of this many points (peaks are kept)."""

REQUIRED_COLUMNS: tuple[str, ...] = (
    "t",
    *(f"{p}_{j}" for p in ("q_d", "q", "dq_d", "dq", "u") for j in JOINT_NAMES),
)

_STATUS_TEXT = {
    "completed": "Completed",
    "stopped": "Stopped",
    "fault": "Fault",
    "incomplete": "Incomplete (interrupted)",
}
_STATUS_COLOUR = {"completed": "#2f7d32", "stopped": "#b26a00", "fault": "#b00020",
                  "incomplete": "#5f6368"}


@dataclasses.dataclass
class RunRecord:
    """A run folder as read for the report.

    Attributes:
        path: The run folder.
        record: Content of ``session.json`` (``session``, ``software``, ``started_at``…).
        metrics: Final metrics, or for an interrupted run metrics recomputed from
            ``samples`` (with ``status`` ``incomplete``).
        samples: Columns of ``samples.csv`` (SI units), complete lines only.
    """

    path: pathlib.Path
    record: dict[str, Any]
    metrics: dict[str, Any]
    samples: dict[str, np.ndarray]

    @property
    def session(self) -> dict[str, Any]:
        return self.record.get("session", {})

    @property
    def status(self) -> str:
        return str(self.metrics.get("status", "incomplete"))

    @property
    def n_samples(self) -> int:
        return len(self.samples["t"])

    @property
    def stop_time_s(self) -> float | None:
        t = self.metrics.get("stopped_at_s")
        return float(t) if isinstance(t, int | float) else None

    @property
    def reason(self) -> str | None:
        return self.metrics.get("fault_reason") or self.metrics.get("stop_reason")

    def joint(self, prefix: str) -> np.ndarray:
        """Per-joint columns ``<prefix>_<joint>``, shape ``(samples, n_joints)``."""
        return np.column_stack([self.samples[f"{prefix}_{j}"] for j in JOINT_NAMES])

    def safe_stop_mask(self) -> np.ndarray:
        mode = self.samples.get("mode")
        if mode is None:
            return np.zeros(self.n_samples, dtype=bool)
        return mode == MODE_SAFE_STOP


def _not_a_run(path: pathlib.Path, why: str) -> InvalidInputError:
    return InvalidInputError.single(
        "RUN_DIR", path.name, f"is not a run folder ({why}); run folders are made by "
        "'rehab-app run' and hold session.json, samples.csv and metrics.json",
        source=str(path),
    )


def read_run_record(run_dir: pathlib.Path | str) -> RunRecord:
    """Read a run folder for the report; :class:`InvalidInputError` if it is not one."""
    path = pathlib.Path(run_dir)
    if not path.exists():
        raise InvalidInputError.single("RUN_DIR", path.name, "does not exist", source=str(path))
    if not path.is_dir():
        raise _not_a_run(path, "not a folder")
    missing = [n for n in ("session.json", "samples.csv") if not (path / n).exists()]
    if missing:
        raise _not_a_run(path, "no " + " or ".join(missing))
    record = read_json_file(path / "session.json")
    if not isinstance(record, dict) or not isinstance(record.get("session"), dict):
        raise _not_a_run(path, "session.json holds no session")
    samples_path = str(path / "samples.csv")
    try:
        samples = load_samples(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidInputError.single(
            "(file)", "samples.csv", f"must hold the run's numeric samples ({exc})",
            source=samples_path,
        ) from None
    absent = [c for c in REQUIRED_COLUMNS if c not in samples]
    if absent:
        raise InvalidInputError.single(
            "(file)", "samples.csv",
            "must have the columns of a run; missing " + ", ".join(absent), source=samples_path,
        )
    run = read_run(path)
    if run.damaged:
        raise _not_a_run(path, f"damaged: {run.problem}")
    metrics = run.metrics
    if metrics.get("status", "incomplete") == "incomplete":
        metrics = _metrics_from_samples(samples, record)
    return RunRecord(path, record, metrics, samples)


def _first_cycle_s(session: dict[str, Any]) -> float:
    """Length of the longest joint's cycle (steady state starts after it), s."""
    cycles = []
    protocol = session.get("protocol", {})
    for joint in JOINT_NAMES:
        motion = protocol.get(joint)
        if isinstance(motion, dict):
            try:
                cycles.append(float(motion["period_s"]) + 2.0 * float(motion.get("hold_s", 0.0)))
            except (KeyError, TypeError, ValueError):
                continue
    return max(cycles, default=0.0)


def _metrics_from_samples(samples: dict[str, np.ndarray], record: dict[str, Any]) -> dict[str, Any]:
    """Metrics of an interrupted run, from the samples on disk (``status`` ``incomplete``)."""
    session = record.get("session", {})
    n = len(samples["t"])
    try:
        dt = float(session.get("plant", {}).get("dt_s", 0.001))
    except (TypeError, ValueError):
        dt = 0.001
    metrics: dict[str, Any] = {
        "status": "incomplete",
        "duration_s": round(float(samples["t"][-1]) + dt, 6) if n else 0.0,
        "steps": n,
        "joints": list(JOINT_NAMES),
        "controller": session.get("controller", {}).get("name"),
    }
    if n:
        rows = np.column_stack([samples.get(c, np.zeros(n)) for c in LAYOUT.columns])
        sums = records(np.zeros(1, METRICS))
        steady_after = _first_cycle_s(session)
        add_rows(sums[0], rows, dt, steady_after)
        metrics.update(metrics_summary(sums[0], dt, steady_after))
    return metrics


# -- figures ---------------------------------------------------------------------------------


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_PLOT_POINTS):
    """``(t, y)`` reduced to about ``max_points`` points: each bucket's min and max, in time
    order, so spikes and chattering stay visible."""
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    size = math.ceil(n / buckets)
    pad = buckets * size - n
    yy = np.concatenate([y, np.full(pad, y[-1])]).reshape(buckets, size)
    tt = np.concatenate([t, np.full(pad, t[-1])]).reshape(buckets, size)
    i_min, i_max = yy.argmin(axis=1), yy.argmax(axis=1)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    rows = np.arange(buckets)
    t_out = np.column_stack([tt[rows, first], tt[rows, second]]).ravel()
    y_out = np.column_stack([yy[rows, first], yy[rows, second]]).ravel()
    return t_out, y_out


def _mark_stop(ax, run: RunRecord, t: np.ndarray, label: bool) -> None:
    """Shade the safe stop and draw the stop time (or the end of an interrupted record)."""
    mask = run.safe_stop_mask()
    if mask.any():
        start = t[np.argmax(mask)]
        ax.axvspan(start, t[-1], color="#f4c7c3", alpha=0.5, lw=0,
                   label="safe stop" if label else None)
    if run.stop_time_s is not None:
        ax.axvline(run.stop_time_s, color="#b00020", ls="--", lw=1.2,
                   label=f"{run.status} at {run.stop_time_s:.2f} s" if label else None)
    if run.status == "incomplete" and len(t):
        ax.axvline(t[-1], color="#5f6368", ls=":", lw=1.2,
                   label="recording ends (interrupted)" if label else None)


def _joint_figure(run: RunRecord, title: str, ylabel: str,
                  curves: Sequence[tuple[str, np.ndarray, dict[str, Any]]]):
    """One subplot per joint; ``curves`` are ``(label, values (samples, n), style)``."""
    from matplotlib.figure import Figure

    t = run.samples["t"]
    fig = Figure(figsize=(9.0, 2.6 * len(JOINT_NAMES) + 0.6), layout="constrained")
    axes = fig.subplots(len(JOINT_NAMES), 1, sharex=True, squeeze=False)[:, 0]
    for i, (ax, joint) in enumerate(zip(axes, JOINT_NAMES, strict=True)):
        for label, values, style in curves:
            ax.plot(*envelope(t, values[:, i]), label=label, **style)
        _mark_stop(ax, run, t, label=True)
        ax.set_ylabel(f"{joint}\n{ylabel}")
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.legend(loc="upper right", fontsize=8, ncols=4)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=11)
    return fig


def _figures(run: RunRecord) -> list[tuple[str, str, Any]]:
    """``(file name, caption, Figure)`` of every report figure."""
    deg = np.degrees
    dashed = {"ls": "--", "lw": 1.2, "color": "#1f77b4"}
    solid = {"lw": 1.0, "color": "#d62728"}
    out = [
        ("report-position.png", "Desired and measured joint angle (cf. the paper's Fig. 2).",
         _joint_figure(run, "Joint angle", "angle (°)",
                       [("desired q_d", deg(run.joint("q_d")), dashed),
                        ("measured q", deg(run.joint("q")), solid)])),
        ("report-velocity.png", "Desired and measured joint speed (cf. Fig. 3).",
         _joint_figure(run, "Joint speed", "speed (°/s)",
                       [("desired q̇_d", deg(run.joint("dq_d")), dashed),
                        ("measured q̇", deg(run.joint("dq")), solid)])),
    ]
    torque_curves = [("applied u", run.joint("u"), {"lw": 0.9, "color": "#2ca02c"})]
    if all(f"tau_hum_{j}" in run.samples for j in JOINT_NAMES):
        torque_curves.append(("patient τ_hum", run.joint("tau_hum"),
                              {"lw": 0.8, "color": "#9467bd", "alpha": 0.8}))
    out.append(("report-torque.png", "Control torque applied by the drives, and the "
                "patient's torque (cf. Fig. 4).",
                _joint_figure(run, "Joint torque", "torque (N·m)", torque_curves)))
    out.append(("report-error.png", "Tracking error e = q_d − q.",
                _joint_figure(run, "Tracking error", "e (°)",
                              [("e = q_d − q", deg(run.joint("q_d") - run.joint("q")),
                                {"lw": 0.9, "color": "#ff7f0e"})])))
    gain = run.samples.get("switching_gain")
    if gain is not None and np.isfinite(gain).any():
        from matplotlib.figure import Figure

        t = run.samples["t"]
        fig = Figure(figsize=(9.0, 2.8), layout="constrained")
        ax = fig.subplots()
        finite = np.isfinite(gain)
        ax.plot(*envelope(t[finite], gain[finite]), lw=0.9, color="#8c564b", label="θ̂ᵀφ")
        _mark_stop(ax, run, t, label=True)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("gain (N·m)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
        fig.suptitle("Switching gain of the sliding-mode term", fontsize=11)
        out.append(("report-gain.png", "Switching gain θ̂ᵀφ (adaptive controllers).", fig))
    return out


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


# -- page ------------------------------------------------------------------------------------


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _num(value: Any, digits: int = 3) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "–"
    return f"{value:.{digits}f}"


_METRIC_ROWS = (
    ("rmse_deg", "RMSE", "°", 3),
    ("rmse_steady_deg", "RMSE after the first cycle", "°", 3),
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


def _metrics_table(metrics: dict[str, Any]) -> str:
    joints = metrics.get("joints") or list(JOINT_NAMES)
    head = "".join(f"<th>{_e(j)}</th>" for j in joints)
    rows = []
    for key, label, unit, digits in _METRIC_ROWS:
        values = metrics.get(key)
        if not isinstance(values, list):
            continue
        cells = "".join(f"<td>{_num(v, digits)}</td>" for v in values)
        rows.append(f"<tr><th scope='row'>{_e(label)}</th><td>{_e(unit)}</td>{cells}</tr>")
    for key, label, unit, digits in _SESSION_METRIC_ROWS:
        if key in metrics:
            rows.append(f"<tr><th scope='row'>{_e(label)}</th><td>{_e(unit)}</td>"
                        f"<td colspan='{len(joints)}'>{_num(metrics[key], digits)}</td></tr>")
    if not rows:
        return "<p>No metrics: no samples were recorded.</p>"
    return (f"<table class='metrics'><thead><tr><th>metric</th><th>unit</th>{head}</tr>"
            f"</thead><tbody>{''.join(rows)}</tbody></table>")


def _events_table(events: Any) -> str:
    """The session's events (``metrics.json``'s ``events``) as a table, or nothing."""
    if not isinstance(events, list):
        return ""
    rows = "".join(
        f"<tr><td>{_num(e.get('t_s'), 3)}</td><td>{_e(e.get('kind', ''))}</td>"
        f"<td>{_e(e.get('detail', ''))}</td><td>{_e(e.get('source') or '–')}</td></tr>"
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
    planned = m.get("protocol_duration_s")
    rows.append(("Duration", f"{_num(m.get('duration_s'), 2)} s simulated"
                 + (f" of {_num(planned, 2)} s planned" if planned is not None else "")
                 + f", {run.n_samples} samples"))
    if m.get("wall_time_s") is not None:
        rows.append(("Computation", f"{_num(m['wall_time_s'], 2)} s wall time "
                     f"({_num(m.get('realtime_factor'), 1)}× real time)"))
    if run.record.get("started_at"):
        rows.append(("Started", str(run.record["started_at"])))
    software = run.record.get("software", {})
    if software:
        rows.append(("Software", ", ".join(f"{k} {v}" for k, v in software.items())))
    return rows


PAGE_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2rem auto;max-width:60rem;
color:#202124;padding:0 1rem;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem} h2{font-size:1.2rem;margin-top:2rem}
.status{display:inline-block;padding:.15rem .6rem;border-radius:1rem;color:#fff;font-weight:600}
.notice{border-left:4px solid;padding:.5rem 1rem;margin:1rem 0;background:#f8f9fa}
table{border-collapse:collapse;margin:.5rem 0} th,td{padding:.3rem .7rem;text-align:left;
border-bottom:1px solid #e0e0e0;vertical-align:top} table.metrics td{text-align:right}
figure{margin:1.5rem 0} figure img{width:100%;max-width:100%;height:auto;
border:1px solid #e0e0e0} figcaption{color:#5f6368;font-size:.9rem}
h3{font-size:1.05rem;margin-top:1.5rem} .note{white-space:pre-wrap;overflow-wrap:anywhere}
table.clinical th[scope=row]{width:12rem;max-width:40%} td.num{text-align:right}
td,th{overflow-wrap:break-word} .muted{color:#5f6368} ul.stops{margin:0;padding-left:1.2rem}
@page{size:A4 portrait;margin:15mm}
@media print{
body{margin:0;padding:0;max-width:none;font-size:10pt;line-height:1.3}
h1{font-size:15pt} h2{font-size:12pt;margin-top:1.2rem} h3{font-size:10.5pt}
h1,h2,h3{break-after:avoid;page-break-after:avoid}
table{width:100%} th,td{padding:.15rem .4rem}
tr,figure,img,.notice{break-inside:avoid;page-break-inside:avoid}
thead{display:table-header-group}
figure{margin:.8rem 0} figure img{border:0}
.status{-webkit-print-color-adjust:exact;print-color-adjust:exact;border:1px solid #202124}
.appendix{break-before:page;page-break-before:always}
}
"""
"""The pages' style (the progress report uses it too): screen, and print on A4 portrait
with 15 mm margins, no table row or figure split across pages, nothing wider than the
page."""


# -- clinical summary ------------------------------------------------------------------------

_STOP_KINDS = {"emergency stop": "Emergency stop", "stop": "Stop"}
_STOP_SOURCES = {"cli": "the command line"}


def when_text(started_at: Any) -> str:
    """An ISO time stamp as ``YYYY-MM-DD HH:MM`` (the text as recorded if not one)."""
    if not isinstance(started_at, str) or not started_at:
        return "–"
    try:
        when = _dt.datetime.fromisoformat(started_at)
    except ValueError:
        return started_at
    return f"{when:%Y-%m-%d %H:%M}"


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
    t = run.metrics.get("protocol_t_s")
    if isinstance(t, bool) or not isinstance(t, int | float):
        return None
    try:
        session = session_from_data(run.session)
    except InvalidInputError:
        return None
    return repetitions_done(session.protocol, float(t), step_s=session.plant.dt_s)


def _pair(values: Any, i: int) -> tuple[Any, Any]:
    pair = values[i] if isinstance(values, list) and i < len(values) else None
    return (pair[0], pair[1]) if isinstance(pair, list | tuple) and len(pair) == 2 else (None, None)


def _at(values: Any, i: int) -> Any:
    return values[i] if isinstance(values, list) and i < len(values) else None


def range_text(lo: Any, hi: Any) -> str:
    """An achieved range ``min–max°`` (``–`` if unknown)."""
    if _num(lo) == "–" or _num(hi) == "–":
        return "–"
    return f"{lo:.1f}–{hi:.1f}°"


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
            f"<tr><th scope='row'>{_e(joint)}</th><td class='num'>{_e(reps)}</td>"
            f"<td class='num'>{_e(range_text(*_pair(m.get('range_reached_deg'), i)))}</td>"
            f"<td class='num'>{_num(_at(m.get('rmse_deg'), i), 3)}</td>"
            f"<td class='num'>{_num(_at(m.get('resistance_nm'), i), 2)}</td></tr>")
    return ("<table class='achieved'><thead><tr><th>joint</th><th>repetitions done / "
            "planned</th><th>achieved range (min–max)</th><th>RMSE (°)</th><th>resistance, "
            "mean |patient torque| (N·m)</th></tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def _stops(run: RunRecord) -> tuple[int, str]:
    """The number of emergency stops, and the stops (HTML list, or ``None``) from the
    events."""
    events = run.metrics.get("events")
    items, emergency = [], 0
    for event in events if isinstance(events, list) else []:
        if not isinstance(event, dict) or event.get("kind") not in _STOP_KINDS:
            continue
        emergency += event["kind"] == "emergency stop"
        source = str(event.get("source") or "")
        who = f" (asked by {_e(_STOP_SOURCES.get(source, source))})" if source else ""
        reason = str(event.get("detail") or "no reason recorded")
        items.append(f"<li>t = {_num(event.get('t_s'), 2)} s: "
                     f"{_STOP_KINDS[event['kind']]}: {_e(reason)}{who}</li>")
    return emergency, (f"<ul class='stops'>{''.join(items)}</ul>" if items else "None")


def _outcome(run: RunRecord) -> str:
    text = _STATUS_TEXT.get(run.status, run.status)
    if run.status in ("fault", "stopped"):
        return f"{text}: {run.reason or 'no reason recorded'}"
    return text


def therapist_note(run_dir: pathlib.Path | str) -> str:
    """The therapist's note kept in the run folder (``""`` if none)."""
    with contextlib.suppress(InvalidInputError, KeyError, TypeError, OSError):
        note = read_json_file(pathlib.Path(run_dir) / NOTE_FILE)["note"]
        if isinstance(note, str):
            return note.strip()
    return ""


def patient_rows(patient: Patient) -> list[tuple[str, str]]:
    """The record's profile as (label, text) rows (plain text: escape it)."""
    rows = []
    if patient.birth_year is not None:
        rows.append(("Born", str(patient.birth_year)))
    rows += [("Sex", patient.sex), ("Height", f"{patient.height_m:.2f} m"),
             ("Mass", f"{patient.mass_kg:g} kg"), ("Affected side", patient.affected_side),
             ("Diagnosis", patient.diagnosis or "–")]
    for joint in JOINT_NAMES:
        rom = patient.rom(joint)
        rows.append((f"Measured range, {joint}", rom.text() if rom is not None
                     else "not measured"))
    return rows


def _clinical_summary(run: RunRecord, patient: Patient | None) -> str:
    s, m = run.session, run.metrics
    code = str(s.get("patient") or "")
    rows: list[tuple[str, str]] = []  # (label, HTML)
    notice = ""
    if not code:
        rows.append(("Patient", "Demo run (no patient)"))
    elif patient is not None and patient.code == code:
        rows.append(("Patient", _e(patient.label)))
        rows += [(k, _e(v)) for k, v in patient_rows(patient)]
    else:
        rows.append(("Patient", _e(code)))
    if patient is not None and patient.code != code:
        notice = ("<div class='notice' style='border-color:#b26a00'>The patient record given "
                  f"({_e(patient.code)}) is not this run's patient; its details are not "
                  "shown.</div>")
    rows.append(("Date and time", _e(when_text(run.record.get("started_at")))))
    rows.append(("Session", _e(s.get("title") or s.get("name", run.path.name))))
    rows.append(("Protocol", _e(protocol_words(s.get("protocol")))))
    rows.append(("Outcome", _e(_outcome(run))))
    paused, pauses = m.get("paused_s"), m.get("pauses")
    if _num(paused) == "–":
        rows.append(("Time paused", "–"))
    else:
        count = (f" ({pauses} pause{'' if pauses == 1 else 's'})"
                 if isinstance(pauses, int) and not isinstance(pauses, bool) else "")
        rows.append(("Time paused", f"{_num(paused, 1)} s{count}"))
    emergency, stops = _stops(run)
    rows.append(("Emergency stops", str(emergency)))
    rows.append(("Stops", stops))
    note = therapist_note(run.path)
    rows.append(("Therapist's note", f"<span class='note'>{_e(note)}</span>" if note
                 else "<span class='muted'>No note</span>"))
    table = "".join(f"<tr><th scope='row'>{_e(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return (f"<h2>Clinical summary</h2>{notice}<table class='clinical'>{table}</table>"
            f"<h3>Achieved</h3>{_achieved_table(run)}")


def _page(run: RunRecord, figures: Sequence[tuple[str, str]],
          patient: Patient | None = None) -> str:
    s, m = run.session, run.metrics
    status = run.status
    colour = _STATUS_COLOUR.get(status, "#5f6368")
    name = s.get("title") or s.get("name", run.path.name)  # as Session.display_name
    notices = []
    if status in ("fault", "stopped"):
        at = f" at t = {run.stop_time_s:.3f} s" if run.stop_time_s is not None else ""
        what = "A fault stopped the session" if status == "fault" else "The session was stopped"
        notices.append(
            f"{what}{at}: <strong>{_e(run.reason or 'no reason recorded')}</strong>. "
            "The safe stop then brought the arm to rest (shaded in the figures); metrics "
            "of tracking cover the protocol up to the stop.")
    if status == "incomplete":
        last = f" up to t = {run.samples['t'][-1]:.3f} s" if run.n_samples else ""
        notices.append(
            "This run is <strong>incomplete</strong>: it was interrupted before it ended "
            f"(metrics.json was never finalised). The report shows the {run.n_samples} "
            f"samples that reached the disk{last}; the metrics below are computed from them.")
    warnings = m.get("warnings") or []
    notice_html = "".join(
        f"<div class='notice' style='border-color:{colour}'>{text}</div>" for text in notices
    )
    summary = "".join(f"<tr><th scope='row'>{_e(k)}</th><td>{_e(v)}</td></tr>"
                      for k, v in _summary_rows(run))
    warning_html = ""
    if warnings:
        items = "".join(f"<li>t = {_num(w.get('t_s'), 3)} s: {_e(w.get('message', ''))}</li>"
                        for w in warnings if isinstance(w, dict))
        warning_html = f"<h3>Warnings</h3><ul>{items}</ul>"
    figure_html = "".join(
        f"<figure><img src='{_e(file)}' alt='{_e(caption)}'>"
        f"<figcaption>{_e(caption)}</figcaption></figure>"
        for file, caption in figures
    ) or "<p>No figures: no samples were recorded.</p>"
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>Session report: {_e(name)}</title><style>{PAGE_CSS}</style></head><body>"
        f"<h1>Session report: {_e(name)}</h1>"
        f"<p><span class='status' style='background:{colour}'>"
        f"{_e(_STATUS_TEXT.get(status, status))}</span> &nbsp;run folder "
        f"<code>{_e(run.path.name)}</code></p>"
        f"{notice_html}"
        f"{_clinical_summary(run, patient)}"
        f"<h2>Figures</h2>{figure_html}"
        "<section class='appendix'><h2>Appendix: engineering detail</h2>"
        f"<h3>Session</h3><table>{summary}</table>"
        f"<h3>Metrics</h3>{_metrics_table(m)}"
        "<p>Angles in degrees, torques in N·m; e = q_d − q. Tracking metrics cover the "
        "protocol while it moves (not while held paused, nor the safe stop); torque "
        "metrics cover every recorded step.</p>"
        f"{warning_html}"
        f"{_events_table(m.get('events'))}"
        "</section></body></html>\n"
    )


def write_report(run_dir: pathlib.Path | str, patient: Patient | None = None) -> pathlib.Path:
    """Write the report of the run folder ``run_dir`` into it; returns the HTML's path.

    ``patient`` is the record of the run's patient (the code in ``session.json``), for the
    header's profile and measured ranges; without it the code alone is shown. A record of
    another patient is not shown (the page says so).

    Raises:
        InvalidInputError: ``run_dir`` is not a readable run folder.
    """
    run = read_run_record(run_dir)
    written: list[tuple[str, str]] = []
    path = run.path / REPORT_FILE
    try:
        if run.n_samples:
            for file, caption, fig in _figures(run):
                atomic_write_bytes(run.path / file, _png(fig))
                written.append((file, caption))
        atomic_write_text(path, _page(run, written, patient))
    except OSError as exc:
        raise RecordingError(f"cannot write the report into {display_name(str(run.path))}: "
                             f"{exc.strerror or exc}") from None
    return path


_IMG_SRC = re.compile(r"<img src='([A-Za-z0-9._-]+\.png)'")


def self_contained_html(report_path: pathlib.Path | str) -> str:
    """The report page with its figures inlined as ``data:`` URIs: one file that can be
    downloaded or mailed on its own (the page in the run folder links the PNG files)."""
    report_path = pathlib.Path(report_path)
    folder = report_path.parent

    def inline(match: re.Match) -> str:
        png = (folder / match[1]).read_bytes()
        return f"<img src='data:image/png;base64,{base64.b64encode(png).decode('ascii')}'"

    return _IMG_SRC.sub(inline, report_path.read_text(encoding="utf-8"))


__all__ = [
    "PAGE_CSS",
    "REPORT_FILE",
    "RunRecord",
    "patient_rows",
    "protocol_words",
    "range_text",
    "read_run_record",
    "self_contained_html",
    "therapist_note",
    "when_text",
    "write_report",
]
