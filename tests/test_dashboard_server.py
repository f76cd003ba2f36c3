"""The dashboard in-process, with real viser clients: two browser tabs over raw
websockets (:class:`tests.dashboard_helpers.Tab`), each with its own GUI.

The first tab operates, the second views. Commands are given as a tab gives them
(``dashboard.start(tab.handle)``, or a click sent over the tab's websocket); what each
tab is shown is read from its view's handles (``tab.view``) or from the messages it
received (dialogs, downloads). There is no UI tick thread: the tests call
``dashboard.tick()``. Also: locking while a session runs, what the panels show, files,
uploads, save-as, results, reports, the watchdog, binding and shutdown.
"""

from __future__ import annotations

import html
import json
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import viser

from rehab_app.dashboard import Dashboard
from rehab_app.dashboard.access import is_loopback
from rehab_app.dashboard.control import TAKEOVER_TIMEOUT_S
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.plots import WINDOW_S
from rehab_app.dashboard.server import SHARE_REFUSED, TICK_HZ, check_bindable, url_of
from rehab_app.dashboard.view import ClientView
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError
from rehab_app.files import sanitize_name
from rehab_app.protocols import Session
from rehab_app.recording import read_run
from rehab_app.session_files import load_session, session_from_data, session_to_json_data
from tests import dashboard_helpers
from tests.dashboard_helpers import (
    QUICK,
    REPO,
    Tab,
    dashboard_with_tabs,
    listening_addresses,
    long_session,
    non_loopback_address,
    sessions_folder,
    wait_until,
)

two_tabs = dashboard_helpers.two_tabs  # the fixture (pytest finds it in this module)

EDITORS = ("elbow.period_s", "aitsmc.epsilon", "subject.height_m", "controller.name")
"""Inputs that the operator can edit when no session runs."""

RUN_TIMEOUT_S = 90.0
"""How long a live session may take to start or to end (its own process, a small machine)."""


# -- helpers ----------------------------------------------------------------------------------


def with_safety(session: Session, **changes: Any) -> Session:
    """``session`` with tighter safety settings (``safe_stop={...}`` for the safe stop),
    validated as a session file is."""
    data = session_to_json_data(session)
    safety = data.setdefault("safety", {})
    for key, value in changes.items():
        if isinstance(value, dict):
            safety.setdefault(key, {}).update(value)
        else:
            safety[key] = value
    return session_from_data(data)


def start_from(dashboard: Dashboard, tab: Tab, session: Session | None = None):
    """Load ``session`` (a long one by default) and press Start on ``tab`` (a click sent
    over its websocket); returns the runner once the first samples are in."""
    dashboard.state.load(session or long_session(), "test", by=tab.client_id)
    dashboard.tick()
    tab.click(tab.view.safety.start)
    runner = wait_until(lambda: dashboard.state.runner, RUN_TIMEOUT_S, what="the session")
    wait_until(lambda: runner.ring.count > 0, RUN_TIMEOUT_S, what="the first samples")
    dashboard.tick()
    return runner


def end(dashboard: Dashboard, by: Tab) -> None:
    """Stop the running session from ``by`` and wait for its end (no latch)."""
    runner = dashboard.state.runner
    dashboard.stop(by.handle)
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None, "the session did not end"
    dashboard.tick()


def tick_until(dashboard: Dashboard, predicate: Callable[[], Any], timeout_s: float = 60.0,
               what: str = "condition") -> Any:
    """Tick the dashboard (as its UI thread would) until ``predicate`` holds."""

    def ticked() -> Any:
        dashboard.tick()
        return predicate()

    return wait_until(ticked, timeout_s, what=what)


def enter_refused(dashboard: Dashboard, tab: Tab, key: str, typed: str):
    """``tab`` types ``typed`` into ``key``: the state refuses it and the tab's input
    shows the old value again. Returns the input and that value."""
    handle = tab.view.inputs[key]
    shown = handle.value
    revision = dashboard.state.form_revision
    tab.enter(handle, typed)
    wait_until(lambda: dashboard.state.form_revision > revision, what="the refusal")
    assert dashboard.state.value(key) == shown
    dashboard.tick()
    assert handle.value == shown
    return handle, shown


def field_error(handle: viser.GuiHtmlHandle) -> tuple[str, str]:
    """The words of the message under an input and its tooltip (the technical line)."""
    found = re.search(r'title="([^"]*)"[^>]*>(.*)</div>', handle.content, re.DOTALL)
    assert found is not None, handle.content
    return html.unescape(found.group(2)), html.unescape(found.group(1))


def is_empty_plot(data: tuple[np.ndarray, ...]) -> bool:
    """The placeholder of a plot with nothing to show: the window's span, no values."""
    return list(data[0]) == [0.0, WINDOW_S] and all(np.isnan(a).all() for a in data[1:])


@pytest.fixture
def running(two_tabs):
    """A long session started from the operator's tab."""
    dashboard, operator, viewer = two_tabs
    runner = start_from(dashboard, operator)
    yield dashboard, operator, viewer, runner


# -- one operator, viewers ----------------------------------------------------------------------


def test_the_first_tab_operates_and_the_second_views(two_tabs):
    dashboard, operator, viewer = two_tabs
    dashboard.tick()
    assert dashboard.state.operator == operator.client_id
    mine, theirs = operator.view, viewer.view
    assert not mine.safety.start.disabled
    assert not mine.safety.take_control.visible
    assert all(not mine.inputs[key].disabled for key in EDITORS)
    assert not mine.session_panel.choice.disabled and not mine.session_panel.upload.disabled
    assert not mine.session_panel.save.disabled
    assert "You operate" in mine.safety.role.content
    s = theirs.safety
    assert s.start.disabled and s.pause.disabled and s.stop.disabled
    assert all(handle.disabled for handle in theirs.inputs.values())
    sp = theirs.session_panel
    assert sp.choice.disabled and sp.upload.disabled and sp.save.disabled
    assert all(button.disabled for button in theirs.gains_panel.reset.values())
    assert s.take_control.visible and not s.take_control.disabled
    assert "Viewing: screen 1 operates" in s.role.content
    for view in (mine, theirs):  # every screen can stop the arm
        assert view.safety.emergency_stop.visible and not view.safety.emergency_stop.disabled
    # ... and that is what each browser was told
    operator.wait_for_prop(mine.safety.start, "disabled", False)
    viewer.wait_for_prop(s.take_control, "visible", True)
    assert viewer.prop(s.start, "disabled") is True
    assert operator.prop(mine.safety.take_control, "visible") is False


