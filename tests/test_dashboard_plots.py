"""Live plots: what is drawn from a window of samples, and how little is sent."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from rehab_app.dashboard.plots import (
    MAX_POINTS,
    WINDOW_S,
    ClinicalPlots,
    EngineerPlots,
    decimate,
    plot_frame,
    set_data,
)
from rehab_app.engine.layout import LAYOUT

LIMITS = np.array([40.0, 25.0])


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def clinical(server) -> ClinicalPlots:
    with server.gui.add_panel().add_tab("Tracking"):
        return ClinicalPlots(server.gui)


@pytest.fixture
def engineer(server) -> EngineerPlots:
    with server.gui.add_panel().add_tab("Engineer"):
        return EngineerPlots(server.gui)


def samples(n: int, first: int = 0, mode: float = 0.0) -> np.ndarray:
    """``n`` rows at 100 Hz from absolute row ``first``: q_d a sine, q lagging by 0.01 rad;
    protocol time equal to time."""
    rows = np.zeros((n, LAYOUT.width))
    t = (first + np.arange(n)) * 0.01
    rows[:, LAYOUT.index("t")] = t
    rows[:, LAYOUT.index("t_protocol")] = t
    q_d = np.column_stack([np.sin(t), 0.5 * np.sin(t)])
    rows[:, LAYOUT.span("q_d")] = q_d
    rows[:, LAYOUT.span("q")] = q_d - 0.01
    rows[:, LAYOUT.span("u")] = np.column_stack([10 * np.cos(t), 5 * np.cos(t)])
    rows[:, LAYOUT.span("s")] = np.column_stack([0.1 * t, -0.1 * t])
    rows[:, LAYOUT.index("switching_gain")] = 2.0
    rows[:, LAYOUT.index("mode")] = mode
    return rows


@pytest.mark.parametrize("n", [1, 150, MAX_POINTS, 1000, 3000])
def test_decimation_keeps_at_most_the_budget(n):
    rows = samples(n)
    out = decimate(rows, n, MAX_POINTS)
    assert 1 <= len(out) <= MAX_POINTS
    if n <= MAX_POINTS:
        assert len(out) == n


def test_decimation_picks_the_same_absolute_samples_as_the_window_slides():
    all_rows = samples(2000)
    a = decimate(all_rows[0:1000], 1000, MAX_POINTS)
    b = decimate(all_rows[37:1037], 1037, MAX_POINTS)
    shared = np.intersect1d(a[:, LAYOUT.index("t")], b[:, LAYOUT.index("t")])
    assert len(shared) >= len(a) - 10, "a sliding window must not make the points jitter"


def test_the_angle_plot_shows_angle_and_target_in_degrees_and_the_torque_its_limits(clinical):
    frame = plot_frame(samples(1000), 1000, LIMITS)
    assert clinical.show(frame)
    x, q_s, target_s, _, target_e, paused = clinical.angles.data
    assert len(x) <= MAX_POINTS and x[-1] - x[0] <= WINDOW_S
    assert np.allclose(target_s - q_s, np.degrees(0.01))
    assert np.allclose(target_e, np.degrees(0.5 * np.sin(x)))
    assert not paused.any()  # never paused
    _, e_s, e_e = clinical.error.data
    assert np.allclose(e_s, np.degrees(0.01)) and np.allclose(e_e, np.degrees(0.01))
    _, u_s, _, up_s, low_s, up_e, low_e = clinical.torque.data
    assert np.allclose(u_s, 10 * np.cos(x))
    assert np.all(up_s == 40.0) and np.all(low_s == -40.0)
    assert np.all(up_e == 25.0) and np.all(low_e == -25.0)


def test_angle_and_target_are_drawn_differently_and_the_limits_do_not_stretch_the_torque(
    clinical,
):
    series = clinical.angles.series
    angle, target = series[1], series[2]
    assert angle["stroke"] != target["stroke"] and "dash" in target and "dash" not in angle
    assert angle["label"] == "Shoulder angle" and target["label"] == "Shoulder target"
    limits = clinical.torque.series[3:]
    assert all(s["scale"] == "limits" and "fill" in s for s in limits)
    assert clinical.torque.scales["limits"]["from"] == "y"


def test_time_is_the_sessions_and_a_pause_is_marked_as_long_as_it_lasted():
    rows = samples(600)
    t_protocol = LAYOUT.index("t_protocol")
    rows[300:, t_protocol] = rows[299, t_protocol] + (rows[300:, LAYOUT.index("t")] - 4.0) \
        .clip(min=0.0)  # stands still from 2.99 s to 4 s (a pause), then goes on
    rows[300:400, LAYOUT.index("mode")] = 2.0
    frame = plot_frame(rows, 600, LIMITS)
    x, *_, paused = frame.data["angles"]
    t = rows[:, LAYOUT.index("t")]
    assert np.all(np.diff(x) > 0.0) and x[-1] == pytest.approx(t[-1], abs=0.03)
    assert set(paused) == {0.0, 1.0}
    marked = x[paused == 1.0]
    assert marked.min() == pytest.approx(3.0, abs=0.03)
    assert marked.max() == pytest.approx(4.0, abs=0.03)


def test_a_long_pause_keeps_the_window_wide():
    rows = samples(2000)  # 20 s, paused for the last 15
    rows[500:, LAYOUT.index("t_protocol")] = rows[499, LAYOUT.index("t_protocol")]
    rows[500:, LAYOUT.index("mode")] = 2.0
    x, *_ = plot_frame(rows, 2000, LIMITS).data["angles"]
    assert x[-1] - x[0] == pytest.approx(WINDOW_S, abs=0.1)  # within a decimation step


def test_no_target_and_error_during_a_safe_stop(clinical):
    rows = np.vstack([samples(100), samples(100, first=100, mode=1.0)])
    clinical.show(plot_frame(rows, 200, LIMITS))
    x, q_s, target_s, _, _, _ = clinical.angles.data
    stopping = x >= 1.0
    assert np.isnan(target_s[stopping]).all() and np.isfinite(target_s[~stopping]).all()
    assert np.isfinite(q_s).all()
    assert np.isnan(clinical.error.data[1][stopping]).all()


def test_plots_are_sent_only_when_there_are_new_samples(clinical):
    assert clinical.show(plot_frame(samples(500), 500, LIMITS))
    assert not clinical.show(plot_frame(samples(500), 500, LIMITS))
    assert clinical.show(plot_frame(samples(500, first=1), 501, LIMITS))
    assert not clinical.show(None)


def test_the_engineer_plots_show_the_sliding_variable_and_gain_when_there_are_some(engineer):
    engineer.show(plot_frame(samples(300), 300, LIMITS))
    assert engineer.sliding.visible and engineer.gain.visible and not engineer.note.visible
    assert np.allclose(engineer.gain.data[1], 2.0)
    rows = samples(300, first=300)
    rows[:, LAYOUT.span("s")] = np.nan
    rows[:, LAYOUT.index("switching_gain")] = np.nan
    engineer.show(plot_frame(rows, 600, LIMITS))
    assert not engineer.sliding.visible and not engineer.gain.visible and engineer.note.visible


def test_clearing_leaves_a_drawable_placeholder(clinical):
    clinical.show(plot_frame(samples(300), 300, LIMITS))
    clinical.clear()
    for name in clinical.names:
        t, *ys = clinical.handle(name).data
        assert len(t) == 2 and t[1] > t[0], "zero-length data leaves the client's x axis NaN"
        assert all(np.isnan(y).all() for y in ys)


def test_set_data_stores_float64_arrays_on_the_handle(clinical):
    data = (np.arange(5), np.linspace(0.0, 1.0, 5, dtype=np.float32), np.ones(5),
            np.zeros(5), np.zeros(5), np.zeros(5))
    set_data(clinical.angles, data)
    stored = clinical.angles.data
    assert all(a.dtype == np.float64 for a in stored)
    assert all(np.array_equal(a, b) for a, b in zip(stored, data, strict=True))
