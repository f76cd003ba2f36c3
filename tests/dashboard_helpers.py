"""Helpers of the dashboard tests: short sessions, a sessions folder, a fake browser,
polling with a deadline, browser tabs over a raw websocket (:class:`Tab`, the fixture
:func:`two_tabs`), and Debian's Chromium for Playwright."""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
import shutil
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from rehab_app.dashboard.desk import DEMO
from rehab_app.protocols import JointMotion, Protocol, Session
from rehab_app.session_files import load_session, save_session

REPO = pathlib.Path(__file__).resolve().parent.parent
SESSIONS = REPO / "sessions"
ARTIFACTS = REPO / "test-artifacts"
CHROMIUM = pathlib.Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
QUICK = "quick-elbow"
"""A session file of a few seconds, added to the test sessions folder."""


def quick_session(period_s: float = 4.0, name: str = QUICK) -> Session:
    """Gentle elbow flexion, one short repetition (≈ 5 s live)."""
    base = load_session(SESSIONS / "gentle-elbow.json")
    protocol = Protocol(
        elbow=JointMotion(range_deg=(20.0, 60.0), period_s=period_s, repetitions=1, ramp_s=1.0),
        settle_s=0.5,
    )
    return base.model_copy(update={"name": name, "protocol": protocol})


def long_session(name: str = "long-elbow") -> Session:
    """Slow elbow motion lasting a few minutes: tests stop it."""
    base = load_session(SESSIONS / "gentle-elbow.json")
    protocol = Protocol(
        elbow=JointMotion(range_deg=(20.0, 90.0), period_s=10.0, repetitions=20, ramp_s=2.0),
    )
    return base.model_copy(update={"name": name, "protocol": protocol})


def sessions_folder(root: pathlib.Path) -> pathlib.Path:
    """A copy of the shipped sessions plus the quick one."""
    folder = root / "sessions"
    folder.mkdir()
    for path in SESSIONS.glob("*.json"):
        shutil.copy(path, folder / path.name)
    save_session(quick_session(), folder)
    return folder


@dataclasses.dataclass
class FakeClient:
    """Records what the dashboard sends one browser (notifications, downloads)."""

    client_id: int
    notifications: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    downloads: list[tuple[str, bytes]] = dataclasses.field(default_factory=list)
    gui: Any = None

    def add_notification(self, title: str, body: str, **kwargs: Any) -> None:
        self.notifications.append((title, body))

    def send_file_download(self, filename: str, content: bytes, **kwargs: Any) -> None:
        self.downloads.append((filename, content))

    @property
    def titles(self) -> list[str]:
        return [title for title, _ in self.notifications]


def wait_until(predicate: Callable[[], Any], timeout_s: float = 30.0,
               what: str = "condition") -> Any:
    """Poll ``predicate`` until it returns something truthy (raises after the deadline)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.02)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a listening TCP socket on ``port`` (from /proc/net/tcp{,6})."""
    found = set()
    for name, width in (("tcp", 8), ("tcp6", 32)):
        path = pathlib.Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, state = fields[1], fields[3]
            address, port_hex = local.split(":")
            if state == "0A" and int(port_hex, 16) == port:  # 0A: LISTEN
                found.add(_decode_address(address, width))
    return found


def _decode_address(hex_address: str, width: int) -> str:
    raw = bytes.fromhex(hex_address)
    if width == 8:
        return socket.inet_ntop(socket.AF_INET, raw[::-1])
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
    return socket.inet_ntop(socket.AF_INET6, words)


