"""The dashboard server: viser, a view per browser tab, the UI tick, and ``serve``.

Threads:

- the live session runs in its own process (1 kHz, paced to the wall clock), started by
  :meth:`DashboardState.start` (:mod:`rehab_app.engine.process`); a thread here reads its
  state as it comes up the pipe;
- viser's thread pool, where GUI callbacks run: they only submit commands to the state
  (which starts or commands the runner) and send notifications or downloads to the
  tab that asked;
- the **UI tick** (:data:`TICK_HZ`): reads ``runner.snapshot()`` and the state, computes
  one :class:`~rehab_app.dashboard.view.Frame` and has every tab's view show it; it also
  runs the state's supervision (requests for control, the operator watchdog). It is the
  only thread that updates the GUI and the 3D scene; plots are sent only when there are
  new samples, the arm is posed by setting two frame rotations, text only when it changed.

Each tab has its own GUI (:mod:`rehab_app.dashboard.view`), built when it connects; the
3D scene is shared. The page itself is viser's, with the additions of
:mod:`rehab_app.dashboard.page`, behind the access control of
:mod:`rehab_app.dashboard.access`.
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

from rehab_app.dashboard import history, page, text
from rehab_app.dashboard.access import Access, Gate, guarded, is_loopback, new_token
from rehab_app.dashboard.desk import patient_problem_text
from rehab_app.dashboard.plots import WINDOW_S, plot_frame
from rehab_app.dashboard.scene import ArmView, light_scene
from rehab_app.dashboard.state import ESTOP_REASON, STOP_REASON, DashboardState
from rehab_app.dashboard.view import ClientView, Frame
from rehab_app.engine.layout import LAYOUT, MODE_SAFE_STOP
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError, RecordingError, RehabError, SessionStateError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import sanitize_name
from rehab_app.protocols import Session
from rehab_app.subject import Subject
from rehab_app.timing import Pacer

TICK_HZ = 30.0
"""Rate of the UI tick (plots, arm, status), Hz."""

METRICS_EVERY_S = 0.25
"""The metrics table is re-rendered at most this often, s."""

SHUTDOWN_WAIT_S = 15.0
"""How long closing waits for the running session's safe stop and record, s."""

SHUTDOWN_REASON = "the dashboard was shut down"

_log = logging.getLogger(__name__)


class Client(Protocol):
    """What a command needs of the tab that gave it (a ``viser.ClientHandle``)."""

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


SHARE_REFUSED = "a screen asked for a public share link: refused"


class _Server(viser.ViserServer):
    """viser's server without its share tunnel: any client may ask for one with a
    websocket message (button or not), and it would expose the arm's controls through an
    outside server."""

    def request_share_url(self, verbose: bool = True) -> None:
        _log.warning(SHARE_REFUSED)
        return None