@pytest.mark.slow
@pytest.mark.parametrize(("command", "title"), [
    (lambda d, tab: d.start(tab.handle), "Start refused"),
    (lambda d, tab: d.load_choice(tab.handle, "gentle-elbow"), "Not loaded"),
    (lambda d, tab: d.upload(tab.handle, viser.UploadedFile(
        "mine.json", (d.state.sessions_dir / f"{QUICK}.json").read_bytes())), "Upload refused"),
    (lambda d, tab: d.save_as(tab.handle, "a-new-name"), "Not saved"),
    (lambda d, tab: d.reset_gains(tab.handle, "aitsmc"), "Gains not reset"),
], ids=["start", "load", "upload", "save-as", "reset-gains"])
def test_a_viewers_commands_are_refused_with_a_notification(two_tabs, command, title):
    """Only the viewer is told, with a reason that says who operates; nothing changes."""
    dashboard, operator, viewer = two_tabs
    state = dashboard.state
    values, files = state.values(), sorted(state.sessions_dir.iterdir())
    command(dashboard, viewer)
    assert viewer.titles == [title]
    assert "only the operator can" in viewer.notifications[0][1]
    assert "screen 1 operates" in viewer.notifications[0][1]
    assert operator.notifications == []
    assert state.values() == values and sorted(state.sessions_dir.iterdir()) == files
    assert state.runner is None and state.source != "gentle-elbow"


@pytest.mark.slow
def test_a_viewer_clicking_start_is_refused_over_its_websocket(two_tabs):
    """The button's callback, reached as a browser reaches it (a disabled button can
    still be sent a click by a client)."""
    dashboard, operator, viewer = two_tabs
    viewer.click(viewer.view.safety.start)
    wait_until(lambda: viewer.titles, what="the refusal")
    assert viewer.titles == ["Start refused"]
    assert dashboard.state.runner is None and operator.notifications == []


@pytest.mark.slow
def test_an_edit_from_a_viewer_is_refused_and_put_back(two_tabs):
    dashboard, _, viewer = two_tabs
    handle, shown = enter_refused(dashboard, viewer, "elbow.period_s", "12")
    viewer.wait_for_prop(handle, "value", shown)  # its browser shows it again


@pytest.mark.slow
def test_a_user_edit_reaches_the_state(two_tabs):
    dashboard, operator, _ = two_tabs
    operator.enter(operator.view.inputs["aitsmc.epsilon"], "0.25")
    wait_until(lambda: dashboard.state.value("aitsmc.epsilon") == "0.25", what="the edit")
    assert dashboard.state.valid_session().controller.gains.epsilon == 0.25


@pytest.mark.slow
def test_an_edit_by_the_operator_shows_on_the_viewers_screen(two_tabs):
    dashboard, operator, viewer = two_tabs
    key = "elbow.period_s"
    operator.enter(operator.view.inputs[key], "12")
    wait_until(lambda: dashboard.state.value(key) == "12", what="the edit")
    dashboard.tick()
    assert viewer.view.inputs[key].value == "12"


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection")
def test_a_tab_that_leaves_while_its_view_is_built_leaves_nothing_behind(tmp_path):
    """A reload or a lost network during the ~1 s a view takes to build (made certain
    here by holding the build until the tab is gone)."""
    release, connected = threading.Event(), threading.Event()

    class SlowToBuild(Dashboard):
        def make_view(self, client: Any, frame: Any) -> ClientView:
            release.wait(60)
            return super().make_view(client, frame)

        def tab_connected(self, client: Any) -> None:
            try:
                super().tab_connected(client)
            finally:
                connected.set()

    with dashboard_with_tabs(tmp_path, tabs=0, dashboard_type=SlowToBuild) as (dashboard,):
        tab = Tab(dashboard, wait_for_view=False)
        wait_until(lambda: tab.client_id in dashboard.state.control.clients, what="connect")
        tab.close()
        wait_until(lambda: tab.client_id not in dashboard.state.control.clients,
                   what="the dashboard to see the tab leave")
        release.set()
        assert connected.wait(60), "the view was never built"
        assert tab.client_id not in dashboard.views
        assert dashboard.state.operator is None and dashboard.state.control.clients == []


# -- taking control -----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_viewer_asks_for_control_and_the_operator_hands_over(two_tabs):
    """Take control → a dialog on the viewer → the operator is asked (a dialog) →
    Hand over: the tabs swap roles and the question goes away."""
    dashboard, operator, viewer = two_tabs
    viewer.click(viewer.view.safety.take_control)
    ask = viewer.wait_for_modal("Take control?")
    assert "Screen 1 operates" in ask.text
    assert dashboard.state.operator == operator.client_id, "nothing happens before asking"
    viewer.click(ask.buttons["Ask for control"])
    wait_until(lambda: dashboard.state.takeover, what="the request")
    dashboard.tick()
    question = operator.wait_for_modal("Screen 2 asks to take control")
    assert set(question.buttons) == {"Hand over", "Keep control"}
    assert viewer.view.safety.take_control.disabled, "asked already"
    assert "asks to take control" in operator.view.safety.role.content
    dashboard.tick()
    assert operator.open_dialogs == 1, "asked once"
    operator.click(question.buttons["Hand over"])
    wait_until(lambda: dashboard.state.operator == viewer.client_id, what="the hand-over")
    dashboard.tick()
    wait_until(lambda: not operator.modals(), what="the question to close")
    assert len(operator.modals(include_closed=True)) == 1
    assert operator.open_dialogs == viewer.open_dialogs == 0
    assert not viewer.view.safety.start.disabled and not viewer.view.safety.take_control.visible
    assert operator.view.safety.start.disabled and operator.view.safety.take_control.visible
    assert all(handle.disabled for handle in operator.view.inputs.values())


