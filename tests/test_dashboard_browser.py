"""The dashboard in a real browser: Debian's Chromium driven by Playwright.

One in-process server (port 0, temporary sessions and runs folders) and one browser
serve the tests of this module, in any order: before each test the server is brought
back to its first state (no tab, no session running, no tuning, no emergency stop
latched, the demo chosen, the default session loaded) and the test opens its own tabs.
The tests: the page and the arm, the layout at three window sizes (in portrait also
while the tab is built slowly, and on a screen of pixel ratio 2), choosing a protocol, a
gain in the engineer view, invalid and decimal-comma values, an upload with several
problems, then two screens: the viewer cannot start, Escape on the viewer latches the
emergency stop for both, the operator acknowledges, the viewer takes control, and the
watchdog stops a session whose operator screen was closed, and one whose screen, still
connected, went silent (its Chromium suspended, or its page's script hung) after its
heartbeat had kept the session running. Screenshots of each state go
to ``test-artifacts/``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from typing import Any

import pytest

from rehab_app import device
from rehab_app.dashboard import Dashboard, panels
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.layout import WINDOW_WIDTH_LABEL
from rehab_app.dashboard.library import BUILTIN_SESSION
from rehab_app.engine.runner import Status
from rehab_app.protocols import JointMotion, Protocol
from rehab_app.safety import SafetyConfig
from tests import browser as browser_helpers
from tests.browser import (
    ESTOP,
    LAG_FAULT_S,
    button,
    click_until,
    expect,
    field,
    launch,
    playwright_api,
    screenshot,
    type_into,
)
from tests.dashboard_helpers import (
    QUICK,
    quick_session,
    sessions_folder,
    wait_until,
)
from tests.rigs import device_profile

pytestmark = pytest.mark.browser

VIEWPORT = {"width": 1280, "height": 720}
FOREARM = "/arm/visual/upper_arm/forearm"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    root = tmp_path_factory.mktemp("dashboard")
    rig = device_profile(root, lag_fault_s=LAG_FAULT_S)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(device.ENV, str(rig))
        dashboard = Dashboard(port=0, sessions_dir=sessions_folder(root), runs_dir=root / "runs",
                              patient=DEMO)
        yield dashboard
        dashboard.close()


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        browser = launch(p)
        yield browser
        browser.close()


def open_page(browser, dashboard: Dashboard, viewport=None, scale: float = 1.0):
    return browser_helpers.open_page(browser, dashboard.link, viewport or VIEWPORT, scale)


@pytest.fixture(autouse=True)
def first_state(live):
    """The dashboard as it started, before each test (whatever the last one left): the
    last test's tabs gone, no session running, no tuning, no emergency stop latched, the
    demo chosen and the default session loaded."""
    state = live.state
    wait_until(lambda: not live.views, what="the last test's tabs to leave")
    if state.locked:
        state.stop()
        assert state.runner.wait(timeout=60) is not None, "the last session did not stop"
    if state.tuning is not None:
        assert state.tuning.wait(timeout=300), "the last tuning did not end"
        state.discard_tuning()
    if state.latch is not None:
        state.acknowledge()
    state.select_patient(DEMO)
    state.load_choice(BUILTIN_SESSION)


@pytest.fixture
def page(browser, live, first_state):
    """A tab of its own for the test: the operator's, the only one open."""
    page = open_page(browser, live)
    wait_until(lambda: list(live.views) == [live.state.operator], what="the tab to operate")
    yield page
    page.close()


@pytest.fixture
def quick(page, live):
    """The quick session loaded (a file of the sessions folder, 4.5 s)."""
    live.state.load_choice(QUICK)
    expect(page.get_by_text(f"Loaded: {QUICK}", exact=False)).to_be_visible()


def inside(box, viewport) -> bool:
    return (box is not None and box["x"] >= 0 and box["y"] >= 0
            and box["x"] + box["width"] <= viewport["width"] + 1
            and box["y"] + box["height"] <= viewport["height"] + 1)


def tracking_plot(page):
    return page.locator(".u-title", has_text="Joint angle and target").locator("..")


def canvas_width(page) -> float:
    return page.evaluate("() => Math.max(...Array.from(document.querySelectorAll('canvas'))"
                         ".map(c => c.getBoundingClientRect().width))")


