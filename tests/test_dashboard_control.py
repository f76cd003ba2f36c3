"""Who drives the arm: one operator tab, viewers, take-overs, the emergency stop's latch,
the watchdog, and the record of who gave which command.

The clock is injected (:class:`FakeClock`): time-outs are crossed by moving it, never by
waiting. The few tests with a live session (a process each) use a long session and stop
it; they wait for its end with generous deadlines only.
"""

from __future__ import annotations

import pytest

from rehab_app.dashboard.control import TAKEOVER_TIMEOUT_S, Control, Takeover, client_name
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.state import ESTOP_REASON, STOP_REASON, DashboardState
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError, SessionStateError
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.recording import read_run
from tests.dashboard_helpers import QUICK, SESSIONS, long_session, sessions_folder, wait_until


class FakeClock:
    """Monotonic seconds that move only when a test says so."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def make_state(tmp_path, clock, session: Session | None = None) -> DashboardState:
    return DashboardState(sessions_folder(tmp_path), tmp_path / "runs", session=session,
                          clock=clock, patient=DEMO)


@pytest.fixture
def state(tmp_path, clock):
    """Screen 1 (client 0) operates, screens 2 and 3 (clients 1, 2) watch."""
    state = make_state(tmp_path, clock)
    for client in (0, 1, 2):
        state.connect(client)
    yield state
    state.close("test teardown", wait_s=30)


def events(runner) -> list[tuple[str, str, str]]:
    """``(kind, source, detail)`` of the events in the run's record."""
    metrics = read_run(runner.run_dir).metrics
    return [(e["kind"], e["source"], e["detail"]) for e in metrics.events]


def tight(seconds: float) -> Session:
    """The long session with a tighter watchdog than the device's."""
    session = long_session()
    safety = session.safety.model_dump(mode="json")
    safety["operator_timeout_s"] = seconds
    return session.with_changes(safety=safety)


# -- operator and viewers -------------------------------------------------------------------------


def test_client_names_are_what_screens_are_called():
    assert client_name(0) == "screen 1"
    assert client_name(4) == "screen 5"
    assert client_name(None) == "this computer"


def test_the_first_tab_to_connect_operates_the_others_view(state):
    assert state.operator == 0
    assert state.control.clients == [0, 1, 2]
    assert state.control.is_operator(0)
    assert not state.control.is_operator(1) and not state.control.is_operator(2)
    assert state.control.is_operator(None), "a caller that is not a browser"


def test_a_tab_connecting_twice_is_one_client():
    control = Control()
    assert control.connect(3, now=0.0)
    assert not control.connect(3, now=1.0)
    assert control.clients == [3] and control.operator == 3


VIEWER_COMMANDS = {
    "start": lambda s: s.start(by=1),
    "pause": lambda s: s.pause(by=1),
    "resume": lambda s: s.resume(by=1),
    "stop": lambda s: s.stop(by=1),
    "load": lambda s: s.load(paper_reproduction(), "x", by=1),
    "load_choice": lambda s: s.load_choice(QUICK, by=1),
    "load_upload": lambda s: s.load_upload(
        "x.json", (SESSIONS / "spastic-elbow.json").read_bytes(), by=1),
    "save_as": lambda s: s.save_as("by-a-viewer", by=1),
    "reset_gains": lambda s: s.reset_gains("aitsmc", by=1),
}


@pytest.mark.parametrize("command", sorted(VIEWER_COMMANDS))
def test_a_viewers_commands_are_refused(state, command):
    before = state.values()
    revision = state.edit_revision
    with pytest.raises(SessionStateError) as info:
        VIEWER_COMMANDS[command](state)
    message = str(info.value)
    assert message.startswith("only the operator can ")
    assert "screen 1 operates" in message and "Take control" in message
    assert state.values() == before and state.edit_revision == revision
    assert state.runner is None and state.source != "x"
    assert not (state.sessions_dir / "by-a-viewer.json").exists()


