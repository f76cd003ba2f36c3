"""The dashboard in-process, without a browser: commands from several clients, locking,
what the panels show, files, results, binding and shutdown."""

from __future__ import annotations

import dataclasses
import json
import socket
import subprocess
import sys
from typing import Any

import pytest
import viser
from viser import _messages as viser_messages

from rehab_app.dashboard import Dashboard
from rehab_app.dashboard.access import is_loopback
from rehab_app.dashboard.server import check_bindable, url_of
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError
from rehab_app.protocols import load_session, session_from_data
from rehab_app.recording import read_run
from tests.dashboard_helpers import (
    QUICK,
    REPO,
    FakeClient,
    listening_addresses,
    long_session,
    non_loopback_address,
    sessions_folder,
    wait_until,
)


@pytest.fixture
def dashboard(tmp_path):
    dashboard = Dashboard(port=0, sessions_dir=sessions_folder(tmp_path),
                          runs_dir=tmp_path / "runs", tick_hz=0)
    yield dashboard
    dashboard.close()


@pytest.fixture
def running(dashboard):
    """A long session started from browser 1."""
    dashboard.state.load(long_session(), "test")
    assert dashboard.start(FakeClient(1))
    runner = dashboard.state.runner
    wait_until(lambda: runner.ring.count > 0, what="the first samples")
    dashboard.tick()
    yield dashboard, runner


def end(dashboard: Dashboard) -> None:
    runner = dashboard.state.runner
    dashboard.emergency_stop(FakeClient(9))
    assert runner.wait(timeout=30) is not None
    dashboard.tick()


@dataclasses.dataclass
class Event:
    """A GUI event as viser passes it to callbacks."""

    client: Any
    target: Any


EDITORS = ("elbow.period_s", "aitsmc.epsilon", "subject.height_m", "controller.name")


# -- several browsers ---------------------------------------------------------------------------


def test_a_start_from_a_second_browser_is_refused_with_a_notification(running):
    dashboard, runner = running
    second = FakeClient(2)
    assert not dashboard.start(second)
    assert second.titles == ["Start refused"]
    assert "already running" in second.notifications[0][1]
    assert dashboard.state.runner is runner
    assert runner.run_dir is not None
    assert [p.name for p in dashboard.state.runs_dir.iterdir()] == [runner.run_dir.name]


def test_controls_follow_the_session_for_every_browser(running):
    dashboard, runner = running
    c = dashboard.controls
    assert c.start.disabled and not c.stop.disabled and not c.pause.disabled
    assert not c.emergency_stop.disabled
    assert "running" in c.status.content
    dashboard.pause_or_resume(FakeClient(2))
    dashboard.tick()
    assert c.pause.label == "Resume"
    wait_until(lambda: runner.status == Status.PAUSED, what="the pause")
    dashboard.pause_or_resume(FakeClient(1))
    dashboard.tick()
    assert c.pause.label == "Pause"
    end(dashboard)
    assert not c.start.disabled and c.stop.disabled and c.pause.disabled
    assert not c.emergency_stop.disabled


# -- locking ------------------------------------------------------------------------------------


def test_every_input_is_locked_while_a_session_runs(running):
    dashboard, _ = running
    assert all(handle.disabled for handle in dashboard.inputs.values())
    assert dashboard.session_panel.choice.disabled and dashboard.session_panel.upload.disabled
    assert all(b.disabled for b in dashboard.gains_panel.reset.values())
    end(dashboard)
    for key in EDITORS:
        assert not dashboard.inputs[key].disabled, key
    assert not dashboard.session_panel.choice.disabled


def test_an_edit_sent_while_locked_is_refused_and_put_back(running):
    dashboard, _ = running
    handle = dashboard.inputs["elbow.period_s"]
    shown = handle.value
    handle.value = 99.0  # what a client would have typed (set from Python: no callback)
    dashboard._input_callback("elbow.period_s")(Event(FakeClient(2), handle))
    assert dashboard.state.value("elbow.period_s") == shown
    dashboard.tick()
    assert handle.value == shown


def test_a_user_edit_reaches_the_state(dashboard):
    handle = dashboard.inputs["aitsmc.epsilon"]
    handle.value = 0.25
    dashboard._input_callback("aitsmc.epsilon")(Event(FakeClient(1), handle))
    assert dashboard.state.valid_session().controller.gains.epsilon == 0.25


# -- validation shown next to the inputs --------------------------------------------------------


