"""The dashboard server: viser, the panels wired to the state, the UI tick, and ``serve``.

Threads:

- the live session runs in its own process (1 kHz, paced to the wall clock), started by
  :meth:`DashboardState.start` (:mod:`rehab_app.engine.process`); a thread here reads its
  state as it comes up the pipe;
- viser's thread pool, where GUI callbacks run: they only submit commands to the state
  (which starts or commands the runner) and send notifications or downloads to the
  browser that asked;
- the **UI tick** (:data:`TICK_HZ`): reads ``runner.snapshot()`` and the state, and
  pushes what changed to every browser inside ``server.atomic()``. It is the only thread
  that updates the shared GUI and the 3D scene; plots are sent only when there are new
  samples, the arm is posed by setting two frame rotations, text only when it changed.

All browsers share one GUI (``server.gui``): they see and drive the same session, and a
late joiner gets the current state from viser's replay.
"""

from __future__ import annotations

import contextlib
import io
import logging
import pathlib
import signal
import socket
import sys
import threading
import time
from typing import Any, Protocol

import numpy as np
import viser
from viser import _messages as viser_messages

from rehab_app.dashboard import panels, text
from rehab_app.dashboard.access import Access, Gate, guarded, is_loopback, new_token
from rehab_app.dashboard.fields import PROTOCOL_FIELDS
from rehab_app.dashboard.plots import WINDOW_S, add_live_plots
from rehab_app.dashboard.scene import ArmView, light_scene
from rehab_app.dashboard.state import DashboardState, Validation
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import InvalidInputError, RecordingError, RehabError, SessionStateError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session
from rehab_app.recording import RunInfo
from rehab_app.subject import Subject

TICK_HZ = 30.0
"""Rate of the UI tick (plots, arm, status), Hz."""

METRICS_EVERY_S = 0.25
"""The metrics table is re-rendered at most this often, s."""

SHUTDOWN_WAIT_S = 15.0
"""How long closing waits for the running session's safe stop and record, s."""

STOP_REASON = "stopped from the dashboard"
ESTOP_REASON = "emergency stop pressed on the dashboard"
SHUTDOWN_REASON = "the dashboard was shut down"

_log = logging.getLogger(__name__)

class Client(Protocol):
    """What a callback needs of the browser that triggered it (a ``viser.ClientHandle``)."""

    client_id: int

    def add_notification(self, title: str, body: str, **kwargs: Any) -> Any: ...

    def send_file_download(self, filename: str, content: bytes, **kwargs: Any) -> None: ...