def non_loopback_address() -> str | None:
    """An IPv4 address of this machine that is not loopback, if it has one."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent for UDP connect
            address = s.getsockname()[0]
    except OSError:
        return None
    return None if address.startswith("127.") else address


def require_chromium() -> None:
    if not CHROMIUM.exists():
        pytest.skip(
            "Debian's Chromium is not installed: `sudo apt-get install chromium` "
            "(the browser tests drive /usr/bin/chromium with Playwright; never run "
            "`playwright install`)"
        )


# -- browser tabs over a raw websocket ------------------------------------------------------------


CONNECT_TIMEOUT_S = 90.0
"""How long a tab may take to be connected and get its view (a small, shared machine)."""


@dataclasses.dataclass
class Modal:
    """A dialog a tab was sent: its title, its text and its buttons (label: uuid)."""

    uuid: str
    title: str
    markdown: list[str] = dataclasses.field(default_factory=list)
    buttons: dict[str, str] = dataclasses.field(default_factory=dict)
    closed: bool = False

    @property
    def text(self) -> str:
        return "\n".join(self.markdown)


_UNSEEN = object()
MODAL_SETTLE_S = 0.2


def decode_frame(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one websocket frame of viser's server (see
    ``viser.infra._infra._message_producer``: sizes, zstd-compressed msgpack, then raw
    binary buffers, which are left out here)."""
    import msgspec
    import zstandard

    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                    max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def uuid_of(handle: Any) -> str:
    """The uuid viser's client knows a GUI element by."""
    return handle._impl.uuid  # viser's handles do not expose it publicly