@pytest.mark.slow
def test_hand_over_goes_to_the_screen_the_operator_was_asked_about(tmp_path):
    with dashboard_with_tabs(tmp_path, tabs=3) as (dashboard, operator, second, third):
        dashboard.state.take_control(second.client_id)
        dashboard.tick()
        question = operator.wait_for_modal("Screen 2 asks to take control")
        assert question.title.startswith("Screen 2")
        dashboard.state.take_control(third.client_id)
        dashboard.tick()
        operator.sync()
        (asked,) = operator.modals()  # the first question, or a new one
        operator.click(asked.buttons["Hand over"])
        wait_until(lambda: dashboard.state.operator != operator.client_id,
                   what="the hand-over")
        new = dashboard.state.operator
        assert asked.title == f"Screen {new + 1} asks to take control", (
            f"the operator agreed to {asked.title!r}; control went to screen {new + 1}")


@pytest.mark.slow
def test_the_operator_may_keep_control(two_tabs):
    dashboard, operator, viewer = two_tabs
    assert not dashboard.state.take_control(viewer.client_id)  # asked, not granted
    dashboard.tick()
    question = operator.wait_for_modal("Screen 2 asks to take control")
    operator.click(question.buttons["Keep control"])
    wait_until(lambda: dashboard.state.takeover is None, what="the answer")
    dashboard.tick()
    wait_until(lambda: not operator.modals(), what="the question to close")
    assert dashboard.state.operator == operator.client_id
    assert not viewer.view.safety.take_control.disabled, "it may ask again"


@pytest.mark.slow
def test_an_unanswered_request_hands_over_after_the_timeout(two_tabs):
    """An operator screen left unattended does not keep control (fake clock)."""
    dashboard, operator, viewer = two_tabs
    now = [1000.0]
    dashboard.state.clock = lambda: now[0]
    dashboard.state.take_control(viewer.client_id)
    dashboard.tick()
    operator.wait_for_modal("Screen 2 asks to take control")
    now[0] += TAKEOVER_TIMEOUT_S - 0.5
    dashboard.tick()
    assert dashboard.state.operator == operator.client_id
    now[0] += 1.0
    dashboard.tick()
    assert dashboard.state.operator == viewer.client_id
    wait_until(lambda: not operator.modals(), what="the question to close")
    assert not viewer.view.safety.start.disabled


@pytest.mark.slow
def test_closing_the_operators_tab_leaves_nobody_operating_then_take_control_is_immediate(
        two_tabs):
    dashboard, operator, viewer = two_tabs
    operator.close()
    assert dashboard.state.operator is None
    assert list(dashboard.views) == [viewer.client_id]
    dashboard.tick()
    assert "Nobody operates" in viewer.view.safety.role.content
    assert viewer.view.safety.start.disabled
    viewer.click(viewer.view.safety.take_control)
    wait_until(lambda: dashboard.state.operator == viewer.client_id, what="control")
    assert viewer.open_dialogs == 0, "nobody to ask"
    dashboard.tick()
    view = viewer.view
    viewer.wait_for_prop(view.safety.take_control, "visible", False)
    assert viewer.modals(include_closed=True) == []
    assert not view.safety.start.disabled and not view.safety.take_control.visible
    assert all(not view.inputs[key].disabled for key in EDITORS)


# -- the emergency stop -------------------------------------------------------------------------


@pytest.mark.slow
def test_a_viewers_emergency_stop_stops_the_run_and_latches_every_view(running):
    dashboard, operator, viewer, runner = running
    viewer.click(viewer.view.safety.emergency_stop)
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
    dashboard.tick()
    for view in (operator.view, viewer.view):
        s = view.safety
        assert "Emergency stop" in s.status.content and "pressed on screen 2" in s.status.content
        assert runner.run_dir.name in s.status.content
        assert s.acknowledge.visible
        assert not any(b.visible for b in (s.start, s.pause, s.stop))
        assert "RMSE" in view.metrics.content
    assert operator.view.safety.acknowledge.disabled is False
    assert viewer.view.safety.acknowledge.disabled is True
    metrics = read_run(runner.run_dir).metrics
    assert metrics.status == "stopped"
    assert metrics.stop_reason == "emergency stop pressed on the dashboard (screen 2)"
    assert viewer.notifications == [], "the emergency stop is never refused"


@pytest.mark.slow
def test_acknowledge_is_the_operators_once_the_arm_is_at_rest(two_tabs):
    """Refused while the arm is still being stopped (a session that holds 3 s after its
    stop), refused from the viewer, accepted from the operator; then Start is back."""
    dashboard, operator, viewer = two_tabs
    runner = start_from(dashboard, operator, with_safety(long_session(),
                                                         safe_stop={"hold_s": 3.0}))
    dashboard.emergency_stop(viewer.handle)
    assert not dashboard.acknowledge(operator.handle)
    assert operator.titles == ["Not acknowledged"]
    assert "still being stopped" in operator.notifications[0][1]
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
    assert not dashboard.acknowledge(viewer.handle)
    assert viewer.titles == ["Not acknowledged"]
    assert "only the operator" in viewer.notifications[0][1]
    assert dashboard.state.latch is not None
    assert dashboard.acknowledge(operator.handle)
    dashboard.tick()
    assert dashboard.state.latch is None
    for view in (operator.view, viewer.view):
        assert not view.safety.acknowledge.visible and view.safety.start.visible
        assert "Acknowledge to continue" not in view.safety.status.content
    assert not operator.view.safety.start.disabled