# -- the page ---------------------------------------------------------------------------------


def test_the_page_shows_the_default_session_and_the_arm(page, live):
    assert page.title() == "rehab_app"
    expect(page.get_by_text("Ready", exact=True)).to_be_visible()
    expect(button(page, "Start")).to_be_enabled()
    expect(page.get_by_text("You operate this session", exact=False)).to_be_visible()
    expect(page.get_by_text("Duration 31 s", exact=False)).to_be_visible()
    nodes = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
    for name in ("/arm", "/arm/visual/upper_arm", FOREARM, "/ghost/visual/upper_arm/forearm"):
        assert name in nodes, name
    page.wait_for_function("() => window.__viserTestpoints.rendererInfo.render.calls > 0")
    screenshot(page, "dashboard-idle.png")


def test_the_developer_menus_that_could_hide_the_arm_are_not_offered(page):
    cog = page.locator("button:has(svg.tabler-icon-adjustments)")
    assert cog.count() == 0 or not cog.first.is_visible()
    assert not page.get_by_label("Collapse panel area").first.is_visible()


@pytest.mark.parametrize("size", [(1280, 720), (1024, 768)])
def test_the_emergency_stop_status_and_tracking_plot_are_in_view_without_scrolling(
    browser, live, size
):
    viewport = {"width": size[0], "height": size[1]}
    page = open_page(browser, live, viewport)
    try:
        estop = page.get_by_role("button", name=ESTOP)
        wait_until(lambda: inside(tracking_plot(page).bounding_box(), viewport),
                   what="the tracking plot in view")
        for target in (estop, button(page, "Start"), page.get_by_text("Ready", exact=True),
                       page.locator(".mantine-Progress-root").first):
            assert inside(target.bounding_box(), viewport), target
        assert estop.bounding_box()["height"] >= 56, "larger than the other buttons"
        assert canvas_width(page) >= 360, "the 3D view keeps a usable width"
        screenshot(page, f"dashboard-{size[0]}x{size[1]}.png")
        page.get_by_text("Results", exact=True).scroll_into_view_if_needed()
        page.get_by_text("Results", exact=True).click()
        page.get_by_role("button", name="Refresh list").scroll_into_view_if_needed()
        assert inside(estop.bounding_box(), viewport), "scrolling the controls keeps it"
        page.get_by_text("Results", exact=True).click()
    finally:
        page.close()


@pytest.mark.parametrize("building, scale", [("quick", 1.0), ("slow", 1.0), ("quick", 2.0)],
                         ids=["quick", "slow", "pixel-ratio-2"])
def test_a_portrait_tablet_stacks_the_plots_and_keeps_the_3d_view(browser, live, building,
                                                                   scale, monkeypatch):
    if building == "slow":  # as under load: the plots are docked and the browser reports
        add_patient_panel = panels.add_patient_panel  # the narrower 3D view while the
                                                      # rest of the tab is still being built
        def slowly(gui, *args):
            client = next(c for c in live.server.get_clients().values() if c.gui is gui)
            wait_until(lambda: client.camera.image_width < 400,
                       what="the browser to report the 3D view beside the docked plots")
            return add_patient_panel(gui, *args)

        monkeypatch.setattr(panels, "add_patient_panel", slowly)
    viewport = {"width": 768, "height": 1024}
    page = open_page(browser, live, viewport, scale)
    try:
        wait_until(lambda: canvas_width(page) >= 400  # the 3D view is that wide before
                   and tracking_plot(page).bounding_box() is not None,  # the plots show
                   what="the plots to stack")
        assert inside(page.get_by_role("button", name=ESTOP).bounding_box(), viewport)
        assert inside(tracking_plot(page).bounding_box(), viewport)
        for _ in range(10):  # and they stay there (the canvas's own pixels are no guide)
            page.wait_for_timeout(200)
            assert canvas_width(page) >= 400
        page.get_by_text("View", exact=True).click()
        expect(page.get_by_text("Engineer view")).to_be_visible()
        expect(page.get_by_text(WINDOW_WIDTH_LABEL)).to_be_hidden()  # the page's own
        screenshot(page, f"dashboard-768x1024-{building}-x{scale:g}.png")
    finally:
        page.close()