def test_a_viewers_edit_is_put_back(state):
    state.set_value("elbow.period_s", "12")  # the operator's
    revision = state.form_revision
    assert state.set_value("elbow.period_s", "20", by=1) is False
    assert state.value("elbow.period_s") == "12"
    assert state.form_revision > revision, "the viewer's input must show the form again"
    assert state.set_value("elbow.period_s", "14", by=0) is True
    assert state.value("elbow.period_s") == "14"


def test_a_viewers_acknowledge_is_refused(state):
    state.emergency_stop(by=0)
    with pytest.raises(SessionStateError, match=r"^only the operator can acknowledge"):
        state.acknowledge(by=1)
    assert state.latch is not None


def test_a_viewers_emergency_stop_is_accepted_and_latches(state, clock):
    assert state.latch is None
    assert state.emergency_stop(by=2) is False, "nothing runs: nothing to stop"
    assert state.latch is not None
    assert (state.latch.by, state.latch.t) == (2, clock.t)
    clock.advance(3.0)
    state.emergency_stop(by=0)
    assert state.latch.by == 2, "the first press counts"
    with pytest.raises(SessionStateError, match="emergency stop was pressed"):
        state.start(by=0)
    assert state.runner is None


# -- taking control -------------------------------------------------------------------------------


def test_taking_control_with_no_operator_is_immediate(state):
    state.disconnect(0)
    assert state.operator is None
    assert state.take_control(2) is True
    assert state.operator == 2 and state.takeover is None
    assert state.control.without_operator_s(state.clock()) is None


def test_the_operator_taking_control_changes_nothing(state):
    assert state.take_control(0) is True
    assert state.operator == 0 and state.takeover is None


def test_taking_control_from_the_operator_asks_it(state, clock):
    assert state.take_control(1) is False
    assert state.takeover == Takeover(1, clock.t)
    assert state.operator == 0
    with pytest.raises(SessionStateError, match="only the operator"):
        state.reset_gains("aitsmc", by=1)


def test_the_operator_hands_over(state):
    state.take_control(1)
    state.answer_takeover(0, hand_over=True)
    assert state.operator == 1 and state.takeover is None
    with pytest.raises(SessionStateError, match="screen 2 operates"):
        state.reset_gains("aitsmc", by=0)
    state.reset_gains("aitsmc", by=1)


def test_the_operator_keeps_control(state, clock):
    state.take_control(1)
    state.answer_takeover(0, hand_over=False)
    assert state.operator == 0 and state.takeover is None
    clock.advance(TAKEOVER_TIMEOUT_S * 3)
    state.supervise()
    assert state.operator == 0, "a refused request does not expire into a hand-over"


@pytest.mark.parametrize("who", [1, 2])
def test_only_the_operator_answers_a_request(state, who):
    state.take_control(1)
    state.answer_takeover(who, hand_over=True)
    assert state.operator == 0
    assert state.takeover is not None and state.takeover.by == 1


def test_an_unanswered_request_is_granted_after_the_timeout(state, clock):
    state.take_control(1)
    clock.advance(TAKEOVER_TIMEOUT_S - 0.01)
    assert state.supervise() is None
    assert state.operator == 0 and state.takeover is not None
    clock.advance(0.01)
    assert state.supervise() is None, "no session was stopped"
    assert state.operator == 1 and state.takeover is None


def test_a_request_of_a_tab_that_left_is_dropped(state, clock):
    state.take_control(1)
    state.disconnect(1)
    assert state.takeover is None
    clock.advance(TAKEOVER_TIMEOUT_S * 2)
    state.supervise()
    assert state.operator == 0


def test_a_tab_that_is_not_connected_cannot_take_control(state):
    with pytest.raises(SessionStateError, match="screen 8 is not connected"):
        state.take_control(7)
    assert state.operator == 0 and state.takeover is None


def test_the_operator_leaving_leaves_nobody_operating_then_a_new_tab_operates(state, clock):
    state.disconnect(0)
    assert state.operator is None
    assert state.control.clients == [1, 2]
    with pytest.raises(SessionStateError, match=r"only the operator .*nobody operates"):
        state.start(by=1)
    state.connect(3)
    assert state.operator == 3, "a tab connecting while nobody operates operates"
    state.connect(4)
    assert state.operator == 3