@pytest.mark.slow
def test_an_emergency_stop_with_nothing_running_latches_and_blocks_start(two_tabs):
    dashboard, operator, viewer = two_tabs
    dashboard.emergency_stop(viewer.handle)
    for view in (operator.view, viewer.view):  # shown at once, without waiting for a tick
        assert "Emergency stop" in view.safety.status.content
        assert view.safety.acknowledge.visible and not view.safety.start.visible
    assert not dashboard.start(operator.handle)
    assert operator.titles == ["Start refused"]
    assert "Acknowledge emergency stop" in operator.notifications[0][1]
    assert dashboard.state.runner is None
    assert dashboard.acknowledge(operator.handle)
    dashboard.tick()
    assert operator.view.safety.start.visible and not operator.view.safety.start.disabled


# -- locking while a session runs ---------------------------------------------------------------


@pytest.mark.slow
def test_a_second_start_is_refused_while_one_runs(running):
    dashboard, operator, _, runner = running
    assert not dashboard.start(operator.handle)
    assert operator.titles == ["Start refused"]
    assert "already running" in operator.notifications[0][1]
    assert dashboard.state.runner is runner
    assert [p.name for p in dashboard.state.runs_dir.iterdir()] == [runner.run_dir.name]


@pytest.mark.slow
def test_a_viewer_can_neither_pause_nor_stop_the_run(running):
    dashboard, _, viewer, runner = running
    dashboard.pause_or_resume(viewer.handle)
    dashboard.stop(viewer.handle)
    assert viewer.titles == ["Refused", "Stop refused"]
    assert not dashboard.state.pause_requested
    time.sleep(0.5)
    assert runner.status == Status.RUNNING


@pytest.mark.slow
def test_controls_follow_the_session_in_every_view(running):
    dashboard, operator, viewer, runner = running
    mine, theirs = operator.view.safety, viewer.view.safety
    assert mine.start.disabled and not mine.stop.disabled and not mine.pause.disabled
    assert theirs.start.disabled and theirs.stop.disabled and theirs.pause.disabled
    for s in (mine, theirs):
        assert "Running" in s.status.content and not s.emergency_stop.disabled
    dashboard.pause_or_resume(operator.handle)
    dashboard.tick()
    assert mine.pause.label == theirs.pause.label == "Resume"
    wait_until(lambda: runner.status == Status.PAUSED, what="the pause")
    dashboard.tick()
    assert "Paused" in theirs.status.content
    dashboard.pause_or_resume(operator.handle)
    dashboard.tick()
    assert mine.pause.label == theirs.pause.label == "Pause"
    end(dashboard, operator)
    assert not mine.start.disabled and mine.stop.disabled and mine.pause.disabled
    assert theirs.start.disabled
    assert operator.notifications == []


@pytest.mark.slow
def test_every_input_but_the_running_gains_is_locked_while_a_session_runs(running):
    dashboard, operator, viewer, _ = running
    live = dashboard.state.live_gain_keys
    assert live and all(key.startswith(dashboard.state.runner.session.controller.name + ".")
                        for key in live)
    for view in (operator.view, viewer.view):
        locked = {key for key, handle in view.inputs.items() if handle.disabled}
        assert locked == set(view.inputs) - (live if view is operator.view else set())
        assert view.session_panel.choice.disabled and view.session_panel.upload.disabled
        assert all(b.disabled for b in view.gains_panel.reset.values())
    assert not operator.view.gains_panel.apply_live.disabled
    assert viewer.view.gains_panel.apply_live.disabled
    end(dashboard, operator)
    assert operator.view.gains_panel.apply_live.disabled, "nothing runs: nothing to apply"
    for key in EDITORS:
        assert not operator.view.inputs[key].disabled, key
        assert viewer.view.inputs[key].disabled, key
    assert not operator.view.session_panel.choice.disabled


@pytest.mark.slow
def test_an_edit_sent_while_locked_is_refused_and_put_back(running):
    dashboard, operator, _, _ = running
    enter_refused(dashboard, operator, "elbow.period_s", "99")


# -- invalid input, shown at its field ----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("key", "typed", "words", "technical"), [
    ("elbow.to_deg", "170", ("Elbow 'To' is 170°", "145°"),
     "protocol.elbow.range_deg[1] = 170.0: must be within the elbow joint limits"),
    ("elbow.period_s", "abc", ("Elbow 'Period' is 'abc'", "not a number"),
     "protocol.elbow.period_s = 'abc': is not a number"),
])
def test_an_invalid_value_is_shown_at_its_field(two_tabs, key, typed, words, technical):
    """Plain words under the input, the technical line as its tooltip, in every view;
    Start is disabled until the value is fixed."""
    dashboard, operator, viewer = two_tabs
    good = dashboard.state.value(key)
    dashboard.state.set_value(key, typed, by=operator.client_id)
    dashboard.tick()
    for view in (operator.view, viewer.view):
        error = view.errors[key]
        assert error.visible
        shown, tooltip = field_error(error)
        assert shown.startswith("⚠ ") and all(w in shown for w in words), shown
        assert tooltip.startswith(technical), tooltip
        assert 'role="alert"' in error.content
        assert [k for k, e in view.errors.items() if e.visible] == [key]
        assert view.protocol_panel.problems.content == ""
        assert "Not ready" in view.safety.status.content
    assert operator.view.safety.start.disabled
    assert not dashboard.start(operator.handle) and dashboard.state.runner is None
    dashboard.state.set_value(key, good, by=operator.client_id)
    dashboard.tick()
    assert not operator.view.errors[key].visible and not viewer.view.errors[key].visible
    assert not operator.view.safety.start.disabled
    assert "Ready" in operator.view.safety.status.content