def check_bindable(host: str, port: int = 0) -> None:
    """Raise :class:`InvalidInputError` unless a server socket can be bound to ``host``
    and ``port`` is a port number (viser would otherwise retry ports forever and never
    start)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InvalidInputError.single("--port", port, "must be in [0, 65535] (0: any free port)")
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, kind, proto, _, address = infos[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(address)
    except OSError as exc:
        raise InvalidInputError.single(
            "--host", host, f"must be an address of this machine, e.g. 127.0.0.1 ({exc})"
        ) from None


def url_of(host: str, port: int) -> str:
    """The URL to open for a server bound to ``host`` (all interfaces: this machine)."""
    shown = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(host, host)
    if ":" in shown:
        shown = f"[{shown}]"
    return f"http://{shown}:{port}"


class Dashboard:
    """The therapist dashboard on a viser server (see the module docstring).

    Args:
        host: Address to bind (loopback by default).
        port: Port; 0 picks a free one. viser moves to the next free port if it is
            taken, so read the real one from :attr:`port`.
        access: Who may connect (:mod:`rehab_app.dashboard.access`); by default a new
            random token, given in :attr:`link`.
        sessions_dir: Session files offered in the dropdown; Save-as writes there.
        runs_dir: Where live sessions are recorded.
        session: Session shown at first (the paper's experiment by default).
        tick_hz: Rate of the UI tick; 0 starts no tick thread (tests call :meth:`tick`).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        sessions_dir: pathlib.Path | str = "sessions",
        runs_dir: pathlib.Path | str = "runs",
        session: Session | None = None,
        tick_hz: float = TICK_HZ,
        access: Access | None = None,
    ) -> None:
        check_bindable(host, port)
        self.access = access if access is not None else Access(new_token(), host)
        if self.access.host != host:
            raise ValueError(f"access is for host {self.access.host}, not {host}")
        self.state = DashboardState(sessions_dir, runs_dir, session)
        self.state.warm()
        self.host = host
        self.gate = Gate(self.access)
        server = None
        try:
            # viser prints a banner with the address but not the token (whatever
            # ``verbose`` says): it would send people to a refusal, so it is dropped.
            with guarded(self.gate), contextlib.redirect_stdout(io.StringIO()):
                server = viser.ViserServer(host=host, port=port, label="rehab_app",
                                           verbose=False)
        except BaseException:
            if server is not None:
                server.stop()
            self.state.close(SHUTDOWN_REASON, 0.0)
            raise
        self.server = server
        # Any client may ask viser to open a public share tunnel (through an outside
        # server) with a websocket message, button or not: refuse it.
        self.server._websock_server.unregister_handler(viser_messages.ShareUrlRequest)
        self._build()
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.tick()
        if tick_hz > 0:
            self._thread = threading.Thread(
                target=self._tick_loop, args=(1.0 / tick_hz,), name="dashboard-ui", daemon=True
            )
            self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The page's address (a browser there without the token is refused)."""
        return url_of(self.host, self.port)

    @property
    def link(self) -> str:
        """The address to open: :attr:`url` with the token."""
        return self.access.url(self.url)

    # -- building -----------------------------------------------------------------------------

    def _build(self) -> None:
        server, state = self.server, self.state
        gui = server.gui
        gui.configure_theme(show_share_button=False, control_width="medium")
        gui.main_panel.dock_right()
        values = state.values()
        tabs = panels.add_plot_panel(gui)
        self.plots = add_live_plots(gui, tabs.tracking, tabs.sliding)
        self.controls = panels.add_run_controls(gui)
        self.metrics = panels.add_metrics_panel(gui)
        self.session_panel = panels.add_session_panel(
            gui, values, state.session_choices(), state.source, state.session_name
        )
        self.protocol_panel = panels.add_protocol_panel(gui, values)
        self.gains_panel = panels.add_gains_panel(gui, values, values["controller.name"])
        self.results = panels.add_results_panel(gui)
        self.inputs: panels.Inputs = {
            **self.session_panel.inputs, **self.protocol_panel.inputs, **self.gains_panel.inputs,
        }
        first = state.validate().session
        light_scene(server)
        self.arm_view = ArmView(server, first.subject if first is not None else Subject())
        self._start_posture = np.zeros(len(JOINT_NAMES))
        self._form_revision = -1
        self._edit_revision = -1
        self._files_revision: tuple[str, ...] = ()
        self._locked: bool | None = None
        self._run_revision = 0
        self._finished_run: int = -1
        self._metrics_t = 0.0
        self._runs: dict[str, RunInfo] = {}
        self._runs_dirty = True
        self._shown_run: str | None = None
        self._shown_name = state.session_name
        self._pause_requested = False
        self._connect()

    def _connect(self) -> None:
        """Callbacks: each reads its input, submits one command, and notifies its browser.

        Values set from Python (the tick copying the form back) come with no client and
        are ignored.
        """
        for key, handle in self.inputs.items():
            handle.on_update(self._input_callback(key))
        sp, c, r = self.session_panel, self.controls, self.results

        def on_user(command, *args):
            def callback(event: viser.GuiEvent) -> None:
                if event.client is not None:
                    command(event.client, *(arg() for arg in args))
            return callback

        sp.choice.on_update(on_user(self.load_choice, lambda: sp.choice.value))
        sp.upload.on_upload(on_user(self.upload, lambda: sp.upload.value))
        sp.download.on_click(on_user(self.download))
        sp.save.on_click(on_user(self.save_as, lambda: sp.save_name.value))
        for name, button in self.gains_panel.reset.items():
            button.on_click(on_user(self.reset_gains, lambda name=name: name))
        c.start.on_click(on_user(self.start))
        c.pause.on_click(on_user(self.pause_or_resume))
        c.stop.on_click(on_user(self.stop))
        c.emergency_stop.on_click(lambda event: self.emergency_stop(event.client))
        r.refresh.on_click(on_user(self.refresh_runs))
        for name, button in r.downloads.items():
            button.on_click(on_user(self.download_run, lambda: r.runs.value,
                                    lambda name=name: name))
        r.report.on_click(on_user(self.download_report, lambda: r.runs.value))

    def _input_callback(self, key: str):
        def callback(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.state.set_value(key, event.target.value)

        return callback

    # -- commands (callbacks; tests call them directly) ---------------------------------------

    def start(self, client: Client | None) -> bool:
        """Start the edited session; refused (with a notification) if one is running."""
        try:
            self.state.start(None if client is None else client.client_id)
        except SessionStateError as exc:
            _notify(client, "Start refused", str(exc), "yellow")
            return False
        except RehabError as exc:
            _notify(client, "Cannot start", str(exc), "red")
            return False
        self._pause_requested = False
        return True

    def pause_or_resume(self, client: Client | None) -> None:
        if self._pause_requested:
            if self.state.resume():
                self._pause_requested = False
        elif self.state.pause():
            self._pause_requested = True

    def stop(self, client: Client | None) -> None:
        if not self.state.stop(STOP_REASON):
            _notify(client, "Stop", "No session is running.", "gray")

    def emergency_stop(self, client: Client | None) -> None:
        """Always accepted; with nothing running there is nothing to stop."""
        if not self.state.emergency_stop(ESTOP_REASON):
            _notify(client, "Emergency stop", "No session is running: nothing is moving.",
                    "gray")

    def load_choice(self, client: Client | None, label: str) -> bool:
        """Load an entry of the session dropdown."""
        try:
            self.state.load_choice(label)
        except (InvalidInputError, SessionStateError) as exc:
            self.state.refresh_form()  # put the dropdown back
            _notify(client, "Not loaded", str(exc), "red")
            return False
        return True

    def upload(self, client: Client | None, file: viser.UploadedFile) -> bool:
        """Load an uploaded session file; an invalid one changes nothing."""
        try:
            session = self.state.load_upload(file.name, file.content)
        except (InvalidInputError, SessionStateError) as exc:
            _notify(client, "Upload rejected", str(exc), "red")
            return False
        _notify(client, "Session loaded", f"{file.name[:80]}: {session.summary()}", "green")
        return True

    def download(self, client: Client | None) -> None:
        """Send the edited session, validated, as a JSON file."""
        try:
            name, content = self.state.export()
        except InvalidInputError as exc:
            _notify(client, "Cannot download", str(exc), "red")
            return
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)

    def save_as(self, client: Client | None, name: str,
                overwrite: bool = False) -> pathlib.Path | None:
        """Save into the sessions folder under the sanitized ``name``; an existing file is
        only replaced after a confirmation (a dialog on the browser that asked)."""
        try:
            if not overwrite and self.state.exists(name):
                raise FileExistsError(name)
            path = self.state.save_as(name, overwrite=overwrite)
        except FileExistsError:
            self._confirm_overwrite(client, name)
            return None
        except InvalidInputError as exc:
            _notify(client, "Not saved", str(exc), "red")
            return None
        note = "" if path.stem == name else f" (the name {name!r} was made safe)"
        _notify(client, "Saved", f"{path.name} in the sessions folder{note}", "green")
        return path

    def _confirm_overwrite(self, client: Client | None, name: str) -> None:
        gui = getattr(client, "gui", None)
        if gui is None:
            _notify(client, "Not saved", f"{self.state.saved_name(name)}.json exists", "red")
            return
        saved = self.state.saved_name(name)
        with gui.add_modal(f"Overwrite {saved}.json?") as modal:
            gui.add_markdown(f"`{text.escape(saved)}.json` already exists in the sessions "
                             "folder.")
            overwrite = gui.add_button("Overwrite", color="red")
            cancel = gui.add_button("Cancel")

        @overwrite.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()
            self.save_as(client, name, overwrite=True)

        @cancel.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()

    def reset_gains(self, client: Client | None, controller: str) -> None:
        try:
            self.state.reset_gains(controller)
        except (InvalidInputError, SessionStateError) as exc:
            _notify(client, "Gains not reset", str(exc), "red")

    def refresh_runs(self, client: Client | None = None) -> None:
        self._runs_dirty = True

    def download_run(self, client: Client | None, run: str, filename: str) -> bool:
        """Send one file of a listed run folder."""
        try:
            content = self.state.run_file(run, filename)
        except InvalidInputError as exc:
            _notify(client, "Cannot download", str(exc), "red")
            return False
        if client is not None:
            client.send_file_download(f"{run}-{filename}", content, save_immediately=True)
        return True

    def download_report(self, client: Client | None, run: str) -> bool:
        """Write the chosen run's report into its folder and send it as one HTML page."""
        try:
            name, content = self.state.run_report(run)
        except (InvalidInputError, SessionStateError, RecordingError) as exc:
            _notify(client, "No report", str(exc), "red")
            return False
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)
        return True

    # -- the UI tick --------------------------------------------------------------------------

    def _tick_loop(self, period_s: float) -> None:
        next_t = time.perf_counter()
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # the view must survive a bad frame; the run is unaffected
                _log.exception("dashboard UI tick failed")
            next_t += period_s
            delay = next_t - time.perf_counter()
            if delay < 0.0:
                next_t = time.perf_counter()
                delay = 0.0
            self._stop.wait(delay)

    def tick(self) -> None:
        """Bring every browser up to date with the state and the running session."""
        state = self.state
        runner = state.runner
        snapshot = runner.snapshot(WINDOW_S) if runner is not None else None
        validation = state.validate()
        locked = state.locked
        if not locked and validation.session is not None:
            # Outside the atomic block: building a new subject's arm takes a while.
            self.arm_view.build(validation.session.subject)
            self._start_posture = np.radians(
                validation.session.protocol.start_posture_deg.array_deg()
            )
        runs = self._read_runs(snapshot)
        with self.server.atomic():
            self._show_session_files()  # first: a saved file must be an option to be shown
            if state.form_revision != self._form_revision:
                self._form_revision = state.form_revision
                self._push_form()
            if state.edit_revision != self._edit_revision or locked != self._locked:
                self._edit_revision = state.edit_revision
                self._show_form(validation, locked)
            self._locked = locked
            self._show_controls(validation, snapshot, locked)
            if snapshot is None or len(snapshot.samples) == 0:
                self.arm_view.show(self._start_posture, self._start_posture)
            else:
                self._show_run(snapshot)
            if runs is not None:
                self._show_runs(runs)
            self._show_selected_run()

    def _push_form(self) -> None:
        values = self.state.values()
        for key, handle in self.inputs.items():
            handle.value = values[key]
        choice = self.state.source
        if choice in self.session_panel.choice.options:
            self.session_panel.choice.value = choice
        name = self.state.session_name
        if name != self._shown_name:  # a new session: offer its name for Save-as
            self._shown_name = name
            self.session_panel.save_name.value = name

    def _show_form(self, validation: Validation, locked: bool) -> None:
        values = self.state.values()
        for handle in self.inputs.values():
            handle.disabled = locked
        for joint in JOINT_NAMES:
            moves = bool(values[f"{joint}.moves"])
            for field in PROTOCOL_FIELDS[joint][1:]:
                self.inputs[field.key].disabled = locked or not moves
        self.inputs["condition.severity"].visible = values["condition.kind"] != "relaxed"
        controller = values["controller.name"]
        for name, folder in self.gains_panel.folders.items():
            folder.visible = name == controller
        for button in self.gains_panel.reset.values():
            button.disabled = locked
        sp = self.session_panel
        sp.choice.disabled = locked
        sp.upload.disabled = locked
        sections = text.problem_sections(validation.problems, controller)
        _set_text(sp.problems, sections["session"])
        _set_text(self.protocol_panel.problems, sections["protocol"])
        _set_text(self.gains_panel.problems, sections["controller"])
        _set_text(self.protocol_panel.summary, text.protocol_summary(validation.session))

    def _show_session_files(self) -> None:
        state = self.state
        choices = state.session_choices()
        key = (*choices, *state.invalid_files, state.source)
        if key == self._files_revision:
            return
        self._files_revision = key
        self.session_panel.choice.options = choices
        _set_text(self.session_panel.files_note,
                  text.files_note(state.source, state.invalid_files))
        self.session_panel.files_note.visible = True

    def _show_controls(self, validation: Validation, snapshot: Snapshot | None,
                       locked: bool) -> None:
        c = self.controls
        c.start.disabled = locked or not validation.valid
        active = snapshot is not None and snapshot.status.active
        c.pause.disabled = not active or (snapshot is not None
                                          and snapshot.status == Status.STOPPING)
        c.stop.disabled = not active
        if not active:
            self._pause_requested = False
        label = "Resume" if self._pause_requested else "Pause"
        if c.pause.label != label:
            c.pause.label = label
            paused = self._pause_requested
            c.pause.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE
        _set_text(c.status, text.status_text(snapshot, validation.valid, self._pause_requested))
        if snapshot is None:
            c.progress.value = 0.0
            _set_text(c.progress_text, "")
            return
        c.progress.value = round(100.0 * snapshot.progress, 1)
        _set_text(c.progress_text, text.progress_text(snapshot))

    def _show_run(self, snapshot: Snapshot) -> None:
        runner = self.state.runner
        assert runner is not None
        if self.state.run_revision != self._run_revision:
            self._run_revision = self.state.run_revision
            self.plots.clear()
        last = snapshot.samples[-1]
        # During a safe stop the reference is no longer followed: no ghost.
        self.arm_view.show(LAYOUT.of(last, "q"), LAYOUT.of(last, "q_d"),
                           ghost=LAYOUT.of(last, "mode") == 0.0)
        self.plots.show(snapshot.samples, snapshot.sample_count, self.state.torque_limit)
        now = time.perf_counter()
        finished = snapshot.status.finished and runner.result is not None
        if finished and self._finished_run != self._run_revision:
            self._finished_run = self._run_revision
            _set_text(self.metrics, text.final_metrics(runner.result.metrics))
            self._runs_dirty = True
        elif not finished and now - self._metrics_t >= METRICS_EVERY_S:
            self._metrics_t = now
            _set_text(self.metrics, text.live_metrics(snapshot))

    # -- results ------------------------------------------------------------------------------

    def _read_runs(self, snapshot: Snapshot | None) -> list[RunInfo] | None:
        finished_now = (
            snapshot is not None and snapshot.status.finished
            and self._finished_run != self.state.run_revision
        )
        if not (self._runs_dirty or finished_now):
            return None
        self._runs_dirty = False
        return self.state.recent_runs()

    def _show_runs(self, runs: list[RunInfo]) -> None:
        self._runs = {run.label: run for run in runs}
        options = tuple(self._runs) or (panels.NO_RUNS,)
        newest_changed = options[0] != self.results.runs.options[0]
        self.results.runs.options = options
        if newest_changed:
            self.results.runs.value = options[0]
        for button in (*self.results.downloads.values(), self.results.report):
            button.disabled = not self._runs
        self._shown_run = None

    def _show_selected_run(self) -> None:
        name = self.results.runs.value
        if name == self._shown_run:
            return
        self._shown_run = name
        run = self._runs.get(name)
        _set_text(self.results.summary, "" if run is None else text.run_summary(run))

    # -- closing ------------------------------------------------------------------------------

    def close(self, reason: str = SHUTDOWN_REASON) -> None:
        """Stop the running session (its record is finished), the UI tick, the server."""
        if self._closed:
            return
        self._closed = True
        self.state.close(reason, SHUTDOWN_WAIT_S)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.server.stop()