def test_an_invalid_protocol_value_is_explained_in_its_folder_and_start_is_disabled(dashboard):
    dashboard.state.set_value("elbow.period_s", 2.0)
    dashboard.tick()
    text = dashboard.protocol_panel.problems.content
    assert "Elbow · Period (s)" in text and "protocol.elbow.period_s = 2.0" in text
    assert "90°/s" in text
    assert dashboard.gains_panel.problems.content == ""
    assert dashboard.session_panel.problems.content == ""
    assert dashboard.controls.start.disabled
    assert "not ready" in dashboard.controls.status.content
    dashboard.state.set_value("elbow.period_s", 10.0)
    dashboard.tick()
    assert dashboard.protocol_panel.problems.content == ""
    assert not dashboard.controls.start.disabled


@pytest.mark.parametrize(("key", "value", "folder", "text"), [
    ("aitsmc.p", 8.0, "gains", "controller.gains.p = 8: must be an odd integer"),
    ("aitsmc.q", 11.0, "gains", "p must be greater than q"),
    ("aitsmc.epsilon", -1.0, "gains", "ε boundary layer (rad/s)"),
    ("subject.height_m", 2.5, "session", "Height (m)"),
])
def test_invalid_values_are_shown_in_the_folder_of_their_input(dashboard, key, value, folder,
                                                               text):
    dashboard.state.set_value(key, value)
    dashboard.tick()
    panel = {"gains": dashboard.gains_panel, "session": dashboard.session_panel}[folder]
    assert text in panel.problems.content
    assert dashboard.controls.start.disabled


def test_user_text_in_messages_cannot_inject_markup(dashboard):
    dashboard.state.set_value("aitsmc.gamma_theta", "<img src=x onerror=alert(1)>")
    dashboard.tick()
    text = dashboard.gains_panel.problems.content
    assert "<img" not in text and "&lt;img" in text


def test_only_the_selected_controllers_gains_are_shown(dashboard):
    dashboard.state.set_value("controller.name", "smc")
    dashboard.tick()
    visible = [name for name, f in dashboard.gains_panel.folders.items() if f.visible]
    assert visible == ["smc"]


def test_severity_shows_for_the_pathological_conditions_only(dashboard):
    assert not dashboard.inputs["condition.severity"].visible
    dashboard.state.set_value("condition.kind", "rigid")
    dashboard.tick()
    assert dashboard.inputs["condition.severity"].visible


# -- sessions -----------------------------------------------------------------------------------


def test_loading_a_session_file_fills_every_input(dashboard):
    client = FakeClient(1)
    assert dashboard.load_choice(client, "gentle-elbow")
    dashboard.tick()
    assert dashboard.inputs["elbow.period_s"].value == 12.0
    assert dashboard.inputs["elbow.repetitions"].value == 5.0
    assert dashboard.inputs["shoulder.moves"].value is False
    assert dashboard.inputs["shoulder.period_s"].disabled, "a joint that does not move"
    assert dashboard.session_panel.save_name.value == "gentle-elbow"
    assert "gentle-elbow" in dashboard.session_panel.files_note.content


def test_an_unknown_dropdown_entry_changes_nothing(dashboard):
    client = FakeClient(1)
    before = dashboard.state.values()
    assert not dashboard.load_choice(client, "../../etc/passwd")
    assert client.titles == ["Not loaded"] and dashboard.state.values() == before


def test_an_invalid_upload_notifies_its_browser_and_changes_nothing(dashboard):
    client = FakeClient(1)
    before = dashboard.state.values()
    assert not dashboard.upload(client, viser.UploadedFile("bad.json", b'{"format_version": 1'))
    title, body = client.notifications[0]
    assert title == "Upload rejected" and "bad.json" in body and "\n" not in body
    assert not dashboard.upload(client, viser.UploadedFile("big.json", b"0" * 50_000_000))
    assert "bytes" in client.notifications[1][1]
    assert dashboard.state.values() == before


def test_a_valid_upload_is_loaded(dashboard, tmp_path):
    client = FakeClient(1)
    content = (dashboard.state.sessions_dir / f"{QUICK}.json").read_bytes()
    assert dashboard.upload(client, viser.UploadedFile("mine.json", content))
    assert client.titles == ["Session loaded"]
    dashboard.tick()
    assert dashboard.inputs["elbow.period_s"].value == 4.0
    assert "upload mine.json" in dashboard.session_panel.files_note.content


