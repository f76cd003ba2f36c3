"""The dashboard in a real browser: Debian's Chromium driven by Playwright.

One in-process server (port 0, temporary sessions and runs folders) serves every test of
this module, in order: the page and the arm, choosing a protocol, changing a gain, an
invalid value, then a live session watched by two browsers and ended by the emergency
stop. Screenshots go to ``test-artifacts/``.
"""

from __future__ import annotations

import json

import pytest

from rehab_app import device
from rehab_app.dashboard import Dashboard
from rehab_app.engine.runner import Status
from tests.dashboard_helpers import (
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_ARGS,
    QUICK,
    require_chromium,
    sessions_folder,
    wait_until,
)
from tests.rigs import device_profile

pytestmark = pytest.mark.browser

playwright_api = pytest.importorskip("playwright.sync_api")
expect = playwright_api.expect
expect.set_options(timeout=30_000)

VIEWPORT = {"width": 1440, "height": 920}
LAG_FAULT_S = 5.0
"""The test rig here tolerates a starved loop: two software-rendering Chromium tabs take
both cores of a small machine (loop timing is measured without browsers elsewhere)."""
FOREARM = "/arm/visual/upper_arm/forearm"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    root = tmp_path_factory.mktemp("dashboard")
    rig = device_profile(root, lag_fault_s=LAG_FAULT_S)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(device.ENV, str(rig))
        dashboard = Dashboard(port=0, sessions_dir=sessions_folder(root), runs_dir=root / "runs")
        yield dashboard
        dashboard.close()


@pytest.fixture(scope="module")
def browser():
    require_chromium()
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                    args=CHROMIUM_ARGS)
        yield browser
        browser.close()


def open_page(browser, dashboard: Dashboard):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(dashboard.link)
    expect(page.get_by_role("button", name="Emergency stop")).to_be_enabled(timeout=60_000)
    webgl = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL")
    if webgl.count():
        webgl.get_by_role("button").click()
    return page


@pytest.fixture(scope="module")
def page(browser, live):
    page = open_page(browser, live)
    yield page
    page.close()


def start_button(page):
    return page.get_by_role("button", name="Start", exact=True)


def field(page, label: str):
    """A number or text input by its label (role queries skip the hidden tab)."""
    return page.get_by_role("textbox", name=label, exact=True)


def type_into(page, label: str, text: str) -> None:
    box = field(page, label)
    box.fill(text)
    box.press("Tab")


def plot_points(page, uuid: str) -> int:
    return page.evaluate(
        "(uuid) => { const p = (window.__viserTestpoints.uplots || {})[uuid];"
        " return p ? p.chart.data[0].length : -1; }", uuid)


def pose(page, name: str):
    return page.evaluate(
        "(name) => { const p = window.__viserMutable.nodePoseData[name];"
        " return p ? Array.from(p.wxyz) : null; }", name)


def screenshot(page, name: str) -> None:
    """Save a screenshot once folder and tab animations have finished."""
    page.wait_for_function("() => document.getAnimations().length === 0")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name))


def test_the_page_shows_the_default_session_and_the_arm(page, live):
    expect(page.get_by_text("Status: ready")).to_be_visible()
    expect(start_button(page)).to_be_enabled()
    expect(page.get_by_text("Duration 31 s", exact=False)).to_be_visible()
    nodes = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
    for name in ("/arm", "/arm/visual/upper_arm", FOREARM, "/ghost/visual/upper_arm/forearm",
                 "/arm/visual/upper_arm/forearm/forearm_human/hand/hand_skin"):
        assert name in nodes, name
    assert live.arm_view.joint_frame_names()["elbow"] == FOREARM
    page.wait_for_function("() => window.__viserTestpoints.rendererInfo.render.calls > 0")
    screenshot(page, "dashboard-idle.png")


