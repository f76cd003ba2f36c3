"""Live plots (viser's uPlot) over a rolling window of the runner's samples.

Tab "Tracking": joint angles ``q`` against ``q_d``, the tracking error ``e = q_d − q``, and
the applied torque ``u`` with the torque limits (``q_d`` and ``e`` are left out during a
safe stop, when the reference is no longer followed). Tab "Sliding": the sliding variable ``s``
and the switching gain ``θ̂ᵀφ`` of the AITSMC. Angles are shown in degrees; everything
else in SI units, written in every title and axis.

A plot update sends every array of the plot, so the window is decimated to at most
:data:`MAX_POINTS` points, picked by absolute sample index so that a point does not
jitter as the window slides.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import viser

from rehab_app.engine.layout import LAYOUT
from rehab_app.exoskeleton import JOINT_NAMES

WINDOW_S = 10.0
"""Rolling window of the plots, s."""

MAX_POINTS = 200
"""Points per plotted series (the ring holds 100 samples per second)."""

JOINT_COLORS = {"shoulder": "#1c7ed6", "elbow": "#e8590c"}
LIMIT_COLORS = {"shoulder": "#74c0fc", "elbow": "#ffa94d"}
GAIN_COLOR = "#2f9e44"


_X_SCALE = {"x": viser.uplot.Scale(time=False, auto=True)}
_LEGEND = viser.uplot.Legend(show=True, live=False)
_HEIGHT_PX = 215
_PADDING = (12, 24, 0, 0)  # top, right, bottom, left (px): room for the top tick label


def _series(label: str, color: str, dash: bool = False, width: float = 1.5) -> viser.uplot.Series:
    series = viser.uplot.Series(label=label, stroke=color, width=width)
    if dash:
        series["dash"] = (6.0, 4.0)
    return series


def _axes(y_label: str) -> tuple[viser.uplot.Axis, viser.uplot.Axis]:
    return (viser.uplot.Axis(label="t (s)"), viser.uplot.Axis(label=y_label, space=24))


def _empty(n: int) -> tuple[np.ndarray, ...]:
    """Placeholder data: the window's time span with no values.

    Never send zero-length data: the viser client then keeps NaN x bounds forever.
    """
    t = np.array([0.0, WINDOW_S])
    return (t, *(np.full(2, np.nan) for _ in range(n - 1)))


@dataclasses.dataclass
class LivePlots:
    """Handles of the live plots; :meth:`show` draws a window of samples."""

    angles: viser.GuiUplotHandle
    error: viser.GuiUplotHandle
    torque: viser.GuiUplotHandle
    sliding: viser.GuiUplotHandle
    gain: viser.GuiUplotHandle
    note: viser.GuiMarkdownHandle
    last_count: int = -1

    @property
    def handles(self) -> tuple[viser.GuiUplotHandle, ...]:
        return (self.angles, self.error, self.torque, self.sliding, self.gain)

    def clear(self) -> None:
        for handle in self.handles:
            handle.data = _empty(len(handle.data))
        self.last_count = -1

    def show(self, samples: np.ndarray, sample_count: int, torque_limit_nm: np.ndarray) -> bool:
        """Draw the newest samples (rows of :data:`rehab_app.engine.layout.LAYOUT`).

        Does nothing unless there are new samples since the last call; returns whether
        the plots were updated.
        """
        if sample_count == self.last_count or len(samples) == 0:
            return False
        self.last_count = sample_count
        rows = decimate(samples, sample_count, MAX_POINTS)
        t = LAYOUT.of(rows, "t")
        q = np.degrees(LAYOUT.of(rows, "q"))
        q_d = np.degrees(LAYOUT.of(rows, "q_d"))
        # During a safe stop the reference is no longer followed: no q_d, no error.
        q_d[LAYOUT.of(rows, "mode") != 0.0] = np.nan
        e = q_d - q
        u = LAYOUT.of(rows, "u")
        s = LAYOUT.of(rows, "s")
        ones = np.ones_like(t)
        angle_series, error_series, torque_series, s_series = [], [], [], []
        limits = []
        for i, _ in enumerate(JOINT_NAMES):
            angle_series += [q[:, i], q_d[:, i]]
            error_series.append(e[:, i])
            torque_series.append(u[:, i])
            limits += [ones * torque_limit_nm[i], ones * -torque_limit_nm[i]]
            s_series.append(s[:, i])
        set_data(self.angles, (t, *angle_series))
        set_data(self.error, (t, *error_series))
        set_data(self.torque, (t, *torque_series, *limits))
        has_s = bool(np.isfinite(s).any())
        gain = LAYOUT.of(rows, "switching_gain")
        has_gain = bool(np.isfinite(gain).any())
        self.sliding.visible = has_s
        self.gain.visible = has_gain
        if has_s:
            set_data(self.sliding, (t, *s_series))
        if has_gain:
            set_data(self.gain, (t, gain))
        self.note.visible = not (has_s and has_gain)
        return True


def set_data(handle: viser.GuiUplotHandle, data: tuple[np.ndarray, ...]) -> None:
    """Assign a plot's data, skipping viser's per-array type casting.

    ``handle.data = data`` runs a typing-based cast over every array (≈ 0.12 ms per plot,
    about ten times the cost of sending it); the arrays here are already 1-D float64 of
    equal length, which is what that cast produces. Falls back to the public setter if
    the handle does not look like viser 1.1's.
    """
    impl = getattr(handle, "_impl", None)
    queue = getattr(handle, "_queue_update", None)
    if impl is None or queue is None or not hasattr(impl.props, "data"):
        handle.data = data
        return
    data = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in data)
    impl.props.data = data
    queue("data", data)


def decimate(samples: np.ndarray, sample_count: int, max_points: int) -> np.ndarray:
    """At most ``max_points`` rows of ``samples`` (the last ``len(samples)`` of
    ``sample_count`` rows ever written), every k-th by absolute index."""
    n = len(samples)
    step = max(1, math.ceil(n / max_points))
    if step == 1:
        return samples
    first = sample_count - n
    offset = (-first) % step
    return samples[offset::step]


def add_live_plots(gui: viser.GuiApi, tracking: viser.GuiTabHandle,
                   sliding: viser.GuiTabHandle) -> LivePlots:
    """Build the plots into two tabs and return their handles."""
    joint_series = []
    error_series = []
    torque_series = []
    limit_series = []
    s_series = []
    for joint in JOINT_NAMES:
        color = JOINT_COLORS[joint]
        joint_series += [_series(f"q {joint}", color), _series(f"q_d {joint}", color, dash=True)]
        error_series.append(_series(f"e {joint}", color))
        torque_series.append(_series(f"u {joint}", color))
        limit_series += [
            _series(f"+limit {joint}", LIMIT_COLORS[joint], dash=True, width=1.0),
            _series(f"−limit {joint}", LIMIT_COLORS[joint], dash=True, width=1.0),
        ]
        s_series.append(_series(f"s {joint}", color))
    t_series = viser.uplot.Series(label="t (s)")
    common = {"scales": _X_SCALE, "legend": _LEGEND, "height": _HEIGHT_PX, "padding": _PADDING}
    with tracking:
        angles = gui.add_uplot(
            _empty(5), (t_series, *joint_series), title="Joint angle q vs desired q_d (deg)",
            axes=_axes("angle (deg)"), **common,
        )
        error = gui.add_uplot(
            _empty(3), (t_series, *error_series), title="Tracking error e = q_d − q (deg)",
            axes=_axes("error (deg)"), **common,
        )
        torque = gui.add_uplot(
            _empty(7), (t_series, *torque_series, *limit_series),
            title="Applied torque u and torque limits (N·m)", axes=_axes("torque (N·m)"),
            **common,
        )
    with sliding:
        s_plot = gui.add_uplot(
            _empty(3), (t_series, *s_series), title="Sliding variable s (rad/s)",
            axes=_axes("s (rad/s)"), **common,
        )
        gain = gui.add_uplot(
            _empty(2), (t_series, _series("θ̂ᵀφ", GAIN_COLOR)),
            title="Adaptive switching gain θ̂ᵀφ (N·m)", axes=_axes("θ̂ᵀφ (N·m)"), **common,
        )
        note = gui.add_markdown(
            "The selected controller has no sliding variable or no switching gain: "
            "its plot is hidden.",
            visible=False,
        )
    return LivePlots(angles, error, torque, s_plot, gain, note)
