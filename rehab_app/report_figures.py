"""The session report's figures: desired and measured joint angle and speed, the applied
and the patient's torque, the tracking error and the switching gain, per joint (the
paper's figures 2–4), with a run's stop drawn on each and its safe stop shaded.

Long series are drawn as a min/max envelope (:func:`envelope`), so peaks and chattering
stay visible. Only matplotlib's object-oriented API is used (no ``pyplot`` state), so the
figures may be drawn from any thread.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.report_data import RunRecord
from rehab_app.report_page import Figure, png

MAX_PLOT_POINTS = 20_000
"""Longer series are drawn as a min/max envelope of this many points (peaks are kept)."""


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


def figures(run: RunRecord) -> list[Figure]:
    """Every figure of the report of ``run`` (a run with samples), rendered."""
    return [Figure(file, caption, png(fig)) for file, caption, fig in _drawn(run)]


def _drawn(run: RunRecord) -> list[tuple[str, str, Any]]:
    """``(file name, caption, matplotlib Figure)`` of every report figure."""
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


__all__ = ["MAX_PLOT_POINTS", "envelope", "figures"]