def test_download_sends_the_validated_session(dashboard):
    client = FakeClient(1)
    dashboard.state.set_value("elbow.repetitions", 2.0)
    dashboard.download(client)
    ((name, content),) = client.downloads
    assert name == "paper-reproduction.json"
    assert session_from_data(json.loads(content)).protocol.elbow.repetitions == 2
    dashboard.state.set_value("elbow.repetitions", 0.0)
    dashboard.download(client)
    assert client.titles == ["Cannot download"] and len(client.downloads) == 1


def test_save_as_never_overwrites_without_confirmation(dashboard):
    client = FakeClient(1)
    path = dashboard.state.sessions_dir / "gentle-elbow.json"
    before = path.read_bytes()
    assert dashboard.save_as(client, "gentle-elbow") is None
    assert path.read_bytes() == before
    assert client.titles == ["Not saved"]
    assert dashboard.save_as(client, "gentle-elbow", overwrite=True) == path.resolve()
    assert load_session(path).name == "gentle-elbow"
    assert load_session(path).protocol == dashboard.state.valid_session().protocol


def test_save_as_makes_names_safe_and_says_so(dashboard):
    client = FakeClient(1)
    path = dashboard.save_as(client, "../../outside")
    assert path is not None and path.parent == dashboard.state.sessions_dir.resolve()
    assert path.name == "outside.json"
    assert "made safe" in client.notifications[0][1]
    dashboard.tick()
    assert "outside" in dashboard.session_panel.choice.options
    assert dashboard.session_panel.choice.value == "outside"
    assert dashboard.session_panel.save_name.value == "outside"
    assert dashboard.save_as(client, "_hidden") is None
    assert client.titles[-1] == "Not saved"


def test_invalid_files_in_the_sessions_folder_are_named(tmp_path):
    folder = sessions_folder(tmp_path)
    (folder / "broken.json").write_text('{"format_version": 99}')
    dashboard = Dashboard(port=0, sessions_dir=folder, runs_dir=tmp_path / "runs", tick_hz=0)
    try:
        assert "broken.json" in dashboard.session_panel.files_note.content
        assert "broken" not in dashboard.session_panel.choice.options
    finally:
        dashboard.close()


# -- the run ------------------------------------------------------------------------------------


def test_plots_arm_and_progress_follow_the_run(running):
    dashboard, runner = running
    wait_until(lambda: runner.snapshot().t_s > 1.0, what="a second of run")
    dashboard.tick()
    t = dashboard.plots.angles.data[0]
    assert len(t) > 50 and t[-1] > 0.9
    assert 0.0 < dashboard.controls.progress.value < 100.0
    assert "Repetition 1/20" in dashboard.controls.progress_text.content
    assert "RMSE (deg)" in dashboard.metrics.content and "steps/s" in dashboard.metrics.content
    q = dashboard.arm_view._q
    wait_until(lambda: runner.snapshot().t_s > 2.5, what="more run")
    dashboard.tick()
    assert not (dashboard.arm_view._q == q).all(), "the arm moves"


def test_emergency_stop_shows_why_and_records_it(running):
    dashboard, runner = running
    end(dashboard)
    status = dashboard.controls.status.content
    assert "stopped" in status and "emergency stop pressed on the dashboard" in status
    assert runner.run_dir.name in status
    metrics = read_run(runner.run_dir).metrics
    assert metrics["status"] == "stopped"
    assert metrics["stop_reason"] == "emergency stop pressed on the dashboard"
    assert "Final:" in dashboard.metrics.content


def test_a_fault_is_shown_with_its_reason(dashboard):
    session = long_session()
    strict = session.safety.model_copy(update={"tracking_error_deg": 0.01,
                                               "tracking_error_window_s": 0.01})
    dashboard.state.load(session.model_copy(update={"safety": strict}), "test")
    assert dashboard.start(FakeClient(1))
    runner = dashboard.state.runner
    assert runner.wait(timeout=60) is not None
    dashboard.tick()
    status = dashboard.controls.status.content
    assert "Status: fault" in status and "tracking error" in status
    assert runner.result.status == Status.FAULT
    assert "fault" in dashboard.results.summary.content
    assert not dashboard.controls.start.disabled


def test_emergency_stop_with_nothing_running_says_so(dashboard):
    client = FakeClient(1)
    dashboard.emergency_stop(client)
    assert client.titles == ["Emergency stop"] and "nothing is moving" in client.notifications[0][1]