@pytest.mark.slow
@pytest.mark.parametrize(("key", "typed", "where", "text"), [
    ("aitsmc.p", "8", "aitsmc.p", "odd whole number"),
    ("aitsmc.epsilon", "-1", "aitsmc.epsilon", "more than 0 rad/s"),
    ("subject.height_m", "2.5", "subject.height_m", "between 1.4 m and 2.1 m"),
    ("aitsmc.q", "11", "gains", "p must be greater than q"),  # about two inputs
])
def test_invalid_values_are_shown_where_they_belong(two_tabs, key, typed, where, text):
    """At the input when one input is wrong, in its folder when it is about several."""
    dashboard, operator, _ = two_tabs
    dashboard.state.set_value(key, typed, by=operator.client_id)
    dashboard.tick()
    view = operator.view
    if where == "gains":
        assert text in view.gains_panel.problems.content
        assert not any(e.visible for e in view.errors.values())
    else:
        assert view.errors[where].visible
        assert text in field_error(view.errors[where])[0]
        assert view.gains_panel.problems.content == ""
    assert view.safety.start.disabled


def test_user_text_in_messages_cannot_inject_markup(two_tabs):
    dashboard, operator, _ = two_tabs
    dashboard.state.set_value("aitsmc.gamma_theta", "<img src=x onerror=alert(1)>",
                              by=operator.client_id)
    dashboard.tick()
    content = operator.view.errors["aitsmc.gamma_theta"].content
    assert "<img" not in content and "&lt;img" in content


@pytest.mark.slow
def test_a_decimal_comma_is_a_decimal_point(two_tabs):
    dashboard, operator, _ = two_tabs
    operator.enter(operator.view.inputs["elbow.period_s"], "7,5")
    wait_until(lambda: dashboard.state.value("elbow.period_s") == "7,5", what="the edit")
    session = dashboard.state.validate().session
    assert session is not None and session.protocol.elbow.period_s == 7.5
    dashboard.tick()
    assert not operator.view.errors["elbow.period_s"].visible
    assert not operator.view.safety.start.disabled


@pytest.mark.slow
def test_only_the_selected_controllers_gains_are_shown(two_tabs):
    dashboard, operator, viewer = two_tabs
    dashboard.state.set_value("controller.name", "smc", by=operator.client_id)
    dashboard.tick()
    for view in (operator.view, viewer.view):
        visible = [name for name, f in view.gains_panel.folders.items() if f.visible]
        assert visible == ["smc"]


@pytest.mark.slow
def test_severity_shows_for_the_pathological_conditions_only(two_tabs):
    dashboard, operator, _ = two_tabs
    dashboard.tick()
    assert not operator.view.inputs["condition.severity"].visible
    dashboard.state.set_value("condition.kind", "rigid", by=operator.client_id)
    dashboard.tick()
    assert operator.view.inputs["condition.severity"].visible


# -- sessions -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_loading_a_session_file_fills_every_input_in_every_view(two_tabs):
    dashboard, operator, viewer = two_tabs
    assert dashboard.load_choice(operator.handle, "gentle-elbow")
    dashboard.tick()
    for view in (operator.view, viewer.view):
        assert view.inputs["elbow.period_s"].value == "12"
        assert view.inputs["elbow.repetitions"].value == "5"
        assert view.inputs["shoulder.moves"].value is False
        assert view.inputs["shoulder.period_s"].disabled, "a joint that does not move"
        assert view.session_panel.choice.value == "gentle-elbow"
        assert view.session_panel.save_name.value == "gentle-elbow"
        assert "gentle-elbow" in view.session_panel.loaded.content
    assert operator.titles == []


@pytest.mark.slow
def test_an_unknown_dropdown_entry_changes_nothing(two_tabs):
    dashboard, operator, _ = two_tabs
    before = dashboard.state.values()
    assert not dashboard.load_choice(operator.handle, "../../etc/passwd")
    assert operator.titles == ["Not loaded"] and dashboard.state.values() == before


@pytest.mark.slow
def test_loading_another_session_clears_the_last_runs_plots_and_metrics(running):
    dashboard, operator, viewer, runner = running
    wait_until(lambda: runner.snapshot().t_s > 0.5, RUN_TIMEOUT_S, what="some run")
    end(dashboard, operator)
    for view in (operator.view, viewer.view):
        assert not is_empty_plot(view.plots.angles.data)
        assert "RMSE" in view.metrics.content
    assert dashboard.load_choice(operator.handle, "gentle-elbow")
    dashboard.tick()
    for view in (operator.view, viewer.view):
        for name in view.plots.names:
            assert is_empty_plot(view.plots.handle(name).data), name
        assert view.metrics.content == "No session yet."
        assert view.safety.progress.value == 0.0 and view.safety.progress_text.content == ""
        assert "Ready" in view.safety.status.content and "Stopped" not in \
            view.safety.status.content


@pytest.mark.slow
def test_an_invalid_upload_lists_every_problem_in_a_dialog_and_changes_nothing(two_tabs):
    dashboard, operator, viewer = two_tabs
    before = dashboard.state.values()
    content = json.dumps({"format_version": 1, "name": "x", "colour": "red"}).encode()
    assert not dashboard.upload(operator.handle, viser.UploadedFile("bad.json", content))
    modal = operator.wait_for_modal("bad.json was not loaded")
    assert "2 problems — nothing was changed" in modal.text
    listed = [line for line in modal.markdown[-1].splitlines() if line.startswith("- ")]
    assert len(listed) == 2
    assert "Protocol is missing" in listed[0] or "Protocol is missing" in listed[1]
    assert any("colour" in line for line in listed)
    assert "Close" in modal.buttons
    operator.click(modal.buttons["Close"])
    wait_until(lambda: not operator.modals(), what="the dialog to close")
    assert not dashboard.upload(operator.handle, viser.UploadedFile("big.json", b"0" * 50_000_000))
    big = operator.wait_for_modal("big.json was not loaded")
    assert "1 problem — nothing was changed" in big.text and "bytes" in big.text
    assert dashboard.state.values() == before and dashboard.state.source != "upload bad.json"
    assert viewer.open_dialogs == 0 and operator.notifications == []