# -- the form ---------------------------------------------------------------------------------


def test_a_protocol_is_chosen_from_the_sessions_folder(page, live):
    page.get_by_label("Session file", exact=True).click()
    page.get_by_role("option", name=QUICK, exact=True).click()
    wait_until(lambda: live.state.source == QUICK, what="the session to load")
    expect(page.get_by_text(f"Loaded: {QUICK}", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Elbow").click()
    expect(field(page, "Period (s)")).to_have_value("4")
    expect(page.get_by_text("Duration 4.5 s", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Shoulder").click()
    expect(page.get_by_role("checkbox", name="Moves")).not_to_be_checked()
    expect(field(page, "Period (s)")).to_be_disabled()


def test_gains_live_in_the_engineer_view_and_reach_the_session(page, live):
    expect(page.get_by_text("Gains", exact=True)).to_be_hidden()
    page.get_by_text("View", exact=True).click()
    page.get_by_role("checkbox", name="Engineer view").check()
    page.get_by_text("Gains", exact=True).click()
    type_into(page, "ε boundary layer (rad/s)", "0,2")
    wait_until(lambda: live.state.validate().session is not None
               and live.state.validate().session.controller.gains.epsilon == 0.2,
               what="ε = 0.2 in the session")
    expect(page.get_by_text("Sliding variable s (rad/s)")).to_be_visible()
    expect(button(page, "Apply gains now")).to_be_disabled()  # no session is running
    screenshot(page, "dashboard-engineer.png")
    button(page, "Reset to defaults").click()
    expect(field(page, "ε boundary layer (rad/s)")).to_have_value("0.01")
    page.get_by_text("Gains", exact=True).click()
    page.get_by_role("checkbox", name="Engineer view").uncheck()
    expect(page.get_by_text("Sliding variable s (rad/s)")).to_be_hidden()
    page.get_by_text("View", exact=True).click()


def test_an_invalid_value_is_marked_on_its_field_in_plain_words_and_blocks_start(page, live):
    page.get_by_role("tab", name="Elbow").click()
    type_into(page, "To (deg)", "170")
    message = page.get_by_text("Elbow 'To' is 170°; this elbow moves between −5° and 145°")
    expect(message).to_be_visible()
    assert "protocol.elbow.range_deg[1]" in message.get_attribute("title")
    expect(field(page, "To (deg)")).to_have_attribute("aria-invalid", "true")
    expect(field(page, "Period (s)")).not_to_have_attribute("aria-invalid", "true")
    expect(button(page, "Start")).to_be_disabled()
    expect(page.get_by_text("unsaved changes", exact=False)).to_be_visible()
    type_into(page, "Repetitions", "abc")
    expect(page.get_by_text("Elbow 'Repetitions' is 'abc': not a number")).to_be_visible()
    expect(field(page, "Repetitions")).to_have_value("abc")  # what is typed stays
    screenshot(page, "dashboard-invalid.png")
    type_into(page, "To (deg)", "60")
    type_into(page, "Repetitions", "1")
    expect(message).to_be_hidden()
    expect(field(page, "To (deg)")).not_to_have_attribute("aria-invalid", "true")
    expect(button(page, "Start")).to_be_enabled()


def test_a_decimal_comma_is_a_decimal_point(page, live):
    page.get_by_role("tab", name="Elbow").click()
    type_into(page, "Period (s)", "7,5")
    wait_until(lambda: live.state.validate().session is not None
               and live.state.validate().session.protocol.elbow.period_s == 7.5,
               what="a 7.5 s period")
    expect(field(page, "Period (s)")).to_have_value("7,5")
    type_into(page, "Period (s)", "4")


def test_an_upload_with_several_problems_lists_every_one_and_changes_nothing(page, live,
                                                                              tmp_path):
    data = json.loads((live.state.sessions_dir / f"{QUICK}.json").read_text())
    data["seed"] = True
    data["duration_s"] = -1
    data["subject"]["mass_kg"] = 500
    bad = tmp_path / "three-problems.json"
    bad.write_text(json.dumps(data))
    before = live.state.values()
    page.locator("input[type=file]").first.set_input_files(str(bad))
    dialog = page.get_by_role("dialog")
    expect(dialog).to_contain_text("3 problems — nothing was changed")
    for text in ("seed", "duration_s", "Mass"):
        expect(dialog).to_contain_text(text)
    expect(page.get_by_text("uploaded successfully", exact=False)).to_be_hidden()
    screenshot(page, "dashboard-upload-refused.png")
    dialog.get_by_role("button", name="Close").click()
    assert live.state.values() == before


def test_a_dialog_never_covers_the_emergency_stop(page, live, quick):
    button(page, "Save as…").click()  # the loaded session's file exists: overwrite?
    dialog = page.get_by_role("dialog")
    expect(dialog).to_contain_text("already exists")
    page.get_by_role("button", name=ESTOP).click(timeout=5_000)
    wait_until(lambda: live.state.latch is not None, what="the emergency stop")
    screenshot(page, "dashboard-estop-over-dialog.png")
    dialog.get_by_role("button", name="Cancel").click()
    button(page, "Acknowledge emergency stop").click()
    wait_until(lambda: live.state.latch is None, what="the acknowledgement")
    expect(button(page, "Start")).to_be_enabled()


# -- two screens ------------------------------------------------------------------------------


def test_a_viewer_watches_cannot_start_and_its_escape_key_latches_the_emergency_stop(
    browser, page, live, quick
):
    page.get_by_role("tab", name="Elbow").click()
    # 120 s: still running when the viewer presses Escape, however busy the machine (the
    # screenshots, the engineer view and the gain change take 40 s and more under load).
    type_into(page, "Repetitions", "30")
    wait_until(lambda: live.state.value("elbow.repetitions") == "30", what="30 repetitions")
    viewer = open_page(browser, live)
    try:
        operator, watcher = f"screen {live.state.operator + 1}", f"screen {max(live.views) + 1}"
        expect(viewer.get_by_text(f"Viewing: {operator} operates.")).to_be_visible()
        expect(button(viewer, "Start")).to_be_disabled()
        expect(button(viewer, "Take control")).to_be_visible()
        viewer.get_by_role("tab", name="Elbow").click()
        expect(field(viewer, "Period (s)")).to_be_disabled()
        button(page, "Start").click()
        wait_until(lambda: live.state.runner is not None
                   and live.state.runner.status == Status.RUNNING, what="the session to run")
        runner = live.state.runner
        for p in (page, viewer):
            expect(p.get_by_text("Running", exact=True)).to_be_visible()
        viewer.wait_for_function(
            "() => Object.values(window.__viserTestpoints.uplots || {})"
            ".some(p => p.chart.data[0].length > 40)")
        screenshot(page, "dashboard-running.png")
        screenshot(viewer, "dashboard-viewer.png")
        # The engineer changes a gain of the running controller.
        page.get_by_text("View", exact=True).click()
        page.get_by_role("checkbox", name="Engineer view").check()
        page.get_by_text("Gains", exact=True).click()
        expect(field(page, "Period (s)")).to_be_disabled()
        type_into(page, "ε boundary layer (rad/s)", "0.02")
        wait_until(lambda: live.state.value(f"{runner.session.controller.name}.epsilon")
                   == "0.02", what="ε typed while running")
        button(page, "Apply gains now").click()
        expect(page.get_by_text("Gains applied", exact=True)).to_be_visible()
        page.get_by_text("Gains", exact=True).click()
        page.get_by_role("checkbox", name="Engineer view").uncheck()
        page.get_by_text("View", exact=True).click()
        viewer.get_by_role("textbox").first.focus()  # Escape works from inside an input
        viewer.keyboard.press("Escape")
        for p in (page, viewer):
            expect(p.get_by_text("Emergency stop", exact=False).nth(1)).to_be_visible()
            expect(p.get_by_text("Acknowledge to continue", exact=False)).to_be_visible()
            expect(button(p, "Start")).to_be_hidden()
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        metrics = json.loads((runner.run_dir / "metrics.json").read_text())
        assert metrics["stop_reason"] == f"emergency stop pressed on the dashboard ({watcher})"
        kinds = {(e["kind"], e["source"]) for e in metrics["events"]}
        assert ("start", operator) in kinds and ("emergency stop", watcher) in kinds
        assert ("gains", operator) in kinds
        screenshot(page, "dashboard-latched.png")
        expect(button(viewer, "Acknowledge emergency stop")).to_be_disabled()
        button(page, "Acknowledge emergency stop").click()
        for p in (page, viewer):
            expect(button(p, "Start")).to_be_visible()
        expect(button(page, "Start")).to_be_enabled()
        assert live.state.latch is None
    finally:
        viewer.close()


def test_a_viewer_takes_control_once_the_operator_hands_over(browser, page, live):
    viewer = open_page(browser, live)
    try:
        viewer_id = max(live.views)
        button(viewer, "Take control").click()
        viewer.get_by_role("dialog").get_by_role("button", name="Ask for control").click()
        question = page.get_by_role("dialog")
        expect(question).to_contain_text("asks to take control")
        screenshot(page, "dashboard-takeover-question.png")
        question.get_by_role("button", name="Hand over").click()
        wait_until(lambda: live.state.operator == viewer_id, what="the hand-over")
        expect(viewer.get_by_text("You operate this session", exact=False)).to_be_visible()
        expect(button(viewer, "Start")).to_be_enabled()
        expect(button(page, "Start")).to_be_disabled()
        expect(page.get_by_text("Viewing:", exact=False)).to_be_visible()
        # And back: the first screen asks, the viewer hands over.
        button(page, "Take control").click()
        page.get_by_role("dialog").get_by_role("button", name="Ask for control").click()
        viewer.get_by_role("dialog").get_by_role("button", name="Hand over").click()
        wait_until(lambda: live.state.operator != viewer_id, what="control back")
    finally:
        viewer.close()


def test_the_watchdog_stops_a_session_whose_operator_screen_is_gone(browser, page, live):
    """The operator's tab is closed mid-session: after the session's operator timeout
    (2 s here, within the device's 5 s) the session stops safely, saying why."""
    session = quick_session().with_changes(
        protocol=Protocol(elbow=JointMotion(range_deg=(20.0, 60.0), period_s=4.0,
                                            repetitions=10, ramp_s=1.0)),
        safety=SafetyConfig(operator_timeout_s=2.0))
    operator = open_page(browser, live)
    try:
        operator_id = max(live.views)
        live.state.take_control(operator_id)  # the first screen is asked, and hands over
        live.state.answer_takeover(live.state.operator, hand_over=True, asked=operator_id)
        wait_until(lambda: live.state.operator == operator_id, what="the hand-over")
        live.state.load(session, "watchdog test")
        button(operator, "Start").click()
        wait_until(lambda: live.state.runner is not None
                   and live.state.runner.status == Status.RUNNING, what="the session to run")
        runner = live.state.runner
    finally:
        operator.close()
    expect(page.get_by_text("No operator screen", exact=False)).to_be_visible()
    screenshot(page, "dashboard-watchdog.png")
    result = runner.wait(timeout=60)
    assert result is not None and result.status == Status.STOPPED
    assert result.reason == "no operator screen connected for 2 s"
    expect(page.get_by_text("operator screen", exact=False).first).to_be_visible()
    live.state.take_control(min(live.views))


def operate_a_long_session(live, operator) -> tuple[int, Any]:
    """The screen ``operator`` (a page just opened) takes control and starts a session of
    40 s; returns its client id and the runner once it runs."""
    operator_id = max(live.views)
    live.state.take_control(operator_id)  # the first screen is asked, and hands over
    live.state.answer_takeover(live.state.operator, hand_over=True, asked=operator_id)
    wait_until(lambda: live.state.operator == operator_id, what="the hand-over")
    live.state.load(quick_session().with_changes(
        protocol=Protocol(elbow=JointMotion(range_deg=(20.0, 60.0), period_s=4.0,
                                            repetitions=10, ramp_s=1.0))), "heartbeat test")
    button(operator, "Start").click()
    wait_until(lambda: live.state.runner is not None
               and live.state.runner.status == Status.RUNNING, what="the session to run")
    return operator_id, live.state.runner


def stopped_for_silence(live, page, operator_id: int, runner, since: float) -> float:
    """Wait for the watchdog to stop ``runner`` because its operator screen (still
    connected) went silent at ``since``; returns how long after that it was stopped."""
    timeout = live.state.operator_timeout_s()
    wait_until(lambda: runner.status != Status.RUNNING, timeout + 10.0, what="the watchdog")
    stopped_after = time.monotonic() - since
    print(f"stopped {stopped_after:.2f} s after the operator screen went silent")
    assert operator_id in live.server.get_clients(), "its socket is still open"
    assert stopped_after <= timeout + 2.0
    result = runner.wait(timeout=60)
    assert result is not None and result.status == Status.STOPPED
    assert result.reason == f"operator screen not responding for {timeout:g} s"
    expect(page.get_by_text("The operator screen stopped responding",
                            exact=False).first).to_be_visible()
    return stopped_after


def test_a_live_screen_keeps_its_session_and_a_suspended_browser_is_stopped(browser, page,
                                                                            live):
    """The operator's screen, in a Chromium of its own, keeps a session running past the
    watchdog's time (the device's 5 s) by its heartbeat alone; then every process of that
    Chromium is suspended (SIGSTOP: a frozen machine, its sockets still open) and the
    session is stopped within the watchdog's time + 2 s, saying why."""
    own, pid = browser_helpers.launch_own(browser)
    stopped: set[int] = set()
    try:
        operator = browser_helpers.open_page(own, live.link, VIEWPORT)
        operator_id, runner = operate_a_long_session(live, operator)
        timeout = live.state.operator_timeout_s()
        assert timeout == 5.0
        time.sleep(timeout + 2.0)
        assert runner.status == Status.RUNNING, "the screen's heartbeat keeps it running"
        expect(page.get_by_text("not responding", exact=False)).to_have_count(0)
        stopped = browser_helpers.signal_tree(pid, signal.SIGSTOP)
        stopped_for_silence(live, page, operator_id, runner, time.monotonic())
        screenshot(page, "dashboard-watchdog-not-responding.png")
    finally:
        for pid_stopped in stopped:  # resumed, then closed
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid_stopped, signal.SIGCONT)
        own.close()


def test_a_hung_operator_page_is_stopped_though_viser_still_answers_for_it(browser, page,
                                                                           live):
    """The operator page's script hangs (a loop that does not return: the tab is frozen,
    its buttons dead), while viser's websocket worker, a thread of its own, still reads
    and answers: the heartbeat goes through the page's thread, so it stops, and the
    session is stopped within the watchdog's time + 2 s."""
    operator = open_page(browser, live)
    try:
        operator_id, runner = operate_a_long_session(live, operator)
        hang_s = live.state.operator_timeout_s() + 10.0
        operator.evaluate("(ms) => { setTimeout(() => { const end = Date.now() + ms; "
                          "while (Date.now() < end) {} }, 0); }", hang_s * 1000)
        stopped_for_silence(live, page, operator_id, runner, time.monotonic())
    finally:
        operator.close()


def test_tune_for_this_patient_in_the_engineer_view(page, live):
    """The button runs the search with a progress bar, shows the proposed gains next to
    the current ones and the trade-off plot; Apply puts them in the form."""
    page.get_by_text("View", exact=True).click()
    page.get_by_role("checkbox", name="Engineer view").check()
    page.get_by_text("Gains", exact=True).click()
    click_until(button(page, "Tune for this patient"), lambda: live.state.tuning is not None,
                what="the tuning to start")
    apply = button(page, "Apply the proposed gains")
    expect(apply).to_be_visible(timeout=120_000)
    expect(page.get_by_text("proposed", exact=True)).to_be_visible()
    page.get_by_text("Error against peak torque").scroll_into_view_if_needed()
    screenshot(page, "dashboard-tuning.png")
    proposed = live.state.tuning.proposed_gains
    apply.click()
    wait_until(lambda: live.state.validate().session is not None
               and live.state.validate().session.controller.gains.model_dump(mode="json")
               == proposed, what="the tuned gains in the session")
    expect(apply).to_be_hidden()
    button(page, "Reset to defaults").click()
    page.get_by_text("Gains", exact=True).click()
    page.get_by_role("checkbox", name="Engineer view").uncheck()
    page.get_by_text("View", exact=True).click()