def test_the_operator_leaving_with_a_request_pending_hands_over_to_the_screen_that_asked(
    state,
):
    state.take_control(1)
    state.disconnect(0)
    assert state.operator == 1 and state.takeover is None


def test_a_screen_that_asked_and_left_gets_nothing(state):
    state.take_control(1)
    state.disconnect(1)
    state.disconnect(0)
    assert state.operator is None


# -- the emergency stop's latch -------------------------------------------------------------------


def test_an_emergency_stop_with_nothing_running_latches(state, clock):
    assert state.emergency_stop() is False
    latch = state.latch
    assert latch is not None and latch.by is None and latch.t == clock.t
    with pytest.raises(SessionStateError, match="Acknowledge emergency stop"):
        state.start(by=0)
    with pytest.raises(SessionStateError, match="Acknowledge emergency stop"):
        state.start()
    assert state.runner is None


def test_acknowledging_clears_the_latch_and_start_is_allowed_again(state):
    state.emergency_stop(by=1)
    with pytest.raises(SessionStateError):
        state.acknowledge(by=2)
    state.acknowledge(by=0)
    assert state.latch is None
    state.acknowledge(by=0)  # nothing latched: nothing to do
    # Past the latch, start goes on to check the form (an invalid one: nothing spawned).
    state.set_value("elbow.period_s", "0,5")
    with pytest.raises(InvalidInputError, match=r"protocol\.elbow\.period_s"):
        state.start(by=0)
    assert state.runner is None


# -- the watchdog without a session ---------------------------------------------------------------


def test_the_watchdog_stops_nothing_when_nothing_runs(state, clock):
    state.disconnect(0)
    clock.advance(3600.0)
    assert state.supervise() is None
    assert state.without_operator_s() is None, "counted only while a session runs"
    assert state.control.without_operator_s(clock.t) == pytest.approx(3600.0)


def test_the_watchdog_counts_from_when_the_operator_left_until_a_tab_operates():
    control = Control()
    control.connect(0, now=10.0)
    control.connect(1, now=10.0)
    assert control.without_operator_s(20.0) is None
    control.disconnect(1, now=20.0)
    assert control.without_operator_s(20.0) is None, "a viewer leaving changes nothing"
    control.disconnect(0, now=30.0)
    assert control.without_operator_s(34.0) == pytest.approx(4.0)
    assert not control.watchdog_expired(34.9, timeout_s=5.0)
    assert control.watchdog_expired(35.0, timeout_s=5.0)
    control.connect(2, now=36.0)
    assert control.without_operator_s(100.0) is None
    control.alive(2, now=99.0)  # its heartbeat (see the next test)
    assert not control.watchdog_expired(100.0, timeout_s=5.0)


def test_a_connected_operator_screen_that_sends_no_heartbeat_is_not_alive():
    """A screen proves it is alive by its heartbeat; before the first, it has the
    timeout's grace from connecting. A viewer's heartbeats keep nothing alive."""
    control = Control()
    control.connect(0, now=10.0)
    control.connect(1, now=10.0)
    assert control.operator_silent_s(14.0) == pytest.approx(4.0)
    assert control.watchdog(14.9, timeout_s=5.0) is None, "the grace of a page loading"
    assert control.watchdog(15.0, timeout_s=5.0) == "operator screen not responding for 5 s"
    control.alive(0, 15.0)
    assert control.watchdog(19.9, timeout_s=5.0) is None
    for t in range(16, 40):
        control.alive(1, float(t))
    assert control.watchdog(20.0, timeout_s=5.0) == "operator screen not responding for 5 s"
    assert control.watchdog_expired(20.0, timeout_s=5.0)
    control.alive(0, 21.0)
    control.alive(0, 20.5)  # a late one does not move it back
    assert control.operator_silent_s(25.0) == pytest.approx(4.0)
    control.alive(7, 30.0)
    assert 7 not in control.seen, "a tab that is not connected has no heartbeat"
    control.disconnect(0, now=22.0)
    assert 0 not in control.seen and control.operator_silent_s(22.0) is None
    assert control.watchdog(27.0, timeout_s=5.0) == "no operator screen connected for 5 s"