@pytest.mark.slow
def test_a_valid_upload_is_loaded(two_tabs):
    dashboard, operator, viewer = two_tabs
    content = (dashboard.state.sessions_dir / f"{QUICK}.json").read_bytes()
    assert dashboard.upload(operator.handle, viser.UploadedFile("mine.json", content))
    assert operator.titles == ["Session loaded"]
    dashboard.tick()
    for view in (operator.view, viewer.view):
        assert view.inputs["elbow.period_s"].value == "4"
        assert "upload mine.json" in view.session_panel.loaded.content


@pytest.mark.slow
def test_download_sends_the_validated_session(two_tabs):
    dashboard, operator, _ = two_tabs
    dashboard.state.set_value("elbow.repetitions", "2", by=operator.client_id)
    dashboard.download(operator.handle)
    ((name, content),) = operator.downloads
    assert name == "paper-reproduction.json"
    assert session_from_data(json.loads(content)).protocol.elbow.repetitions == 2
    sent = wait_until(lambda: operator.received("FileTransferStartDownload"),
                      what="the file over the websocket")
    assert sent[0]["filename"] == name and sent[0]["size_bytes"] == len(content)
    dashboard.state.set_value("elbow.repetitions", "0", by=operator.client_id)
    dashboard.download(operator.handle)
    modal = operator.wait_for_modal("Cannot download: the session has problems")
    assert "Repetitions" in modal.text
    assert len(operator.downloads) == 1


@pytest.mark.slow
def test_save_as_never_overwrites_without_confirmation(two_tabs):
    dashboard, operator, _ = two_tabs
    path = dashboard.state.sessions_dir / "gentle-elbow.json"
    before = path.read_bytes()
    assert dashboard.save_as(operator.handle, "gentle-elbow") is None
    assert path.read_bytes() == before
    modal = operator.wait_for_modal("Overwrite gentle-elbow.json?")
    assert "already exists" in modal.text and set(modal.buttons) == {"Overwrite", "Cancel"}
    operator.click(modal.buttons["Overwrite"])
    wait_until(lambda: path.read_bytes() != before, what="the file to be overwritten")
    wait_until(lambda: operator.titles == ["Saved"], what="the confirmation")
    saved = load_session(path)
    assert saved.name == "gentle-elbow"
    assert saved.protocol == dashboard.state.valid_session().protocol


@pytest.mark.slow
def test_save_as_cancelled_writes_nothing(two_tabs):
    dashboard, operator, _ = two_tabs
    path = dashboard.state.sessions_dir / "gentle-elbow.json"
    before = path.read_bytes()
    dashboard.save_as(operator.handle, "gentle-elbow")
    modal = operator.wait_for_modal("Overwrite gentle-elbow.json?")
    operator.click(modal.buttons["Cancel"])
    wait_until(lambda: not operator.modals(), what="the dialog to close")
    assert path.read_bytes() == before and operator.titles == []


@pytest.mark.slow
def test_save_as_makes_names_safe_and_says_so(two_tabs):
    dashboard, operator, viewer = two_tabs
    path = dashboard.save_as(operator.handle, "../../outside")
    assert path is not None and path.parent == dashboard.state.sessions_dir.resolve()
    assert path.name == "outside.json"
    assert "made safe" in operator.notifications[0][1]
    dashboard.tick()
    assert load_session(path).title == "../../outside"  # the file name alone is made safe
    for view in (operator.view, viewer.view):  # the name typed is shown, as its title
        assert "../../outside" in view.session_panel.choice.options
        assert view.session_panel.save_name.value == "../../outside"
        assert "Loaded: **../../outside**" in view.session_panel.loaded.content
    files = sorted(dashboard.state.sessions_dir.iterdir())
    assert dashboard.save_as(operator.handle, "_hidden") is None
    modal = operator.wait_for_modal("Not saved: the session has problems")
    assert "_hidden" in html.unescape(modal.text)
    assert sorted(dashboard.state.sessions_dir.iterdir()) == files


@pytest.mark.slow
def test_after_save_as_the_dropdown_shows_the_saved_session(two_tabs):
    dashboard, operator, viewer = two_tabs
    assert dashboard.save_as(operator.handle, "brand-new") is not None
    dashboard.tick()
    assert operator.view.session_panel.choice.value == "brand-new"
    assert viewer.view.session_panel.choice.value == "brand-new"


@pytest.mark.slow
def test_a_viewer_saving_under_an_existing_name_is_refused_at_once(two_tabs):
    dashboard, _, viewer = two_tabs
    assert dashboard.save_as(viewer.handle, "gentle-elbow") is None
    assert viewer.titles == ["Not saved"]


@pytest.mark.slow
def test_invalid_files_in_the_sessions_folder_are_named(tmp_path):
    folder = sessions_folder(tmp_path)
    (folder / "broken.json").write_text('{"format_version": 99}')
    dashboard = Dashboard(port=0, sessions_dir=folder, runs_dir=tmp_path / "runs", tick_hz=0,
                          patient=DEMO)
    try:
        tab = Tab(dashboard)
        dashboard.tick()
        assert "broken.json" in tab.view.session_panel.loaded.content
        assert "broken" not in tab.view.session_panel.choice.options
        assert "gentle-elbow" in tab.view.session_panel.choice.options
        tab.close()
    finally:
        dashboard.close()


