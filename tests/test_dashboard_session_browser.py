"""A session in a real browser, as the therapist follows it: the live plots through a
pause and past its limit; a viewer taking control (one question at a time, gone once control has passed). The fixtures are those of :mod:`tests.test_dashboard_browser` (one server for the
module, brought back to its first state before each test; the operator's tab).
"""

from __future__ import annotations

import math

import pytest

from rehab_app.engine.runner import Status
from rehab_app.safety import SafetyConfig
from tests.browser import button, expect, screenshot
from tests.dashboard_helpers import long_session, wait_until
from tests.test_dashboard_browser import browser, first_state, live, open_page, page

pytestmark = [pytest.mark.browser, pytest.mark.slow]

__all__ = ["browser", "first_state", "live", "page"]  # fixtures

ANGLES = """() => {
    const plot = Object.values(window.__viserTestpoints.uplots || {}).find(p =>
        p.chart.root.querySelector('.u-title')?.textContent.startsWith('Joint angle'));
    return plot && plot.chart.data.map(a => Array.from(a));
}"""
"""The angle plot's data as the browser draws it: time, the angles and targets, paused."""


def angles(page) -> list[list[float | None]] | None:
    return page.evaluate(ANGLES)


def start(page, live):
    """Press Start; the new session's runner (not the last test's)."""
    before = live.state.runner
    button(page, "Start").click()
    return wait_until(lambda: live.state.runner is not before and live.state.runner, 60.0,
                      what="the session to start")


def drawn_s(data: list[list[float | None]] | None) -> float:
    """How long a span of measured angles ``data`` holds (0 for the empty plot)."""
    if not data:
        return 0.0
    times = [t for t, q in zip(data[0], data[1], strict=True)
             if q is not None and math.isfinite(q)]
    return times[-1] - times[0] if times else 0.0


def test_a_pause_keeps_the_time_axis_running_and_shows_a_grey_band(page, live):
    live.state.load(long_session(), "long-elbow")
    expect(page.get_by_text("Loaded: long-elbow", exact=False)).to_be_visible()
    runner = start(page, live)
    wait_until(lambda: drawn_s(angles(page)) > 3.0, 120.0, what="3 s of the session drawn")
    button(page, "Pause").click()
    wait_until(lambda: runner.status == Status.PAUSED, 60.0, what="the arm held")
    expect(page.get_by_text("Paused", exact=False).first).to_be_visible()

    def band_s() -> float:
        data = angles(page)
        marked = [t for t, p in zip(data[0], data[-1], strict=True) if p is not None and p > 0.5]
        return max(marked) - min(marked) if marked else 0.0

    wait_until(lambda: band_s() > 3.0, 120.0, what="a grey band 3 s wide")
    assert drawn_s(angles(page)) > 5.0, "the time axis spans the window, not an instant"
    screenshot(page, "dashboard-paused-plots.png")
    button(page, "Stop").click()
    assert runner.wait(timeout=120) is not None


def test_take_control_asks_in_one_dialog_that_closes_once_control_has_passed(browser, page,
                                                                            live):
    viewer = open_page(browser, live)
    try:
        viewer_id = max(live.views)
        button(viewer, "Take control").dblclick()  # a press that seemed lost, pressed again
        asking = viewer.get_by_role("dialog")
        expect(asking).to_have_count(1)
        expect(asking).to_contain_text(f"Screen {live.state.operator + 1} operates")
        asking.get_by_role("button", name="Ask for control").click()
        page.get_by_role("dialog").get_by_role("button", name="Hand over").click()
        wait_until(lambda: live.state.operator == viewer_id, what="the hand-over")
        expect(viewer.get_by_text("You operate this session", exact=False)).to_be_visible()
        expect(viewer.get_by_role("dialog")).to_have_count(0)
        expect(page.get_by_role("dialog")).to_have_count(0)
        # The first screen asks, then the viewer that operates closes its tab: the
        # question names a screen that no longer operates, and it goes.
        button(page, "Take control").click()
        expect(page.get_by_role("dialog")).to_contain_text(f"Screen {viewer_id + 1} operates")
        screenshot(page, "dashboard-take-control.png")
        viewer.close()
        wait_until(lambda: live.state.operator != viewer_id, what="the operator to leave")
        expect(page.get_by_role("dialog")).to_have_count(0)
        button(page, "Take control").click()  # nobody operates: at once
        expect(page.get_by_text("You operate this session", exact=False)).to_be_visible()
    finally:
        viewer.close()


def test_a_pause_held_past_its_limit_is_reminded_then_brings_the_arm_to_rest(page, live):
    session = long_session().with_changes(safety=SafetyConfig(max_pause_s=5.0))
    live.state.load(session, "long-elbow")
    expect(page.get_by_text("Loaded: long-elbow", exact=False)).to_be_visible()
    runner = start(page, live)
    wait_until(lambda: runner.status == Status.RUNNING, 60.0, what="the session to run")
    button(page, "Pause").click()
    reminder = page.get_by_text("or the arm is brought to rest and the session ends",
                                exact=False)
    expect(reminder).to_be_visible(timeout=60_000)
    expect(page.get_by_text("Resume within", exact=False)).to_be_visible()
    screenshot(page, "dashboard-pause-reminder.png")
    result = runner.wait(timeout=120)
    assert result is not None and result.status == Status.STOPPED
    assert result.reason.startswith("paused longer than the 5 s allowed")
    expect(page.get_by_text("The pause lasted longer than allowed", exact=False).first
           ).to_be_visible()


PLOT = """(title) => {
    const plot = Object.values(window.__viserTestpoints.uplots || {}).find(p =>
        p.chart.root.querySelector('.u-title')?.textContent.startsWith(title));
    if (!plot) return null;
    const c = plot.chart, y = c.scales.y;
    return {labels: (c.axes[1]._values || []).map(String), min: y.min, max: y.max,
            widths: c.series.map(s => s.width),
            drawn: c.data[1].filter(v => v !== null && Number.isFinite(v)).length,
            markers: Array.from(c.root.querySelectorAll('.u-legend .u-series')).map(r => [
                r.querySelector('.u-label')?.textContent.trim(),
                getComputedStyle(r.querySelector('.u-marker') || r).borderTopStyle])};
}"""
"""A plot's y axis (labels, range), its series' widths, its points drawn, its legend."""


def test_the_error_axis_keeps_a_readable_span_and_the_target_shows_dashed(page, live):
    live.state.load(long_session(), "long-elbow")
    expect(page.get_by_text("Loaded: long-elbow", exact=False)).to_be_visible()
    runner = start(page, live)
    error = wait_until(lambda: (p := page.evaluate(PLOT, "Tracking error")) and p["drawn"] > 100
                       and p, 120.0, what="the tracking error drawn")
    assert error["max"] - error["min"] >= 1.0, error  # at least ±0.5°
    labels = [label.replace("−", "-") for label in error["labels"]]
    assert "-0" not in labels and len(set(labels)) == len(labels), labels
    angles = page.evaluate(PLOT, "Joint angle")
    assert angles["widths"][2] > angles["widths"][1], "the target is wider than the angle"
    markers = dict(angles["markers"])
    assert markers["Shoulder target"] == "dashed" and markers["Shoulder angle"] == "solid"
    screenshot(page, "dashboard-plots-target-and-error.png")
    button(page, "Stop").click()
    assert runner.wait(timeout=120) is not None