class Tab:
    """One browser tab of ``dashboard``, as viser sees it: a real websocket client, with the
    dashboard's token, that sends the camera message (viser counts it as connected only
    then) and reads every message in a background thread until it is closed, as a
    browser does, so that the server never blocks on it.

    ``client_id`` and ``handle`` (the ``viser.ClientHandle``) are the server's. What the
    dashboard sends the tab is recorded: ``notifications`` and ``downloads`` (from the
    handle's ``add_notification`` and ``send_file_download``, which still send them) and
    every message that came over the wire (``messages``; dialogs: :meth:`modals`). The
    tab can click and type as a browser would (:meth:`click`, :meth:`enter`).

    Tabs must be opened one after the other (the new client id is the one that appears).
    The tab is ready once its view has been shown (unless ``wait_for_view`` is false:
    then once viser counts it as connected).

    Once its view is there, the tab sends the page's heartbeat, as the page's script does
    (:mod:`rehab_app.dashboard.heartbeat`), until it is closed or :meth:`go_silent` (a
    frozen page: the socket stays open); ``heartbeat=False``: it never sends one.
    """

    def __init__(self, dashboard: Any, timeout_s: float = CONNECT_TIMEOUT_S,
                 wait_for_view: bool = True, heartbeat: bool = True) -> None:
        import msgspec
        import viser
        from websockets.sync.client import connect

        from rehab_app.bench.ws_clients import CAMERA_MESSAGE

        self.dashboard = dashboard
        self.messages: list[dict[str, Any]] = []
        self.notifications: list[tuple[str, str]] = []
        self.downloads: list[tuple[str, bytes]] = []
        self.errors: list[BaseException] = []
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._closed = False
        self._syncs = 0
        self._silent = threading.Event()
        self._heart: threading.Thread | None = None
        self.beats = 0
        """Heartbeats sent so far."""
        before = set(dashboard.server.get_clients())
        token = dashboard.access.token
        query = f"?token={token}" if token is not None else ""
        self._ws = connect(f"ws://127.0.0.1:{dashboard.port}/{query}",
                           subprotocols=[f"viser-v{viser.__version__}"],
                           open_timeout=timeout_s, max_size=None, compression=None)
        self._reader = threading.Thread(target=self._read, name="test-tab", daemon=True)
        self._reader.start()
        self._encode = msgspec.msgpack.encode
        self._ws.send(self._encode(CAMERA_MESSAGE))
        new = wait_until(lambda: set(dashboard.server.get_clients()) - before, timeout_s,
                         what="the tab to be connected")
        if len(new) != 1:
            raise AssertionError(f"several clients connected at once: {sorted(new)}")
        (self.client_id,) = new
        self.handle = dashboard.server.get_clients()[self.client_id]
        self._record(self.handle)
        if not wait_for_view:
            return
        view = wait_until(lambda: dashboard.views.get(self.client_id), timeout_s,
                          what=f"the view of tab {self.client_id}")
        # The view is listed before it is first shown: once it says who operates, that
        # first show is under way, and settling waits for it.
        wait_until(lambda: view.safety.role.content, timeout_s, what="the view to be shown")
        dashboard.settle()
        if heartbeat:
            self._heart = threading.Thread(target=self._beat, args=(uuid_of(view.heartbeat),),
                                           name="test-tab-heartbeat", daemon=True)
            self._heart.start()

    def _beat(self, uuid: str) -> None:
        from websockets.exceptions import ConnectionClosed

        from rehab_app.dashboard.heartbeat import HEARTBEAT_PERIOD_S

        while not self._silent.is_set():
            self.beats += 1
            try:
                self.send({"type": "GuiUpdateMessage", "uuid": uuid,
                           "updates": {"value": str(self.beats)}})
            except ConnectionClosed:
                return
            self._silent.wait(HEARTBEAT_PERIOD_S)

    def go_silent(self) -> None:
        """Stop sending heartbeats, the socket left open (a frozen or suspended page)."""
        self._silent.set()
        if self._heart is not None:
            self._heart.join(timeout=30.0)

    def _record(self, handle: Any) -> None:
        notify, download = handle.add_notification, handle.send_file_download

        def add_notification(title: str, body: str, **kwargs: Any) -> Any:
            with self._lock:
                self.notifications.append((title, body))
            return notify(title, body, **kwargs)

        def send_file_download(filename: str, content: bytes, **kwargs: Any) -> None:
            with self._lock:
                self.downloads.append((filename, content))
            download(filename, content, **kwargs)

        handle.add_notification = add_notification
        handle.send_file_download = send_file_download

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while True:
            try:
                frame = self._ws.recv()
            except ConnectionClosed:
                return
            except Exception as exc:  # kept for the test to see
                self.errors.append(exc)
                return
            try:
                messages = decode_frame(frame) if isinstance(frame, bytes) else []
            except Exception as exc:  # keep reading: never block the server
                self.errors.append(exc)
                continue
            with self._lock:
                self.messages.extend(messages)

    # -- what the tab was sent ------------------------------------------------------------

    @property
    def view(self) -> Any:
        """The dashboard's view of this tab (:class:`rehab_app.dashboard.view.ClientView`)."""
        return self.dashboard.view_of(self.client_id)

    @property
    def titles(self) -> list[str]:
        """Titles of the notifications this tab was sent."""
        with self._lock:
            return [title for title, _ in self.notifications]

    def received(self, kind: str) -> list[dict[str, Any]]:
        """The messages of type ``kind`` (viser's message class name) received so far."""
        with self._lock:
            return [m for m in self.messages if m.get("type") == kind]

    def modals(self, include_closed: bool = False) -> list[Modal]:
        """The dialogs this tab was sent (open ones only, unless ``include_closed``)."""
        found: dict[str, Modal] = {}
        with self._lock:
            messages = list(self.messages)
        for m in messages:
            kind = m.get("type")
            if kind == "GuiModalMessage":
                found[m["uuid"]] = Modal(m["uuid"], m["title"])
            elif kind == "GuiCloseModalMessage" and m["uuid"] in found:
                found[m["uuid"]].closed = True
            elif m.get("container_uuid") in found:
                modal = found[m["container_uuid"]]
                if kind == "GuiMarkdownMessage":
                    modal.markdown.append(m["props"]["_markdown"])
                elif kind == "GuiButtonMessage":
                    modal.buttons[m["props"]["label"]] = m["uuid"]
        return [m for m in found.values() if include_closed or not m.closed]

    def wait_for_modal(self, title: str, timeout_s: float = 30.0) -> Modal:
        """The open dialog titled ``title``, once it has come whole (waits for it). Its text
        and buttons are messages of their own, which can come in later frames than the
        dialog: it is whole once it has a button (every dialog ends with its buttons) and
        nothing has been added to it for :data:`MODAL_SETTLE_S`."""
        seen: list[tuple[Modal | None, float]] = [(None, 0.0)]

        def find() -> Modal | None:
            modal = next((m for m in self.modals() if m.title == title), None)
            last, since = seen[0]
            if modal != last:
                seen[0] = (modal, time.monotonic())
                return None
            settled = time.monotonic() - since >= MODAL_SETTLE_S
            return modal if modal is not None and modal.buttons and settled else None

        return wait_until(find, timeout_s, what=f"the dialog {title!r} on tab {self.client_id}")

    def prop(self, handle: Any, name: str) -> Any:
        """Property ``name`` of a GUI element as this tab's browser has it: from the
        message that created it and every update since (``_UNSEEN`` if none says)."""
        uuid = uuid_of(handle)
        value: Any = _UNSEEN
        with self._lock:
            messages = list(self.messages)
        for m in messages:
            if m.get("uuid") != uuid:
                continue
            if m.get("type") == "GuiUpdateMessage":
                value = m["updates"].get(name, value)
            elif isinstance(m.get("props"), dict):
                value = m["props"].get(name, m.get(name, value))
        return value

    def wait_for_prop(self, handle: Any, name: str, value: Any,
                      timeout_s: float = 30.0) -> None:
        """Wait until this tab's browser has been told ``handle.name == value``."""
        wait_until(lambda: self.prop(handle, name) == value, timeout_s,
                   what=f"{name} = {value!r} on tab {self.client_id}")

    def sync(self, timeout_s: float = 30.0) -> None:
        """Wait until everything sent to this tab so far has arrived (a hidden element
        is sent, and waited for: a connection delivers in order)."""
        self._syncs += 1
        marker = f"sync {self._syncs} of tab {self.client_id}"
        element = self.handle.gui.add_markdown(marker, visible=False)
        try:
            wait_until(lambda: any(m.get("props", {}).get("_markdown") == marker
                                   for m in self.received("GuiMarkdownMessage")),
                       timeout_s, what=f"tab {self.client_id} to catch up")
        finally:
            element.remove()

    @property
    def open_dialogs(self) -> int:
        """How many dialogs the server holds open for this tab (no waiting for the wire)."""
        return len(self.handle.gui._modal_handle_from_uuid)  # viser has no public list

    # -- what the tab does ----------------------------------------------------------------

    def send(self, message: dict[str, Any]) -> None:
        with self._send_lock:
            self._ws.send(self._encode(message))

    def click(self, button: Any) -> None:
        """Click a button (a handle of this tab's GUI, or a uuid from :meth:`modals`)."""
        uuid = button if isinstance(button, str) else uuid_of(button)
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})

    def enter(self, handle: Any, value: Any) -> None:
        """Enter ``value`` in an input of this tab's GUI, as its browser would send it."""
        self.send({"type": "GuiUpdateMessage", "uuid": uuid_of(handle),
                   "updates": {"value": value}})

    def close(self, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        """Close the tab and wait until the dashboard has dropped its view."""
        if self._closed:
            return
        self._closed = True
        self.go_silent()
        self._ws.close()
        self._reader.join(timeout=timeout_s)
        if self.dashboard.closed:
            return  # its server is gone: nothing drops views any more
        wait_until(lambda: self.client_id not in self.dashboard.views, timeout_s,
                   what=f"the dashboard to drop tab {self.client_id}")


@contextlib.contextmanager
def dashboard_with_tabs(root: pathlib.Path, tabs: int = 2, dashboard_type: Any = None,
                        **kwargs: Any) -> Iterator[tuple[Any, ...]]:
    """A dashboard (port 0, no UI tick: call ``dashboard.tick()``, a sessions folder from
    :func:`sessions_folder`, runs under ``root``) and ``tabs`` tabs connected to it in
    order: the first operates, the others view. Yields ``(dashboard, *tabs)``.
    ``dashboard_type``: a subclass of ``Dashboard`` to make instead."""
    from rehab_app.dashboard import Dashboard

    options = {"port": 0, "sessions_dir": sessions_folder(root), "runs_dir": root / "runs",
               "tick_hz": 0, **kwargs}
    dashboard = (dashboard_type or Dashboard)(**options, patient=DEMO)
    opened: list[Tab] = []
    problem: Exception | None = None
    try:
        for _ in range(tabs):
            opened.append(Tab(dashboard))
        yield (dashboard, *opened)
    finally:
        for tab in opened:
            try:
                tab.close(timeout_s=30.0)
            except Exception as exc:  # the dashboard is closed anyway; said below
                problem = problem or exc
        dashboard.close()
    if problem is not None:  # a tab the dashboard did not let go of
        raise problem


@pytest.fixture
def two_tabs(tmp_path) -> Iterator[tuple[Any, Tab, Tab]]:
    """A dashboard with two tabs connected: ``(dashboard, operator, viewer)``."""
    with dashboard_with_tabs(tmp_path) as opened:
        yield opened
