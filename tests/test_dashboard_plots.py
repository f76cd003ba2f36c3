"""Live plots: what is drawn from a window of samples, and how little is sent."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from rehab_app.dashboard.plots import MAX_POINTS, LivePlots, add_live_plots, decimate, set_data
from rehab_app.engine.layout import LAYOUT


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def plots(server) -> LivePlots:
    panel = server.gui.add_panel()
    return add_live_plots(server.gui, panel.add_tab("Tracking"), panel.add_tab("Sliding"))


def samples(n: int, first: int = 0, mode: float = 0.0) -> np.ndarray:
    """``n`` rows at 100 Hz from absolute row ``first``: q_d a sine, q lagging by 0.01 rad."""
    rows = np.zeros((n, LAYOUT.width))
    t = (first + np.arange(n)) * 0.01
    rows[:, LAYOUT.index("t")] = t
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


def test_plots_show_degrees_error_and_torque_limits(plots):
    rows = samples(1000)
    assert plots.show(rows, 1000, np.array([40.0, 25.0]))
    t, q_s, q_d_s, _, q_d_e = plots.angles.data
    assert len(t) <= MAX_POINTS
    assert np.allclose(q_d_s - q_s, np.degrees(0.01))
    assert np.allclose(q_d_e, np.degrees(0.5 * np.sin(t)))
    _, e_s, e_e = plots.error.data
    assert np.allclose(e_s, np.degrees(0.01)) and np.allclose(e_e, np.degrees(0.01))
    _, u_s, _, up_s, low_s, up_e, low_e = plots.torque.data
    assert np.allclose(u_s, 10 * np.cos(t))
    assert np.all(up_s == 40.0) and np.all(low_s == -40.0)
    assert np.all(up_e == 25.0) and np.all(low_e == -25.0)
    assert plots.sliding.visible and plots.gain.visible and not plots.note.visible
    assert np.allclose(plots.gain.data[1], 2.0)


def test_plots_are_sent_only_when_there_are_new_samples(plots):
    rows = samples(500)
    assert plots.show(rows, 500, np.array([40.0, 25.0]))
    assert not plots.show(rows, 500, np.array([40.0, 25.0]))
    assert plots.show(samples(500, first=1), 501, np.array([40.0, 25.0]))


def test_no_desired_angle_and_error_during_a_safe_stop(plots):
    rows = np.vstack([samples(100), samples(100, first=100, mode=1.0)])
    plots.show(rows, 200, np.array([40.0, 25.0]))
    t, q_s, q_d_s, _, _ = plots.angles.data
    stopping = t >= 1.0
    assert np.isnan(q_d_s[stopping]).all() and np.isfinite(q_d_s[~stopping]).all()
    assert np.isfinite(q_s).all()
    assert np.isnan(plots.error.data[1][stopping]).all()


def test_controllers_without_a_sliding_variable_hide_its_plots(plots):
    rows = samples(300)
    rows[:, LAYOUT.span("s")] = np.nan
    rows[:, LAYOUT.index("switching_gain")] = np.nan
    plots.show(rows, 300, np.array([40.0, 25.0]))
    assert not plots.sliding.visible and not plots.gain.visible and plots.note.visible


def test_clearing_leaves_a_drawable_placeholder(plots):
    plots.show(samples(300), 300, np.array([40.0, 25.0]))
    plots.clear()
    for handle in plots.handles:
        t, *ys = handle.data
        assert len(t) == 2 and t[1] > t[0], "zero-length data leaves the client's x axis NaN"
        assert all(np.isnan(y).all() for y in ys)


def test_set_data_stores_float64_arrays_on_the_handle(plots):
    data = (np.arange(5), np.linspace(0.0, 1.0, 5, dtype=np.float32), np.ones(5),
            np.zeros(5), np.zeros(5))
    set_data(plots.angles, data)
    stored = plots.angles.data
    assert all(a.dtype == np.float64 for a in stored)
    assert all(np.array_equal(a, b) for a, b in zip(stored, data, strict=True))
