"""The dashboard server: viser, a view per browser tab, the UI tick, and ``serve``.

Threads:

- the live session runs in its own process (1 kHz, paced to the wall clock), started by
  :meth:`DashboardState.start` (:mod:`rehab_app.engine.process`); a thread here reads its
  state as it comes up the pipe;
- viser's thread pool, where GUI callbacks run: they only give commands
  (:mod:`rehab_app.dashboard.commands`) to the state (which starts or commands the
  runner) and send notifications or downloads to the tab that asked;
- the **UI tick** (:data:`TICK_HZ`): reads ``runner.snapshot()`` and the state, computes
  one :class:`~rehab_app.dashboard.frame.Frame` and has every tab's view show it; it also
  runs the state's supervision (requests for control, the operator watchdog). It is the
  only thread that updates the GUI and the 3D scene; plots are sent only when there are
  new samples, the arm is posed by setting two frame rotations, text only when it changed.

Each tab has its own GUI (:mod:`rehab_app.dashboard.view`), built when it connects; the
3D scene is shared. The page itself is viser's, with the additions of
:mod:`rehab_app.dashboard.page`, behind the access control of
:mod:`rehab_app.dashboard.access`."""

from __future__ import annotations

import contextlib
import io
import logging
import pathlib
import signal
import socket
import sys
import threading
from typing import Any

import numpy as np
import viser

from rehab_app.dashboard import page
from rehab_app.dashboard.access import Access, Gate, guarded, is_loopback, new_token
from rehab_app.dashboard.commands import Commands
from rehab_app.dashboard.frame import Frame, Frames
from rehab_app.dashboard.scene import ArmView, light_scene
from rehab_app.dashboard.state import DashboardState
from rehab_app.dashboard.view import ClientView
from rehab_app.engine.layout import LAYOUT, MODE_SAFE_STOP
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session
from rehab_app.subject import Subject
from rehab_app.timing import Pacer

TICK_HZ = 30.0
"""Rate of the UI tick (plots, arm, status), Hz."""

SHUTDOWN_WAIT_S = 15.0
"""How long closing waits for the running session's safe stop and record, s."""

SHUTDOWN_REASON = "the dashboard was shut down"

_log = logging.getLogger(__name__)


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


class Dashboard(Commands):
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
        super().__init__(DashboardState(sessions_dir, runs_dir, session, data_dir=data_dir,
                                        patient=patient))
        self.state.warm()
        self.host = host
        self.gate = Gate(self.access)
        self.views: dict[int, ClientView] = {}
        self._gone: set[int] = set()
        """Tabs that left before their view was listed."""
        self._views_lock = threading.Lock()
        self._tick_lock = threading.Lock()
        self.frames = Frames(self.state)
        self._frame: Frame | None = None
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
        server.on_client_connect(self.tab_connected)
        server.on_client_disconnect(self.tab_disconnected)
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

    def tab_connected(self, client: viser.ClientHandle) -> None:
        """A tab connected: build its view (viser calls this, in its thread pool)."""
        # viser runs both callbacks in its thread pool: a tab may leave (a reload, a lost
        # network) before or while its view is built, and must then leave nothing behind.
        client_id = client.client_id
        with self._views_lock:
            if client_id in self._gone:
                self._gone.discard(client_id)
                return
        self.state.connect(client_id)
        frame = self._frame or self.frames.make()
        view = self.make_view(client, frame)
        with self._views_lock:
            gone = client_id in self._gone
            self._gone.discard(client_id)
            if not gone:
                self.views[client_id] = view
        if gone:
            self.state.disconnect(client_id)
            return
        with self._tick_lock:
            view.show(self.frames.make(runs=True))
        # The page can send its first heartbeat only once it has its screen, which may
        # have taken a while to build: its grace counts from now.
        self.state.heartbeat(client_id)

    def tab_disconnected(self, client: viser.ClientHandle) -> None:
        """A tab left: drop its view (viser calls this, in its thread pool)."""
        with self._views_lock:
            if self.views.pop(client.client_id, None) is None:
                self._gone.add(client.client_id)  # its view is not built yet
        self.state.disconnect(client.client_id)

    def make_view(self, client: viser.ClientHandle, frame: Frame) -> ClientView:
        """The view of a tab that just connected, showing ``frame`` (a subclass may build
        it otherwise: tests hold it back to see a tab leave meanwhile)."""
        return ClientView(self, client, frame)

    def view_of(self, client_id: int) -> ClientView:
        """The view of a connected tab (tests and tools)."""
        with self._views_lock:
            return self.views[client_id]

    @property
    def frame(self) -> Frame | None:
        """The frame the last tick showed every tab (tests and tools)."""
        return self._frame

    def settle(self) -> None:
        """Wait until what is being shown is shown: a tick, or a new tab's first frame
        (both hold the tick lock). A tab listed in :attr:`views` whose role is already
        set may still be being shown for the first time (tests)."""
        with self._tick_lock:
            pass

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
            frame = self.frames.make()
            self._frame = frame
            self._show_arm(frame)
            with self._views_lock:
                views = list(self.views.values())
            for view in views:
                try:
                    view.show(frame)
                except Exception:  # a tab that just left, say: the others go on
                    _log.exception("updating screen %d failed", view.id)

    def runs_changed(self) -> None:
        self.frames.runs_changed()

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

    @property
    def closed(self) -> bool:
        """:meth:`close` was called (the server is stopped or stopping)."""
        return self._closed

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
