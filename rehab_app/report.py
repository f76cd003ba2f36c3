"""The session report: figures and metrics of one recorded run, for therapists and papers.

:func:`write_report` reads a run folder (:mod:`rehab_app.recording`) and writes, into the
same folder,

- ``report-position.png``, ``report-velocity.png``, ``report-torque.png``: desired and
  measured joint angle and speed, and the applied torque ``u`` with the patient's
  ``τ_hum``, per joint (the paper's figures 2–4);
- ``report-error.png``: the tracking error ``e = q_d − q`` per joint;
- ``report-gain.png``: the switching gain ``θ̂ᵀφ``, for controllers that have one;
- ``report.html``: a page without external resources that shows the session, the
  outcome, the metrics table, the events (commands with who asked, faults, warnings) and
  the figures above.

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
import dataclasses
import html
import io
import math
import pathlib
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.engine.jit import records
from rehab_app.engine.kernels.metrics import METRICS, add_rows
from rehab_app.engine.layout import LAYOUT, MODE_SAFE_STOP
from rehab_app.errors import InvalidInputError, RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_bytes, atomic_write_text, display_name, read_json_file
from rehab_app.recording import load_samples, metrics_summary, read_run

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
    ("chattering_nm_per_s", "Chattering (total variation of u per second)", "N·m/s", 1),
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
    return ("<h2>Events</h2><table class='events'><thead><tr><th>time (s)</th><th>what</th>"
            f"<th>detail</th><th>who asked</th></tr></thead><tbody>{rows}</tbody></table>")


def _summary_rows(run: RunRecord) -> list[tuple[str, str]]:
    s = run.session
    m = run.metrics
    rows: list[tuple[str, str]] = []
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


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2rem auto;max-width:60rem;
color:#202124;padding:0 1rem;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem} h2{font-size:1.2rem;margin-top:2rem}
.status{display:inline-block;padding:.15rem .6rem;border-radius:1rem;color:#fff;font-weight:600}
.notice{border-left:4px solid;padding:.5rem 1rem;margin:1rem 0;background:#f8f9fa}
table{border-collapse:collapse;margin:.5rem 0} th,td{padding:.3rem .7rem;text-align:left;
border-bottom:1px solid #e0e0e0;vertical-align:top} table.metrics td{text-align:right}
figure{margin:1.5rem 0} figure img{width:100%;height:auto;border:1px solid #e0e0e0}
figcaption{color:#5f6368;font-size:.9rem}
"""


def _page(run: RunRecord, figures: Sequence[tuple[str, str]]) -> str:
    s, m = run.session, run.metrics
    status = run.status
    colour = _STATUS_COLOUR.get(status, "#5f6368")
    name = s.get("name", run.path.name)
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
        warning_html = f"<h2>Warnings</h2><ul>{items}</ul>"
    figure_html = "".join(
        f"<figure><img src='{_e(file)}' alt='{_e(caption)}'>"
        f"<figcaption>{_e(caption)}</figcaption></figure>"
        for file, caption in figures
    ) or "<p>No figures: no samples were recorded.</p>"
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>Session report: {_e(name)}</title><style>{_CSS}</style></head><body>"
        f"<h1>Session report: {_e(name)}</h1>"
        f"<p><span class='status' style='background:{colour}'>"
        f"{_e(_STATUS_TEXT.get(status, status))}</span> &nbsp;run folder "
        f"<code>{_e(run.path.name)}</code></p>"
        f"{notice_html}"
        f"<h2>Session</h2><table>{summary}</table>"
        f"<h2>Metrics</h2>{_metrics_table(m)}"
        "<p>Angles in degrees, torques in N·m; e = q_d − q. Tracking metrics cover the "
        "protocol while it moves (not while held paused, nor the safe stop); torque "
        "metrics cover every recorded step.</p>"
        f"{warning_html}"
        f"{_events_table(m.get('events'))}"
        f"<h2>Figures</h2>{figure_html}"
        "</body></html>\n"
    )


def write_report(run_dir: pathlib.Path | str) -> pathlib.Path:
    """Write the report of the run folder ``run_dir`` into it; returns the HTML's path.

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
        atomic_write_text(path, _page(run, written))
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


__all__ = ["REPORT_FILE", "RunRecord", "read_run_record", "self_contained_html", "write_report"]