def test_a_silent_tab_given_control_is_not_alive_either():
    control = Control()
    control.connect(0, now=10.0)
    control.connect(1, now=10.0)
    control.alive(1, 12.0)
    control.disconnect(0, now=13.0)
    assert control.take_control(1, now=14.0)
    assert control.watchdog(16.9, timeout_s=5.0) is None
    assert control.watchdog(17.0, timeout_s=5.0) == "operator screen not responding for 5 s"


def test_the_watchdogs_timeout_is_the_devices_or_the_sessions_tighter_one(tmp_path, clock):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert make_state(tmp_path / "a", clock).operator_timeout_s() == 5.0
    assert make_state(tmp_path / "b", clock, tight(2.0)).operator_timeout_s() == 2.0


def test_a_session_cannot_loosen_the_watchdog():
    with pytest.raises(InvalidInputError, match=r"safety\.operator_timeout_s.*at most"):
        tight(10.0)


# -- live sessions --------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_latch_holds_until_the_operator_acknowledges_with_the_arm_at_rest(state):
    state.load(long_session(), "test", by=0)
    runner = state.start(by=0)
    try:
        assert state.emergency_stop(by=1) is True, "a viewer may stop the arm"
        assert state.latch is not None and state.latch.by == 1
        with pytest.raises(SessionStateError, match="still being stopped"):
            state.acknowledge(by=0)
        with pytest.raises(SessionStateError, match="only the operator"):
            state.acknowledge(by=1)
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        assert result.reason == f"{ESTOP_REASON} (screen 2)"
        assert ("emergency stop", "screen 2", f"{ESTOP_REASON} (screen 2)") in events(runner)
        with pytest.raises(SessionStateError, match="emergency stop was pressed"):
            state.start(by=0)
        with pytest.raises(SessionStateError, match="only the operator"):
            state.acknowledge(by=1)
        assert state.latch is not None
        state.acknowledge(by=0)
        assert state.latch is None
        again = state.start(by=0)
        assert again is not runner and state.runner is again
        assert again.status == Status.RUNNING
    finally:
        state.emergency_stop(reason="test teardown")
        assert state.runner.wait(timeout=30) is not None


@pytest.mark.slow
@pytest.mark.parametrize(("session", "timeout_s"), [
    (None, 5.0),  # the device profile's
    (2.0, 2.0),  # a session's tighter setting
], ids=["device-5s", "session-2s"])
def test_a_session_with_no_operator_screen_is_stopped_after_the_timeout(
    tmp_path, clock, session, timeout_s
):
    state = make_state(tmp_path, clock, long_session() if session is None else tight(session))
    state.connect(0)
    state.connect(1)
    runner = state.start(by=0)
    try:
        for _ in range(120):
            clock.advance(0.5)
            state.heartbeat(0)
            assert state.supervise() is None, "the operator is connected and alive"
        state.disconnect(0)
        clock.advance(timeout_s - 0.5)
        assert state.supervise() is None
        assert state.without_operator_s() == pytest.approx(timeout_s - 0.5)
        assert runner.status == Status.RUNNING
        clock.advance(0.5)
        reason = f"no operator screen connected for {timeout_s:g} s"
        assert state.supervise() == reason
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        metrics = read_run(runner.run_dir).metrics
        assert metrics.status == "stopped"
        assert metrics.stop_reason == reason
        assert ("stop", "watchdog", reason) in events(runner)
        assert ("control", "screen 1", "screen 1 (the operator) disconnected") in events(runner)
        assert not state.locked and state.supervise() is None
    finally:
        state.close("test teardown", wait_s=30)


@pytest.mark.slow
def test_the_watchdog_stops_a_session_once(tmp_path, clock):
    state = make_state(tmp_path, clock, tight(2.0))
    state.connect(0)
    runner = state.start(by=0)
    try:
        state.disconnect(0)
        clock.advance(2.0)
        assert state.supervise() is not None
        second = state.supervise()  # the next UI tick
        assert runner.wait(timeout=30) is not None
        assert [e for e in events(runner) if e[1] == "watchdog"] == [
            ("stop", "watchdog", "no operator screen connected for 2 s")]
        assert second is None
    finally:
        state.close("test teardown", wait_s=30)