# -- the run ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_plots_arm_and_progress_follow_the_run(running):
    dashboard, _, viewer, runner = running
    wait_until(lambda: runner.snapshot().t_s > 1.0, RUN_TIMEOUT_S, what="a second of run")
    dashboard.tick()
    view = viewer.view
    t = view.plots.angles.data[0]
    assert len(t) > 50 and t[-1] > 0.9
    assert 0.0 < view.safety.progress.value < 100.0
    assert "Elbow 1/20" in view.safety.progress_text.content
    assert "s left" in view.safety.progress_text.content
    assert "RMSE (°)" in view.metrics.content
    q = dashboard.arm_view.q_rad
    wait_until(lambda: runner.snapshot().t_s > 2.5, RUN_TIMEOUT_S, what="more run")
    dashboard.tick()
    assert not np.array_equal(dashboard.arm_view.q_rad, q), "the arm moves"


@pytest.mark.slow
def test_the_engineer_view_is_for_one_screen_only(running):
    """The loop's timing and the engineer's plots appear on the tab that asked."""
    dashboard, operator, viewer, _ = running
    viewer.enter(viewer.view.engineer_view, True)
    wait_until(lambda: viewer.view.engineer is not None, what="the engineer panel")
    dashboard.tick()
    assert "steps/s" in viewer.view.engineer.loop.content
    assert viewer.view.gains_panel.folder.visible
    assert operator.view.engineer is None and not operator.view.gains_panel.folder.visible


@pytest.mark.slow
def test_a_fault_is_shown_with_its_reason(two_tabs):
    dashboard, operator, viewer = two_tabs
    strict = with_safety(long_session(), tracking_error_deg=0.01,
                         tracking_error_window_s=0.01)
    dashboard.state.load(strict, "test", by=operator.client_id)
    assert dashboard.start(operator.handle)
    runner = dashboard.state.runner
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
    dashboard.tick()
    assert runner.result.status == Status.FAULT
    for view in (operator.view, viewer.view):
        status = view.safety.status.content
        assert "did not follow the planned movement" in status, status
        assert "tracking error" in status  # the technical reason, behind "Details"
        assert "tracking error" in view.results.summary.content
    assert not operator.view.safety.start.disabled, "no latch after a fault"


@pytest.mark.slow
def test_finished_runs_are_listed_and_their_files_downloadable_from_any_tab(running):
    dashboard, operator, viewer, runner = running
    end(dashboard, operator)
    session = runner.session
    name = operator.view.results.runs.options[0]  # patient (a demo), date, session
    assert name.startswith("demo · ") and name.endswith(f" · {session.display_name}")
    for view in (operator.view, viewer.view):
        assert view.results.runs.options[0] == name
        assert view.results.runs.value == name
        assert "Stopped from the dashboard" in view.results.summary.content
        assert not any(b.disabled for b in view.results.downloads.values())
    for filename in ("metrics.json", "samples.csv", "session.json"):
        assert dashboard.download_run(viewer.handle, name, filename)
    safe = sanitize_name(name)
    assert [n for n, _ in viewer.downloads] == [f"{safe}-metrics.json", f"{safe}-samples.csv",
                                                f"{safe}-session.json"]
    assert json.loads(viewer.downloads[0][1])["status"] == "stopped"
    assert not dashboard.download_run(viewer.handle, "../sessions", "metrics.json")
    assert not dashboard.download_run(viewer.handle, name, "../../etc/passwd")
    assert viewer.titles == ["Cannot download", "Cannot download"]


@pytest.mark.slow
def test_the_report_of_a_finished_run_is_one_self_contained_page(running):
    dashboard, operator, viewer, runner = running
    assert not dashboard.download_report(viewer.handle, runner.run_dir.name)
    assert viewer.titles == ["No report"] and "still running" in viewer.notifications[0][1]
    end(dashboard, operator)
    assert not viewer.view.results.report.disabled
    assert dashboard.download_report(viewer.handle, runner.run_dir.name)
    ((name, content),) = viewer.downloads
    page = content.decode("utf-8")
    assert name == f"{runner.run_dir.name}-report.html"
    assert "stopped from the dashboard" in page
    assert page.count("<img src='data:image/png;base64,") >= 4
    assert (runner.run_dir / "report.html").exists()  # also kept next to the run
    assert not dashboard.download_report(viewer.handle, "../sessions")


@pytest.mark.slow
def test_the_watchdog_stops_a_session_left_without_an_operator(two_tabs):
    """The operator's tab closes during a run: every view warns, and after the session's
    ``operator_timeout_s`` (1 s, tighter than the device's 5 s) the run is stopped, its
    record saying why."""
    dashboard, operator, viewer = two_tabs
    runner = start_from(dashboard, operator, with_safety(long_session(), operator_timeout_s=1.0))
    assert dashboard.state.operator_timeout_s() == 1.0
    operator.close()
    dashboard.tick()
    assert "No operator screen" in viewer.view.safety.status.content
    assert "Nobody operates" in viewer.view.safety.role.content
    tick_until(dashboard, lambda: runner.status.finished, RUN_TIMEOUT_S, what="the watchdog")
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
    reason = "no operator screen connected for 1 s"
    assert runner.result.status == Status.STOPPED and runner.result.reason == reason
    metrics = read_run(runner.run_dir).metrics
    assert metrics.status == "stopped" and metrics.stop_reason == reason
    events = json.dumps(metrics.events)
    assert "screen 1 (the operator) disconnected" in events
    dashboard.tick()
    status = viewer.view.safety.status.content
    assert "The operator screen was lost" in status and reason in status
    assert "No operator screen" not in status, "the warning ends with the run"