def test_a_protocol_is_chosen_from_the_sessions_folder(page, live):
    page.get_by_label("Session file", exact=True).click()
    page.get_by_role("option", name=QUICK, exact=True).click()
    wait_until(lambda: live.state.source == QUICK, what="the session to load")
    page.get_by_role("tab", name="Elbow").click()
    expect(field(page, "Period (s)")).to_have_value("4")
    expect(page.get_by_text("Duration 4.5 s", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Shoulder").click()
    expect(page.get_by_role("checkbox", name="Moves")).not_to_be_checked()
    expect(field(page, "Period (s)")).to_be_disabled()


def test_a_gain_changed_in_the_browser_reaches_the_session(page, live):
    page.get_by_text("Gains", exact=True).click()
    type_into(page, "ε boundary layer (rad/s)", "0.2")
    wait_until(lambda: live.state.validate().session is not None
               and live.state.validate().session.controller.gains.epsilon == 0.2,
               what="ε = 0.2 in the session")
    page.get_by_role("button", name="Reset to defaults").click()
    expect(field(page, "ε boundary layer (rad/s)")).to_have_value("0.1")
    assert live.state.valid_session().controller.gains.epsilon == 0.1
    page.get_by_text("Gains", exact=True).click()  # fold it again


def test_an_invalid_value_is_explained_next_to_it_and_start_is_disabled(page, live):
    page.get_by_role("tab", name="Elbow").click()
    type_into(page, "To (deg)", "170")
    message = page.get_by_text("protocol.elbow.range_deg[1] = 170.0: must be within the "
                               "elbow joint limits [-5, 145] deg", exact=False)
    expect(message).to_be_visible()
    expect(page.get_by_text("Elbow · To (deg)", exact=False)).to_be_visible()
    expect(start_button(page)).to_be_disabled()
    type_into(page, "Repetitions", "0")
    expect(page.get_by_text("protocol.elbow.repetitions = 0", exact=False)).to_be_visible()
    screenshot(page, "dashboard-invalid.png")
    type_into(page, "To (deg)", "60")
    type_into(page, "Repetitions", "1")
    expect(message).to_be_hidden()
    expect(start_button(page)).to_be_enabled()


def test_a_live_session_is_shared_by_every_browser_and_the_emergency_stop_records_why(
    browser, page, live
):
    page.get_by_role("tab", name="Elbow").click()
    type_into(page, "Repetitions", "10")  # 40 s: long enough to be stopped
    wait_until(lambda: live.state.value("elbow.repetitions") == 10.0, what="10 repetitions")
    angles = live.plots.angles._impl.uuid
    before = pose(page, FOREARM)
    start_button(page).click()
    wait_until(lambda: live.state.runner is not None, what="the session to start")
    runner = live.state.runner
    expect(page.get_by_text("Status: running")).to_be_visible()
    expect(start_button(page)).to_be_disabled()
    expect(field(page, "Period (s)")).to_be_disabled()
    page.wait_for_function(
        "(uuid) => (window.__viserTestpoints.uplots[uuid]?.chart.data[0].length ?? 0) > 40",
        arg=angles)
    first = plot_points(page, angles)
    page.wait_for_function(
        "([name, before]) => { const p = window.__viserMutable.nodePoseData[name];"
        " return p && Math.abs(p.wxyz[0] - before[0]) > 0.05; }", arg=[FOREARM, before])
    page.wait_for_function(
        "([uuid, n]) => window.__viserTestpoints.uplots[uuid].chart.data[0].length > n",
        arg=[angles, first])

    second = open_page(browser, live)  # a late joiner sees the session under way
    try:
        expect(second.get_by_text("Status: running")).to_be_visible()
        expect(start_button(second)).to_be_disabled()
        second.wait_for_function(
            "(uuid) => (window.__viserTestpoints.uplots[uuid]?.chart.data[0].length ?? 0) > 40",
            arg=angles)
        screenshot(page, "dashboard-running.png")
        second.get_by_role("tab", name="Sliding variable").click()
        expect(second.get_by_text("Sliding variable s (rad/s)")).to_be_visible()
        expect(second.get_by_text("Adaptive switching gain θ̂ᵀφ (N·m)")).to_be_visible()
        sliding = live.plots.sliding._impl.uuid
        second.wait_for_function(
            "(uuid) => (window.__viserTestpoints.uplots[uuid]?.chart.data[0].length ?? 0) > 40",
            arg=sliding)
        screenshot(second, "dashboard-sliding.png")
        assert runner.status in (Status.RUNNING, Status.PAUSED)

        second.get_by_role("button", name="Emergency stop").click()
        for p in (page, second):
            expect(p.get_by_text("Status: stopped — emergency stop pressed on the dashboard",
                                 exact=False)).to_be_visible()
            expect(start_button(p)).to_be_enabled()
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        metrics = json.loads((runner.run_dir / "metrics.json").read_text())
        assert metrics["status"] == "stopped"
        assert metrics["stop_reason"] == "emergency stop pressed on the dashboard"
        assert (runner.run_dir / "samples.csv").stat().st_size > 0
        screenshot(page, "dashboard-stopped.png")
        page.get_by_text("Results", exact=True).click()
        expect(page.get_by_text(runner.run_dir.name, exact=False).first).to_be_visible()
        download = page.get_by_role("button", name="Download samples.csv")
        expect(download).to_be_enabled()
        page.get_by_role("button", name="Refresh list").scroll_into_view_if_needed()
        screenshot(page, "dashboard-results.png")
    finally:
        second.close()