@pytest.mark.slow
def test_a_session_whose_operator_screen_goes_silent_is_stopped_after_the_timeout(state,
                                                                                 clock):
    """The operator's screen stays connected but sends no more heartbeats (a frozen tab, a
    suspended laptop): after the timeout the session stops, its record saying so; the
    viewers' heartbeats keep nothing alive."""
    state.load(long_session(), "test", by=0)
    runner = state.start(by=0)
    try:
        for _ in range(20):  # 10 s of heartbeats: alive
            clock.advance(0.5)
            state.heartbeat(0)
            assert state.supervise() is None
        for _ in range(9):
            clock.advance(0.5)
            state.heartbeat(1)
            state.heartbeat(2)
            assert state.supervise() is None
        assert state.operator_silent_s() == pytest.approx(4.5)
        assert state.without_operator_s() is None, "it is connected"
        assert runner.status == Status.RUNNING
        clock.advance(0.5)
        reason = "operator screen not responding for 5 s"
        assert state.supervise() == reason
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        metrics = read_run(runner.run_dir).metrics
        assert metrics.status == "stopped" and metrics.stop_reason == reason
        assert ("stop", "watchdog", reason) in events(runner)
        assert state.supervise() is None and state.operator_silent_s() is None
    finally:
        state.close("test teardown", wait_s=30)


@pytest.mark.slow
def test_a_tab_taking_control_before_the_timeout_keeps_the_session_running(state, clock):
    state.load(long_session(), "test", by=0)
    runner = state.start(by=0)
    try:
        state.disconnect(0)
        clock.advance(4.0)
        assert state.supervise() is None
        assert state.take_control(1) is True
        for _ in range(120):
            clock.advance(0.5)
            state.heartbeat(1)
            assert state.supervise() is None
        assert state.without_operator_s() is None
        assert runner.status == Status.RUNNING
        assert state.stop(by=1) is True
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
        assert read_run(runner.run_dir).metrics.stop_reason == STOP_REASON
        recorded = events(runner)
        assert not [e for e in recorded if e[1] == "watchdog"], recorded
        assert ("control", "screen 2", "screen 2 took control") in recorded
        assert ("stop", "screen 2", STOP_REASON) in recorded
    finally:
        state.close("test teardown", wait_s=30)


@pytest.mark.slow
def test_the_record_names_the_screen_of_every_command_and_change_of_control(state, clock):
    state.load(long_session(), "test", by=0)
    runner = state.start(by=0)
    try:
        assert state.started_by == 0
        assert state.pause(by=0)
        wait_until(lambda: runner.status == Status.PAUSED, what="the pause")
        assert state.take_control(1) is False
        state.answer_takeover(0, hand_over=True)  # screen 1 hands over to screen 2
        with pytest.raises(SessionStateError, match="only the operator"):
            state.resume(by=0)
        assert state.resume(by=1)
        wait_until(lambda: runner.status == Status.RUNNING, what="the resume")
        assert state.take_control(0) is False  # screen 1 asks back; screen 2 is silent
        clock.advance(TAKEOVER_TIMEOUT_S)
        state.heartbeat(0)
        state.supervise()
        assert state.operator == 0
        assert state.stop(by=0)
        result = runner.wait(timeout=30)
        assert result is not None and result.status == Status.STOPPED
    finally:
        state.close("test teardown", wait_s=30)
    recorded = [e for e in events(runner) if e[0] != "warning"]
    assert recorded == [
        ("start", "screen 1", "started from screen 1"),
        ("pause", "screen 1", ""),
        ("control", "screen 1", "screen 1 handed control to screen 2"),
        ("resume", "screen 2", ""),
        ("control", "screen 1", "screen 1 took control (the operator did not answer)"),
        ("stop", "screen 1", STOP_REASON),
        ("end", "", "stopped"),
    ]