@pytest.mark.slow
def test_the_watchdog_stops_a_session_whose_operator_screen_is_connected_but_silent(tmp_path):
    """The operator's screen keeps its socket open but sends nothing more (a frozen tab, a
    suspended laptop, a cable pulled before TCP notices; the ``websockets`` library would
    still answer pings): heartbeats kept the session running past the watchdog's time
    (the device's 5 s), and once they stop the session is stopped within that time + 2 s,
    its record saying why. The viewer's heartbeats keep nothing alive."""
    with dashboard_with_tabs(tmp_path, tick_hz=TICK_HZ) as (dashboard, operator, viewer):
        runner = start_from(dashboard, operator)
        timeout = dashboard.state.operator_timeout_s()
        assert timeout == 5.0
        time.sleep(timeout + 1.5)
        assert runner.status == Status.RUNNING, "heartbeats keep it alive"
        assert "not responding" not in viewer.view.safety.status.content
        operator.go_silent()
        silent_at = time.monotonic()
        wait_until(lambda: "Operator screen not responding" in viewer.view.safety.status.content,
                   timeout, what="the viewer to be warned")
        wait_until(lambda: runner.status != Status.RUNNING, timeout + 10.0, what="the watchdog")
        stopped_after = time.monotonic() - silent_at
        assert operator.client_id in dashboard.server.get_clients(), "it is still connected"
        assert timeout - 1.0 < stopped_after <= timeout + 2.0
        assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
        reason = "operator screen not responding for 5 s"
        assert runner.result.status == Status.STOPPED and runner.result.reason == reason
        metrics = read_run(runner.run_dir).metrics
        assert metrics.status == "stopped" and metrics.stop_reason == reason
        assert ["stop", "watchdog"] in [[e["kind"], e["source"]] for e in metrics.events]
        wait_until(lambda: "stopped responding" in viewer.view.safety.status.content,
                   RUN_TIMEOUT_S, what="the ending on the viewer")


@pytest.mark.slow
def test_taking_control_in_time_keeps_the_session_running(two_tabs):
    dashboard, operator, viewer = two_tabs
    runner = start_from(dashboard, operator, with_safety(long_session(), operator_timeout_s=1.0))
    operator.close()
    viewer.click(viewer.view.safety.take_control)
    wait_until(lambda: dashboard.state.operator == viewer.client_id, what="control")
    deadline = time.monotonic() + 2.5
    while time.monotonic() < deadline:
        dashboard.tick()
        time.sleep(0.1)
    assert runner.status == Status.RUNNING
    assert "No operator screen" not in viewer.view.safety.status.content
    end(dashboard, viewer)


@pytest.mark.slow
def test_closing_stops_the_session_and_finishes_its_record(tmp_path):
    with dashboard_with_tabs(tmp_path, tabs=1, tick_hz=25.0) as (dashboard, operator):
        dashboard.state.load(long_session(), "test", by=operator.client_id)
        assert dashboard.start(operator.handle)
        runner = dashboard.state.runner
        wait_until(lambda: runner.ring.count > 10, RUN_TIMEOUT_S, what="the run to start")
        dashboard.close()
        assert runner.status == Status.STOPPED
        metrics = read_run(runner.run_dir).metrics
        assert metrics.status == "stopped"
        assert metrics.stop_reason == "the dashboard was shut down"


# -- network ------------------------------------------------------------------------------------


@pytest.fixture
def bare(tmp_path):
    """A dashboard without tabs."""
    dashboard = Dashboard(port=0, sessions_dir=sessions_folder(tmp_path),
                          runs_dir=tmp_path / "runs", tick_hz=0, patient=DEMO)
    yield dashboard
    dashboard.close()


def test_the_server_binds_loopback_only_by_default(bare):
    assert bare.url == f"http://127.0.0.1:{bare.port}"
    assert bare.link == f"{bare.url}/?token={bare.access.token}"
    assert listening_addresses(bare.port) == {"127.0.0.1"}
    address = non_loopback_address()
    if address is not None:
        with socket.socket() as s, pytest.raises(OSError):
            s.settimeout(2.0)
            s.connect((address, bare.port))


@pytest.mark.slow
def test_no_client_can_open_a_public_share_tunnel(bare, caplog):
    tab = Tab(bare, wait_for_view=False)
    try:
        tab.send({"type": "ShareUrlRequest"})  # what viser's share button sends
        wait_until(lambda: SHARE_REFUSED in caplog.text, what="the request to be refused")
    finally:
        tab.close()
    assert bare.server.request_share_url() is None


@pytest.mark.slow
def test_an_address_that_cannot_be_bound_is_refused_at_once():
    with pytest.raises(InvalidInputError, match="--host"):
        check_bindable("203.0.113.7")
    with pytest.raises(InvalidInputError):
        check_bindable("no-such-host.invalid")
    check_bindable("127.0.0.1")
    for port in (-1, 65536, 2.5, True):
        with pytest.raises(InvalidInputError, match="--port"):
            check_bindable("127.0.0.1", port)


@pytest.mark.slow
@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("localhost", True), ("::1", True), ("127.0.0.2", True),
    ("0.0.0.0", False), ("::", False), ("192.168.1.10", False), ("example.org", False),
])
def test_which_hosts_count_as_loopback(host, loopback):
    assert is_loopback(host) is loopback


@pytest.mark.slow
def test_urls_are_openable():
    assert url_of("127.0.0.1", 8080) == "http://127.0.0.1:8080"
    assert url_of("0.0.0.0", 8081) == "http://127.0.0.1:8081"
    assert url_of("::1", 8082) == "http://[::1]:8082"


@pytest.mark.slow
def test_the_engine_imports_and_runs_without_viser():
    code = (
        "import sys; sys.modules['viser'] = None\n"
        "import rehab_app.cli, rehab_app.engine.runner, rehab_app.recording\n"
        "from rehab_app.protocols import paper_reproduction\n"
        "from rehab_app.engine.runner import run_session\n"
        "s = paper_reproduction().with_changes(duration_s=0.2)\n"
        "print(run_session(s, runs_dir=None).ran_as_planned)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True"