def test_finished_runs_are_listed_and_their_files_downloadable(running):
    dashboard, runner = running
    end(dashboard)
    name = runner.run_dir.name
    assert dashboard.results.runs.options[0] == name
    assert dashboard.results.runs.value == name
    assert "stopped" in dashboard.results.summary.content
    client = FakeClient(1)
    for filename in ("metrics.json", "samples.csv", "session.json"):
        assert dashboard.download_run(client, name, filename)
    assert [n for n, _ in client.downloads] == [f"{name}-metrics.json", f"{name}-samples.csv",
                                                f"{name}-session.json"]
    assert json.loads(client.downloads[0][1])["status"] == "stopped"
    assert not dashboard.download_run(client, "../sessions", "metrics.json")
    assert client.titles == ["Cannot download"]


def test_the_report_of_a_finished_run_is_one_self_contained_page(running):
    dashboard, runner = running
    running_client = FakeClient(2)
    assert not dashboard.download_report(running_client, runner.run_dir.name)
    assert running_client.titles == ["No report"]  # not while the loop runs
    end(dashboard)
    assert not dashboard.results.report.disabled
    client = FakeClient(1)
    assert dashboard.download_report(client, runner.run_dir.name)
    ((name, content),) = client.downloads
    page = content.decode("utf-8")
    assert name == f"{runner.run_dir.name}-report.html"
    assert "emergency stop pressed on the dashboard" in page
    assert page.count("<img src='data:image/png;base64,") >= 4
    assert (runner.run_dir / "report.html").exists()  # also kept next to the run
    assert not dashboard.download_report(client, "../sessions")


def test_closing_stops_the_session_and_finishes_its_record(tmp_path):
    dashboard = Dashboard(port=0, sessions_dir=sessions_folder(tmp_path),
                          runs_dir=tmp_path / "runs", tick_hz=25.0)
    dashboard.state.load(long_session(), "test")
    assert dashboard.start(FakeClient(1))
    runner = dashboard.state.runner
    wait_until(lambda: runner.ring.count > 10, what="the run to start")
    dashboard.close()
    assert runner.status == Status.STOPPED
    metrics = read_run(runner.run_dir).metrics
    assert metrics["status"] == "stopped"
    assert metrics["stop_reason"] == "the dashboard was shut down"


# -- network ------------------------------------------------------------------------------------


def test_the_server_binds_loopback_only_by_default(dashboard):
    assert dashboard.url == f"http://127.0.0.1:{dashboard.port}"
    assert listening_addresses(dashboard.port) == {"127.0.0.1"}
    address = non_loopback_address()
    if address is not None:
        with socket.socket() as s, pytest.raises(OSError):
            s.settimeout(2.0)
            s.connect((address, dashboard.port))


def test_no_client_can_open_a_public_share_tunnel(dashboard):
    handlers = dashboard.server._websock_server._incoming_handlers
    assert viser_messages.ShareUrlRequest not in handlers


def test_an_address_that_cannot_be_bound_is_refused_at_once():
    with pytest.raises(InvalidInputError, match="--host"):
        check_bindable("203.0.113.7")
    with pytest.raises(InvalidInputError):
        check_bindable("no-such-host.invalid")
    check_bindable("127.0.0.1")
    for port in (-1, 65536, 2.5, True):
        with pytest.raises(InvalidInputError, match="--port"):
            check_bindable("127.0.0.1", port)


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("localhost", True), ("::1", True), ("127.0.0.2", True),
    ("0.0.0.0", False), ("::", False), ("192.168.1.10", False), ("example.org", False),
])
def test_which_hosts_count_as_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_urls_are_openable():
    assert url_of("127.0.0.1", 8080) == "http://127.0.0.1:8080"
    assert url_of("0.0.0.0", 8081) == "http://127.0.0.1:8081"
    assert url_of("::1", 8082) == "http://[::1]:8082"


def test_the_engine_imports_and_runs_without_viser():
    code = (
        "import sys; sys.modules['viser'] = None\n"
        "import rehab_app.cli, rehab_app.engine.runner, rehab_app.recording\n"
        "from rehab_app.protocols import paper_reproduction\n"
        "from rehab_app.engine.runner import run_session\n"
        "s = paper_reproduction().with_changes(duration_s=0.2)\n"
        "print(run_session(s, runs_dir=None).status.value)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "completed"