class Dashboard:
    """The therapist dashboard on a viser server (see the module docstring).

    Args:
        host: Address to bind (loopback by default).
        port: Port; 0 picks a free one. viser moves to the next free port if it is
            taken, so read the real one from :attr:`port`.
        sessions_dir: Session files offered in the dropdown; Save-as writes there.
        runs_dir: Where live sessions are recorded.
        session: Session shown at first (the paper's experiment by default).
        tick_hz: Rate of the UI tick; 0 starts no tick thread (tests call :meth:`tick`).
        access: Who may connect (:mod:`rehab_app.dashboard.access`); by default a new
            random token, given in :attr:`link`.
        data_dir: The clinic's data: its database of patients and runs
            (:mod:`rehab_app.clinic`); by default ``clinic`` beside ``runs_dir``.
        patient: The patient picker's entry chosen at first (nobody by default).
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
        data_dir: pathlib.Path | str | None = None,
        patient: str | None = None,
    ) -> None:
        check_bindable(host, port)
        self.access = access if access is not None else Access(new_token(), host)
        if self.access.host != host:
            raise ValueError(f"access is for host {self.access.host}, not {host}")
        self.state = DashboardState(sessions_dir, runs_dir, session, data_dir=data_dir,
                                    patient=patient)
        self.state.warm()
        self.host = host
        self.gate = Gate(self.access)
        self.views: dict[int, ClientView] = {}
        self._gone: set[int] = set()
        """Tabs that left before their view was listed."""
        self._views_lock = threading.Lock()
        self._tick_lock = threading.Lock()
        self._frame: Frame | None = None
        self._metrics_t = 0.0
        self._metrics_text = "No session yet."
        self._finished_revision = -1
        self._runs: tuple | None = None
        self._runs_dirty = True
        self._history_cache: dict[str, Any] = {}
        server = None
        try:
            # viser prints a banner with the address but not the token (whatever
            # ``verbose`` says): it would send people to a refusal, so it is dropped.
            with guarded(self.gate, page.serving), contextlib.redirect_stdout(io.StringIO()):
                server = _Server(host=host, port=port, label="rehab_app", verbose=False)
        except BaseException:
            if server is not None:
                server.stop()
            self.state.close(SHUTDOWN_REASON, 0.0)
            raise
        self.server = server
        gui = server.gui
        gui.configure_theme(show_share_button=False, control_width="medium")
        gui.main_panel.dock_right()
        light_scene(server)
        first = self.state.validate().session
        self.arm_view = ArmView(server, first.subject if first is not None else Subject())
        self._start_posture = np.zeros(len(JOINT_NAMES))
        server.on_client_connect(self._connected)
        server.on_client_disconnect(self._disconnected)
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

    # -- tabs ---------------------------------------------------------------------------------

    def _connected(self, client: viser.ClientHandle) -> None:
        # viser runs both callbacks in its thread pool: a tab may leave (a reload, a lost
        # network) before or while its view is built, and must then leave nothing behind.
        client_id = client.client_id
        with self._views_lock:
            if client_id in self._gone:
                self._gone.discard(client_id)
                return
        self.state.connect(client_id)
        frame = self._frame or self._make_frame()
        view = ClientView(self, client, frame)
        with self._views_lock:
            gone = client_id in self._gone
            self._gone.discard(client_id)
            if not gone:
                self.views[client_id] = view
        if gone:
            self.state.disconnect(client_id)
            return
        with self._tick_lock:
            view.show(self._make_frame(runs=True))

    def _disconnected(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            if self.views.pop(client.client_id, None) is None:
                self._gone.add(client.client_id)  # its view is not built yet
        self.state.disconnect(client.client_id)

    def view_of(self, client_id: int) -> ClientView:
        """The view of a connected tab (tests and tools)."""
        with self._views_lock:
            return self.views[client_id]

    # -- commands (callbacks; tests call them directly) ---------------------------------------

    def _refused(self, client: Client | None, title: str, exc: Exception) -> None:
        color = "yellow" if isinstance(exc, SessionStateError) else "red"
        _notify(client, title, str(exc), color)

    def start(self, client: Client | None) -> bool:
        """Start the edited session (the operator's tab only)."""
        try:
            self.state.start(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Start refused", exc)
            return False
        except RehabError as exc:
            self._refused(client, "Cannot start", exc)
            return False
        return True

    def pause_or_resume(self, client: Client | None) -> None:
        try:
            if self.state.pause_requested:
                self.state.resume(_id(client))
            else:
                self.state.pause(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Refused", exc)

    def stop(self, client: Client | None) -> None:
        try:
            if not self.state.stop(STOP_REASON, _id(client)):
                _notify(client, "Stop", "No session is running.", "gray")
        except SessionStateError as exc:
            self._refused(client, "Stop refused", exc)

    def emergency_stop(self, client: Client | None) -> None:
        """Always accepted, from every tab; it latches until acknowledged."""
        self.state.emergency_stop(_id(client), ESTOP_REASON)
        self.tick()  # every screen shows it now, not at the next tick

    def acknowledge(self, client: Client | None) -> bool:
        try:
            self.state.acknowledge(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Not acknowledged", exc)
            return False
        return True

    def load_choice(self, client: Client | None, label: str) -> bool:
        """Load an entry of the session dropdown."""
        try:
            self.state.load_choice(label, by=_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self.state.refresh_form()  # put the dropdown back
            self._refused(client, "Not loaded", exc)
            return False
        return True

    def upload(self, client: Client | None, file: viser.UploadedFile) -> bool:
        """Load an uploaded session file; an invalid one changes nothing and every
        problem is listed (a dialog on the tab that uploaded it)."""
        try:
            session = self.state.load_upload(file.name, file.content, by=_id(client))
        except InvalidInputError as exc:
            self._show_problems(client, f"{file.name[:80]} was not loaded", exc)
            return False
        except SessionStateError as exc:
            self._refused(client, "Upload refused", exc)
            return False
        _notify(client, "Session loaded", f"{file.name[:80]}: {session.summary()}", "green")
        return True

    def _show_problems(self, client: Client | None, title: str,
                       exc: InvalidInputError) -> None:
        gui = getattr(client, "gui", None)
        if gui is None:
            _notify(client, title, "; ".join(exc.lines()), "red")
            return
        count = len(exc.problems)
        with gui.add_modal(title) as modal:
            gui.add_markdown(f"{count} problem{'s' if count > 1 else ''} — nothing was "
                             "changed:")
            gui.add_markdown(text.upload_problems(exc.problems))
            close = gui.add_button("Close")

        @close.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()

    def download(self, client: Client | None) -> None:
        """Send the edited session, validated, as a JSON file."""
        try:
            name, content = self.state.export()
        except InvalidInputError as exc:
            self._show_problems(client, "Cannot download: the session has problems", exc)
            return
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)

    def save_as(self, client: Client | None, name: str,
                overwrite: bool = False) -> pathlib.Path | None:
        """Save into the sessions folder under the sanitized ``name``; an existing file is
        only replaced after a confirmation (a dialog on the tab that asked)."""
        try:  # who may save is checked before whether the file exists
            path = self.state.save_as(name, overwrite=overwrite, by=_id(client))
        except FileExistsError:
            self._confirm_overwrite(client, name)
            return None
        except InvalidInputError as exc:
            self._show_problems(client, "Not saved: the session has problems", exc)
            return None
        except SessionStateError as exc:
            self._refused(client, "Not saved", exc)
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
            self.state.reset_gains(controller, by=_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, "Gains not reset", exc)

    def apply_live_gains(self, client: Client | None) -> bool:
        """Apply gains now: the running controller takes the edited gains (the engineer's,
        on the operator's screen); a gain that is not valid is shown at its input."""
        try:
            self.state.apply_live_gains(_id(client))
        except InvalidInputError:
            _notify(client, "Gains not applied",
                    "Correct the gains marked in the Gains panel; the session goes on with "
                    "the gains it had.", "red")
            return False
        except SessionStateError as exc:
            self._refused(client, "Gains not applied", exc)
            return False
        _notify(client, "Gains applied", "The running session uses them now; its record "
                "says who changed which gains.", "green")
        return True

    def start_tuning(self, client: Client | None) -> bool:
        """Tune for this patient: the search runs in the background (the operator's)."""
        try:
            self.state.start_tuning(_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, "Tuning not started", exc)
            return False
        return True

    def apply_tuning(self, client: Client | None) -> bool:
        """Put the proposed gains into the session (the user accepted them)."""
        try:
            self.state.apply_tuning(_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, "Gains not applied", exc)
            return False
        _notify(client, "Tuned gains applied",
                "A session started with them records that they came from tuning.", "green")
        return True

    def discard_tuning(self, client: Client | None) -> None:
        try:
            self.state.discard_tuning(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Not discarded", exc)

    def select_patient(self, client: Client | None, option: str) -> bool:
        """Choose whom the next session is for (the picker)."""
        try:
            self.state.select_patient(option, by=_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, "Patient not chosen", exc)
            return False
        return True

    def add_patient(self, client: Client | None, data: dict[str, Any]) -> list[str]:
        """Add the patient of the New patient dialog; returns its problems (in plain
        words; empty: added and selected)."""
        try:
            patient = self.state.add_patient(data, by=_id(client))
        except InvalidInputError as exc:
            return [patient_problem_text(problem) for problem in exc.problems]
        except SessionStateError as exc:
            return [str(exc)]
        _notify(client, "Patient added", f"{patient.label} is selected", "green")
        return []

    def save_note(self, client: Client | None, run: str, note: str) -> bool:
        """Keep the therapist's note with a listed run."""
        try:
            self.state.set_run_note(run, note, by=_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, "Note not saved", exc)
            return False
        self._runs_dirty = True
        _notify(client, "Note saved", "It is kept with the run and printed in its report.",
                "green")
        return True

    def download_progress_report(self, client: Client | None) -> bool:
        """The selected patient's progress report, as one HTML page."""
        from rehab_app.progress_report import write_progress_report
        from rehab_app.report import self_contained_html

        patient = self.state.desk.patient
        if patient is None:
            _notify(client, "No report", "Choose a patient first.", "yellow")
            return False
        clinic = self.state.desk.clinic
        try:
            path = write_progress_report(clinic, patient.code, clinic.data_dir / "reports")
        except (InvalidInputError, RecordingError, OSError) as exc:
            self._refused(client, "No report", exc)
            return False
        if client is not None:
            client.send_file_download(path.name, self_contained_html(path).encode("utf-8"),
                                      save_immediately=True)
        return True

    def refresh_runs(self, client: Client | None = None) -> None:
        self._runs_dirty = True

    def download_run(self, client: Client | None, run: str, filename: str) -> bool:
        """Send one file of a listed run folder (any tab may)."""
        try:
            content = self.state.run_file(run, filename)
        except InvalidInputError as exc:
            self._refused(client, "Cannot download", exc)
            return False
        if client is not None:
            client.send_file_download(f"{sanitize_name(run, 'run')}-{filename}", content,
                                      save_immediately=True)
        return True

    def download_report(self, client: Client | None, run: str) -> bool:
        """Write the chosen run's report into its folder and send it as one HTML page."""
        try:
            name, content = self.state.run_report(run)
        except (InvalidInputError, SessionStateError, RecordingError) as exc:
            self._refused(client, "No report", exc)
            return False
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)
        return True

    # -- the UI tick --------------------------------------------------------------------------

    def _tick_loop(self, period_s: float) -> None:
        pacer = Pacer(period_s, paced=True)
        ticks = 0
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # the view must survive a bad frame; the run is unaffected
                _log.exception("dashboard UI tick failed")
            # Ticks missed while late are skipped, not caught up: a screen needs the
            # newest frame, once.
            ticks += 1 + pacer.steps_due(ticks + 1)
            pacer.sleep(ticks)

    def tick(self) -> None:
        """Supervise, then bring every tab and the 3D view up to date."""
        with self._tick_lock:
            self.state.supervise()
            frame = self._make_frame()
            self._frame = frame
            self._show_arm(frame)
            with self._views_lock:
                views = list(self.views.values())
            for view in views:
                try:
                    view.show(frame)
                except Exception:  # a tab that just left, say: the others go on
                    _log.exception("updating screen %d failed", view.id)

    def _make_frame(self, runs: bool = False) -> Frame:
        state = self.state
        runner = state.runner
        shown = runner is not None and state.shows_run
        snapshot = runner.snapshot(WINDOW_S) if shown else None
        validation = state.validate()
        locked = state.locked
        latch = state.latch
        desk = state.desk
        for_patient = state.patient_problems()
        by_field, sections = text.field_problems((*validation.problems, *for_patient),
                                                 state.value("controller.name"))
        status = snapshot.status if snapshot is not None else None
        active = status is not None and status.active
        finished = status is not None and status.finished and runner.result is not None
        metrics, loop = self._metrics(snapshot, finished)
        without = state.without_operator_s()
        runs_list = self._read_runs(finished) if not runs else tuple(state.recent_runs())
        return Frame(
            snapshot=snapshot,
            validation=validation,
            locked=locked,
            live_gain_keys=state.live_gain_keys,
            values=state.values(),
            form_revision=state.form_revision,
            edit_revision=state.edit_revision,
            edited_by=state.edited_by,
            shown_revision=state.shown_revision,
            status=(text.status_text(snapshot, validation.valid and not for_patient,
                                     state.pause_requested, latch)
                    if desk.chosen or snapshot is not None or latch is not None
                    else "**Choose a patient** (or the demo) to start"),
            watchdog=text.watchdog_text(without, state.operator_timeout_s()),
            progress=0.0 if snapshot is None else round(100.0 * snapshot.progress, 1),
            progress_text="" if snapshot is None else text.progress_text(snapshot,
                                                                         runner.session),
            start_allowed=(not locked and validation.valid and latch is None and desk.chosen
                           and not for_patient),
            pause_allowed=active and status != Status.STOPPING,
            stop_allowed=active and status != Status.STOPPING,
            pausing=state.pause_requested,
            plots=None if snapshot is None else plot_frame(snapshot.samples,
                                                           snapshot.sample_count,
                                                           state.torque_limit),
            metrics=metrics,
            loop=loop,
            operator=state.operator,
            takeover=state.takeover,
            latch=latch,
            choices=state.session_choices(),
            source=state.source,
            loaded_note=text.loaded_note(state.source, state.unsaved, state.invalid_files),
            session_name=state.session_name,
            field_problems=by_field,
            section_problems=sections,
            protocol_summary=text.protocol_summary(validation.session),
            runs=runs_list,
            patient_options=desk.options(),
            patient_option=desk.selected_option(),
            patient_profile=history.profile_text(desk.choice, desk.patient),
            patient_selected=desk.patient is not None,
            **self._history(),
            **self._tuning(),
        )

    def _tuning(self) -> dict[str, Any]:
        job = self.state.tuning
        if job is None:
            return {"tuning_revision": (0, 0)}
        return {"tuning_revision": (job.serial, job.revision),
                "tuning_running": job.running and not job.finished,
                "tuning_percent": job.percent, "tuning_summary": job.summary(),
                "tuning_figure": job.figure, "tuning_can_apply": job.proposed_gains is not None}

    def _history(self) -> dict[str, Any]:
        """The history table and progress data, computed again only when they change."""
        desk = self.state.desk
        if self._history_cache.get("history_revision") != desk.revision:
            records = desk.history()
            self._history_cache = {
                "history_revision": desk.revision,
                "history_table": history.history_table(records) if desk.patient else "",
                "progress_data": history.progress_data(records, desk.patient),
            }
        return self._history_cache

    def _metrics(self, snapshot, finished: bool) -> tuple[str, str]:
        runner = self.state.runner
        if snapshot is None:
            return "No session yet.", text.loop_text(None)
        if finished:
            metrics = runner.result.metrics
            return text.final_metrics(metrics), text.loop_text(snapshot, metrics)
        now = time.perf_counter()
        if now - self._metrics_t >= METRICS_EVERY_S:
            self._metrics_t = now
            self._metrics_text = text.live_metrics(snapshot)
        return self._metrics_text, text.loop_text(snapshot)

    def _read_runs(self, finished: bool) -> tuple | None:
        finished_now = finished and self._finished_revision != self.state.run_revision
        if finished_now:
            self._finished_revision = self.state.run_revision
        if not (self._runs_dirty or finished_now):
            return None
        self._runs_dirty = False
        return tuple(self.state.recent_runs())

    def _show_arm(self, frame: Frame) -> None:
        snapshot = frame.snapshot
        if not frame.locked and frame.validation.session is not None:
            session = frame.validation.session
            self.arm_view.build(session.subject)
            self._start_posture = np.radians(session.protocol.start_posture_deg.array_deg())
        if snapshot is None or len(snapshot.samples) == 0:
            self.arm_view.show(self._start_posture, self._start_posture)
            return
        last = snapshot.samples[-1]
        # During a safe stop the reference is no longer followed: no ghost.
        self.arm_view.show(LAYOUT.of(last, "q"), LAYOUT.of(last, "q_d"),
                           ghost=LAYOUT.of(last, "mode") != MODE_SAFE_STOP)

    # -- closing ------------------------------------------------------------------------------

    def close(self, reason: str = SHUTDOWN_REASON) -> None:
        """Stop the running session (its record is finished), the UI tick, the server."""
        if self._closed:
            return
        self._closed = True
        self.state.stop_all(reason, SHUTDOWN_WAIT_S)  # the screens show it stopping
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.state.close(reason, SHUTDOWN_WAIT_S)
        self.server.stop()


# -- helpers ---------------------------------------------------------------------------------


def _id(client: Client | None) -> int | None:
    return None if client is None else client.client_id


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
    data_dir: pathlib.Path | str = "clinic",
) -> None:
    """Run the dashboard until Ctrl-C (or SIGTERM, SIGHUP), then stop cleanly.

    Prints the link to open, with its token (the real port: viser moves on if ``port``
    is taken). A non-loopback ``host`` prints a warning: whoever has the link and can
    reach the port drives the arm, over unencrypted HTTP.
    """
    dashboard = Dashboard(host=host, port=port, sessions_dir=sessions_dir, runs_dir=runs_dir,
                          access=access, data_dir=data_dir)
    stop = threading.Event()
    why: list[str] = []
    previous: dict[int, Any] = {}

    def ask_to_stop(signum, frame) -> None:
        if not why:
            why.append(f"the dashboard was stopped ({signal.Signals(signum).name})")
        stop.set()

    if threading.current_thread() is threading.main_thread():
        # Ctrl-C, SIGTERM and SIGHUP only ask the loop below to end, so that shutting down
        # is never cut short half-way (a second Ctrl-C changes nothing). One the tool was
        # started ignoring (nohup: SIGHUP) stays ignored.
        for signum in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if signum is not None and signal.getsignal(signum) is not signal.SIG_IGN:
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
