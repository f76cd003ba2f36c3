"""Live plots (viser's uPlot) over a rolling window of the running session's samples.

The clinical plots, for every screen: the patient's joint angles against the target
(solid and dashed, in different shades: they can be told apart in the legend too), the
tracking error, and the applied torque — scaled to the torque itself, with the torque
limits as shaded bands beyond them. The engineer's plots, on request: the sliding
variable ``s`` and the AITSMC's switching gain ``θ̂ᵀφ``.

Time is the **session's time** (since Start): it goes on while the session is paused,
and a pause shows as a grey band as long as the pause (protocol time, which stands still
then, would squeeze a long pause into one instant and the window into a dot). During a
safe stop the reference is no longer followed: the target and the error are
left out.

:func:`plot_frame` computes what to draw once per UI tick; each screen's plots then take
it (:meth:`ClinicalPlots.show`). A plot update sends every array of the plot, so the
window is decimated to at most :data:`MAX_POINTS` points, picked by absolute sample
index so that a point does not jitter as the window slides.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TypedDict, Unpack

import numpy as np
import viser

from rehab_app.engine.layout import LAYOUT, MODE_PAUSED, MODE_SAFE_STOP
from rehab_app.exoskeleton import JOINT_NAMES

WINDOW_S = 10.0
"""Rolling window of the plots, s (session time)."""

MAX_POINTS = 200
"""Points per plotted series (the ring holds 100 samples per second)."""

JOINT_TITLES = {"shoulder": "Shoulder", "elbow": "Elbow"}
ANGLE_COLORS = {"shoulder": "#1864ab", "elbow": "#d9480f"}
TARGET_COLORS = {"shoulder": "#74c0fc", "elbow": "#ffa94d"}
TARGET_STROKES = {"shoulder": "rgba(116, 192, 252, 0.8)", "elbow": "rgba(255, 169, 77, 0.8)"}
"""The target: a wide, translucent dashed line drawn over the measured one, so that both
show where they coincide (the page draws its legend marker dashed too)."""
ERROR_SPAN_DEG = 0.5
"""The tracking-error axis spans at least ±this: an error of a few thousandths of a
degree is flat at 0, not a span of identical labels ("0, −0, −0")."""
LIMIT_FILL = {"shoulder": "rgba(24, 100, 171, 0.12)", "elbow": "rgba(217, 72, 15, 0.12)"}
PAUSE_COLOR = "rgba(134, 142, 150, 0.35)"
GAIN_COLOR = "#2f9e44"

_BEYOND = 1e9  # a limit band is filled from the limit to here (clipped to the plot)
_X_SCALE = viser.uplot.Scale(time=False, auto=True)
_LEGEND = viser.uplot.Legend(show=True, live=False)
_HEIGHT_PX = 200
_PADDING = (12, 24, 0, 0)  # top, right, bottom, left (px): room for the top tick label


@dataclasses.dataclass(frozen=True)
class PlotFrame:
    """What every plot shows at one tick: the data of each plot by name."""

    sample_count: int
    data: dict[str, tuple[np.ndarray, ...]]
    has_sliding: bool
    has_gain: bool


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


def plot_frame(samples: np.ndarray, sample_count: int,
               torque_limit_nm: np.ndarray) -> PlotFrame | None:
    """The data of every plot for the newest samples (rows of :data:`LAYOUT`), or
    ``None`` if there are none."""
    if len(samples) == 0:
        return None
    x = LAYOUT.of(samples, "t")
    samples = samples[x >= x[-1] - WINDOW_S]
    rows = decimate(samples, sample_count, MAX_POINTS)
    x = LAYOUT.of(rows, "t")
    mode = LAYOUT.of(rows, "mode")
    q = np.degrees(LAYOUT.of(rows, "q"))
    target = np.degrees(LAYOUT.of(rows, "q_d"))
    target[mode == MODE_SAFE_STOP] = np.nan
    error = target - q
    u = LAYOUT.of(rows, "u")
    s = LAYOUT.of(rows, "s")
    gain = LAYOUT.of(rows, "switching_gain")
    # 1 while paused, else 0, filled down to 0: a band of the pause's width. Not NaN
    # outside the pause: uPlot fills across NaN (it breaks lines only at null).
    paused = np.where(mode == MODE_PAUSED, 1.0, 0.0)
    ones = np.ones_like(x)
    angles, errors, torques, limits, sliding = [], [], [], [], []
    for i, _ in enumerate(JOINT_NAMES):
        angles += [q[:, i], target[:, i]]
        errors.append(error[:, i])
        torques.append(u[:, i])
        limits += [ones * torque_limit_nm[i], ones * -torque_limit_nm[i]]
        sliding.append(s[:, i])
    return PlotFrame(
        sample_count=sample_count,
        data={
            "angles": (x, *angles, paused),
            "error": (x, *errors),
            "torque": (x, *torques, *limits),
            "sliding": (x, *sliding),
            "gain": (x, gain),
        },
        has_sliding=bool(np.isfinite(s).any()),
        has_gain=bool(np.isfinite(gain).any()),
    )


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


def _empty(n: int) -> tuple[np.ndarray, ...]:
    """Placeholder data: the window's time span with no values.

    Never send zero-length data: the viser client then keeps NaN x bounds forever.
    """
    t = np.array([0.0, WINDOW_S])
    return (t, *(np.full(2, np.nan) for _ in range(n - 1)))


class SeriesOptions(TypedDict, total=False):
    """The uPlot options that :func:`series` passes on, typed as :class:`viser.uplot.Series`
    declares them."""

    scale: str
    show: bool
    fill: str
    fillTo: float
    points: viser.uplot.Series_Points


def series(label: str, color: str, dash: bool = False, width: float = 1.5,
           **options: Unpack[SeriesOptions]) -> viser.uplot.Series:
    """A line of ``color``, dashed if ``dash``; ``options`` are uPlot's (points, fill…)."""
    line = viser.uplot.Series(label=label, stroke=color, width=width, **options)
    if dash:
        line["dash"] = (8.0, 6.0)
    return line