# -- helpers ---------------------------------------------------------------------------------


def _set_text(handle: viser.GuiMarkdownHandle, text: str) -> None:
    """Markdown is re-parsed and re-sent on every assignment: only assign changes."""
    if handle.content != text:
        handle.content = text


def _notify(client: Client | None, title: str, body: str, color: str) -> None:
    if client is not None:
        client.add_notification(title, body, color=color, auto_close_seconds=8.0)


# -- serve -----------------------------------------------------------------------------------


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    sessions_dir: pathlib.Path | str = "sessions",
    runs_dir: pathlib.Path | str = "runs",
    access: Access | None = None,
) -> None:
    """Run the dashboard until Ctrl-C (or SIGTERM, SIGHUP), then stop cleanly.

    Prints the link to open, with its token (the real port: viser moves on if ``port``
    is taken). A non-loopback ``host`` prints a warning: whoever has the link and can
    reach the port drives the arm, over unencrypted HTTP.
    """
    dashboard = Dashboard(host=host, port=port, sessions_dir=sessions_dir, runs_dir=runs_dir,
                          access=access)
    stop = threading.Event()
    why: list[str] = []
    previous: dict[int, Any] = {}

    def ask_to_stop(signum, frame) -> None:
        if not why:
            why.append(f"the dashboard was stopped ({signal.Signals(signum).name})")
        stop.set()

    if threading.current_thread() is threading.main_thread():
        # Ctrl-C, SIGTERM and SIGHUP only ask the loop below to end, so that shutting down
        # is never cut short half-way (a second Ctrl-C changes nothing).
        for signum in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if signum is not None:
                previous[signum] = signal.signal(signum, ask_to_stop)
    try:
        if not is_loopback(host):
            print(
                f"rehab-app: warning: listening on {host} (not only this machine). Anyone "
                "who can reach this port and has the link below can watch and start, change "
                "or stop sessions, and the connection is not encrypted (plain HTTP): use it "
                "only on a trusted network.",
                file=sys.stderr, flush=True,
            )
        print(f"rehab_app dashboard: {dashboard.link}  (Ctrl-C to stop)", flush=True)
        if dashboard.access.token is not None:
            print("  (the link holds this launch's access token: share it only with whoever "
                  "may drive the arm)", flush=True)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:  # not the main thread: no handlers were installed
        pass
    finally:
        if dashboard.state.locked:
            print("stopping the running session and finishing its record…", flush=True)
        dashboard.close(why[0] if why else SHUTDOWN_REASON)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        print("dashboard stopped", flush=True)


__all__ = ["Dashboard", "check_bindable", "serve", "url_of"]