def _axes(y_label: str) -> tuple[viser.uplot.Axis, viser.uplot.Axis]:
    return (viser.uplot.Axis(label="session time (s)"),
            viser.uplot.Axis(label=y_label, space=24))


_T = viser.uplot.Series(label="t (s)")


def _add_plot(gui: viser.GuiApi, lines: tuple[viser.uplot.Series, ...], title: str,
              y_label: str, **scales: viser.uplot.Scale) -> viser.GuiUplotHandle:
    """A plot of ``lines`` (the first: time) against session time, empty until drawn;
    ``scales``: the plot's own besides the time axis's."""
    return gui.add_uplot(_empty(len(lines)), lines, title=title, axes=_axes(y_label),
                         scales={"x": _X_SCALE, **scales}, legend=_LEGEND, height=_HEIGHT_PX,
                         padding=_PADDING)


class _Plots:
    """Handles of some plots, each fed from :class:`PlotFrame` by name."""

    names: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.last_count = -1

    def handle(self, name: str) -> viser.GuiUplotHandle:
        return getattr(self, name)

    def clear(self) -> None:
        for name in self.names:
            handle = self.handle(name)
            handle.data = _empty(len(handle.data))
        self.last_count = -1

    def show(self, frame: PlotFrame | None) -> bool:
        """Draw ``frame`` unless it was drawn already; returns whether anything was sent."""
        if frame is None or frame.sample_count == self.last_count:
            return False
        self.last_count = frame.sample_count
        self._draw(frame)
        return True

    def _draw(self, frame: PlotFrame) -> None:
        for name in self.names:
            set_data(self.handle(name), frame.data[name])


class ClinicalPlots(_Plots):
    """Joint angles against the target, tracking error, torque with its limits."""

    names = ("angles", "error", "torque")

    def __init__(self, gui: viser.GuiApi) -> None:
        super().__init__()
        angle_series, error_series, torque_series, limit_series = [], [], [], []
        for joint in JOINT_NAMES:
            title = JOINT_TITLES[joint]
            angle_series += [series(f"{title} angle", ANGLE_COLORS[joint], width=2.0),
                             series(f"{title} target", TARGET_STROKES[joint], dash=True,
                                    width=4.0)]
            error_series.append(series(f"{title} error", ANGLE_COLORS[joint], width=2.0))
            torque_series.append(series(f"{title} torque", ANGLE_COLORS[joint], width=2.0))
            limit_series += [
                series(f"{title} limit", TARGET_COLORS[joint], width=1.0, scale="limits",
                        fill=LIMIT_FILL[joint], fillTo=_BEYOND),
                series(f"−{title.lower()} limit", TARGET_COLORS[joint], width=1.0,
                        scale="limits", fill=LIMIT_FILL[joint], fillTo=-_BEYOND, show=True),
            ]
        pause = series("Paused", PAUSE_COLOR, width=0.0, scale="flag", fill=PAUSE_COLOR,
                       fillTo=0.0)
        self.angles = _add_plot(
            gui, (_T, *angle_series, pause), "Joint angle and target (°)", "angle (°)",
            flag=viser.uplot.Scale(auto=False, range=(0.0, 1.0)),
        )
        soft = {"pad": 0.1, "mode": 1}  # uPlot: the range reaches at least the soft limit
        self.error = _add_plot(gui, (_T, *error_series),
                               "Tracking error: target − angle (°)", "error (°)",
                               y=viser.uplot.Scale(auto=True, range={  # type: ignore[typeddict-item]
                                   "min": {**soft, "soft": -ERROR_SPAN_DEG},
                                   "max": {**soft, "soft": ERROR_SPAN_DEG}}))
        # The limits are on a scale derived from the torque's: they never stretch it.
        self.torque = _add_plot(
            gui, (_T, *torque_series, *limit_series),
            "Torque applied by the robot (N·m); beyond the limits: shaded", "torque (N·m)",
            limits={"from": "y"},
        )


class EngineerPlots(_Plots):
    """The sliding variable and the switching gain, for the controller's engineer."""

    names = ("sliding", "gain")

    def __init__(self, gui: viser.GuiApi) -> None:
        super().__init__()
        s_series = [series(f"s {joint}", ANGLE_COLORS[joint]) for joint in JOINT_NAMES]
        self.sliding = _add_plot(gui, (_T, *s_series), "Sliding variable s (rad/s)",
                                 "s (rad/s)")
        self.gain = _add_plot(gui, (_T, series("θ̂ᵀφ", GAIN_COLOR)),
                              "Adaptive switching gain θ̂ᵀφ (N·m)", "θ̂ᵀφ (N·m)")
        self.note = gui.add_markdown(
            "The selected controller has no sliding variable or no switching gain: "
            "its plot is hidden.", visible=False)

    def _draw(self, frame: PlotFrame) -> None:
        self.sliding.visible = frame.has_sliding
        self.gain.visible = frame.has_gain
        self.note.visible = not (frame.has_sliding and frame.has_gain)
        if frame.has_sliding:
            set_data(self.sliding, frame.data["sliding"])
        if frame.has_gain:
            set_data(self.gain, frame.data["gain"])


__all__ = ["MAX_POINTS", "WINDOW_S", "ClinicalPlots", "EngineerPlots", "PlotFrame",
           "SeriesOptions", "decimate", "plot_frame", "series", "set_data"]
