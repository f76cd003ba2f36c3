"""A CAN bus between processes on this machine: a hub on the loopback interface.

:class:`CanHub` is a small server speaking the ASCII protocol of socketcand
(linux-can/socketcand) in its raw mode, the protocol python-can's ``socketcand``
interface speaks: on connection it says ``< hi >``; the client opens a bus
(``< open NAME >`` → ``< ok >``) and asks for raw mode (``< rawmode >`` → ``< ok >``);
then a client's ``< send ID LEN B0 B1 … >`` reaches every *other* client on the same bus
name as ``< frame ID SECONDS.MICROS HEX >``. Like a CAN bus, every node sees every
other node's frames in the order each sent them, and a node that leaves (or stops
reading) does not hold the others up: a client that no longer reads loses its own
frames once :data:`BACKLOG_BYTES` are waiting for it, the others go on.

The hub binds only a loopback address (127.0.0.0/8, ::1): frames never leave the
machine. :func:`open_bus` joins it with :class:`HubBus`, a python-can bus of the same
protocol that, unlike python-can's own ``socketcand`` client (which joins it too),
reports the hub going away (:class:`can.CanOperationError`: bus-off to the master).
"""

from __future__ import annotations

import contextlib
import ipaddress
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

import can

from rehab_app.drives.config import DEFAULT_PORT
from rehab_app.errors import InvalidInputError, RehabError

DEFAULT_CHANNEL = "rehab0"
"""The bus name clients open."""
BACKLOG_BYTES = 1 << 20
"""Frames waiting for one client beyond this are dropped for it (it stopped reading)."""
JOIN_GRACE_S = 0.5
"""A client that has just entered raw mode gets frames once it has sent one (or an
``< echo >``, as :class:`HubBus` does before it returns), or after this long:
python-can's stock client reads its ``< ok >`` with one ``recv`` and refuses anything
that arrives with it."""


def loopback_host(host: str, option: str = "--host") -> str:
    """``host`` if it is a loopback address (``localhost`` resolves to one), else one
    :class:`InvalidInputError` naming ``option``: the bus never leaves this machine."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
        addresses = {str(info[4][0]) for info in infos}
    except (OSError, UnicodeError):
        addresses = set()
    if not addresses or not all(ipaddress.ip_address(a.split("%")[0]).is_loopback
                                for a in addresses):
        raise InvalidInputError.single(option, host, "a loopback address (127.0.0.1, ::1 or "
                                       "localhost): the CAN hub never leaves this machine")
    return sorted(addresses)[0]


@dataclass(eq=False)
class _Client:
    sock: socket.socket
    inbox: bytearray = field(default_factory=bytearray)
    outbox: bytearray = field(default_factory=bytearray)
    channel: str | None = None
    raw: bool = False
    joined_at: float = 0.0
    ready: bool = False
    dropped: int = 0

    def receives(self, now: float) -> bool:
        return self.raw and (self.ready or now - self.joined_at >= JOIN_GRACE_S)


class CanHub:
    """The bus (see the module docstring): ``with CanHub(port=0) as hub: hub.port``.

    Args:
        host: A loopback address to bind.
        port: Its TCP port (0: any free one, see :attr:`port`).
        fields: Where host and port came from, for messages: ``--`` (``--host``,
            ``--port``) or ``plant.bus.`` (the device profile's).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 fields: str = "--") -> None:
        if not 0 <= port <= 65535:
            raise InvalidInputError.single(f"{fields}port", port, "a TCP port in [0, 65535]")
        address = loopback_host(host, f"{fields}host")
        family = socket.AF_INET6 if ":" in address else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((address, port))
        except OSError as exc:
            self._listener.close()
            raise InvalidInputError.single(f"{fields}port", port, f"a free port on {address} "
                                           f"({exc.strerror})") from None
        self._listener.listen(16)
        self._listener.setblocking(False)
        self.host, self.port = self._listener.getsockname()[:2]
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._clients: dict[socket.socket, _Client] = {}
        self._wake_r, self._wake_w = socket.socketpair()
        self._selector.register(self._wake_r, selectors.EVENT_READ)
        self._closing = False
        self._thread: threading.Thread | None = None
        self._dirty: set[_Client] = set()  # clients with frames to send this round

    # -- running ------------------------------------------------------------------------------

    def start(self) -> CanHub:
        """Serve in a background thread (daemon) until :meth:`close`."""
        self._thread = threading.Thread(target=self.serve_forever, name="can-hub", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`close`."""
        while not self._closing:
            for key, events in self._selector.select(timeout=0.1):
                sock = key.fileobj
                if sock is self._listener:
                    self._accept()
                elif sock is self._wake_r:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                elif (client := self._clients.get(sock)) is not None:  # type: ignore[call-overload]
                    if events & selectors.EVENT_WRITE:
                        self._flush(client)
                    if events & selectors.EVENT_READ and client.sock in self._clients:
                        self._read(client)
            for client in self._dirty:  # one send per client per round, not per frame
                if client.sock in self._clients:
                    self._flush(client)
            self._dirty.clear()
        for client in list(self._clients.values()):
            self._drop(client)
        self._selector.close()
        self._listener.close()
        self._wake_r.close()
        self._wake_w.close()

    def close(self) -> None:
        """Stop serving and disconnect every client."""
        self._closing = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> CanHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the protocol ---------------------------------------------------------------------------

    def _accept(self) -> None:
        try:
            sock, _ = self._listener.accept()
        except OSError:  # the client left before being accepted
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock)
        self._clients[sock] = client
        self._selector.register(sock, selectors.EVENT_READ)
        self._queue(client, b"< hi >")

    def _read(self, client: _Client) -> None:
        try:
            chunk = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(client)
            return
        client.inbox += chunk
        while True:
            start, end = client.inbox.find(b"<"), client.inbox.find(b">")
            if end < 0:
                if len(client.inbox) > 4096:  # garbage without an end: forget it
                    client.inbox.clear()
                return
            message = bytes(client.inbox[start + 1 if 0 <= start < end else 0:end])
            del client.inbox[:end + 1]
            self._handle(client, message.decode("ascii", "replace").split())

    def _handle(self, client: _Client, words: list[str]) -> None:
        if not words:
            return
        command = words[0]
        if command == "open" and len(words) == 2 and client.channel is None:
            client.channel = words[1]
            self._queue(client, b"< ok >")
        elif command == "rawmode" and client.channel is not None:
            client.raw = True
            client.joined_at = time.monotonic()
            self._queue(client, b"< ok >")
        elif command == "echo":  # in raw mode: the client is past its handshake
            client.ready = client.raw
            self._queue(client, b"< echo >")
        elif command == "send" and client.raw:
            self._forward(client, words[1:])
        else:
            self._queue(client, b"< error unknown command >")

    def _forward(self, sender: _Client, words: list[str]) -> None:
        """``< send ID LEN B… >`` → ``< frame ID SECONDS HEX >`` to every other client."""
        try:
            can_id, length = int(words[0], 16), int(words[1], 16)
            data = bytes(int(b, 16) for b in words[2:2 + length])
        except (IndexError, ValueError):
            return
        if len(data) != length or length > 8:
            return
        sender.ready = True
        now = time.time()
        ident = f"{can_id & 0x1FFFFFFF:08X}" if len(words[0]) > 3 else f"{can_id & 0x7FF:03X}"
        frame = f"< frame {ident} {now:.6f} {data.hex().upper()} >".encode("ascii")
        monotonic = time.monotonic()
        for client in list(self._clients.values()):
            if (client is not sender and client.channel == sender.channel
                    and client.receives(monotonic)):
                self._queue(client, frame)

    # -- sockets --------------------------------------------------------------------------------

    def _queue(self, client: _Client, message: bytes) -> None:
        if len(client.outbox) + len(message) > BACKLOG_BYTES:
            client.dropped += 1  # it no longer reads: like a receiver's overrun
            return
        client.outbox += message
        self._dirty.add(client)

    def _flush(self, client: _Client) -> None:
        try:
            sent = client.sock.send(client.outbox)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self._drop(client)
            return
        del client.outbox[:sent]
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.outbox else 0)
        self._selector.modify(client.sock, events)

    def _drop(self, client: _Client) -> None:
        if self._clients.pop(client.sock, None) is None:
            return
        with contextlib.suppress(KeyError, ValueError):
            self._selector.unregister(client.sock)
        client.sock.close()


class HubBus(can.BusABC):
    """A python-can bus on a :class:`CanHub` (socketcand's raw mode; see the module
    docstring). Thread-safe sends (the heartbeat producer sends from its own thread)."""

    def __init__(self, channel: str = DEFAULT_CHANNEL, host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, connect_timeout_s: float = 5.0,
                 **kwargs: object) -> None:
        address = loopback_host(host)
        self._sock = socket.create_connection((address, port), timeout=connect_timeout_s)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buffer = bytearray()
        self._send_lock = threading.Lock()
        try:
            self._expect(b"hi")
            self._sock.sendall(f"< open {channel} >".encode("ascii"))
            self._expect(b"ok")
            self._sock.sendall(b"< rawmode >")
            self._expect(b"ok")
            self._sock.sendall(b"< echo >")  # from its answer on, every frame reaches us
            self._expect(b"echo")
        except (OSError, can.CanError):
            self._sock.close()
            raise
        self._sock.settimeout(None)
        self.channel_info = f"CAN hub {channel}@{address}:{port}"
        super().__init__(channel=channel, **kwargs)  # type: ignore[arg-type]

    def _expect(self, word: bytes) -> None:
        message = self._next_message(block=True)
        if message != word:
            raise can.CanInitializationError(f"the CAN hub said {message!r}, expected {word!r}")

    def _next_message(self, block: bool) -> bytes | None:
        """The next ``< … >`` message's inside, reading the socket if ``block``."""
        while True:
            end = self._buffer.find(b">")
            if end >= 0:
                start = self._buffer.find(b"<")
                inside = bytes(self._buffer[start + 1:end]).strip() if 0 <= start < end else b""
                del self._buffer[:end + 1]
                return inside
            if not block:
                return None
            chunk = self._sock.recv(65536)
            if not chunk:
                raise can.CanOperationError("the CAN hub closed the connection")
            self._buffer += chunk

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            message = self._next_message(block=False)
            while message is not None:
                frame = _parse_frame(message)
                if frame is not None:
                    return frame, False
                message = self._next_message(block=False)
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            self._sock.settimeout(left)
            try:
                chunk = self._sock.recv(65536)
            except TimeoutError:
                return None, False
            except OSError as exc:
                raise can.CanOperationError(f"the CAN hub connection failed: {exc}") from exc
            finally:
                with contextlib.suppress(OSError):
                    self._sock.settimeout(None)
            if not chunk:
                raise can.CanOperationError("the CAN hub closed the connection")
            self._buffer += chunk

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_frames([(msg.arbitration_id, bytes(msg.data[:msg.dlc]))],
                         extended=msg.is_extended_id)

    def send_frames(self, frames: list[tuple[int, bytes]], extended: bool = False) -> None:
        """Send ``(can_id, data)`` frames in order, in one write (the frames a drive
        answers a SYNC with)."""
        text = "".join(
            f"< send {f'{i & 0x1FFFFFFF:08X}' if extended else f'{i & 0x7FF:03X}'} "
            f"{len(data):X} {' '.join(f'{b:X}' for b in data)} >" for i, data in frames)
        try:
            with self._send_lock:
                self._sock.sendall(text.encode("ascii"))
        except OSError as exc:
            raise can.CanOperationError(f"the CAN hub connection failed: {exc}") from exc

    def shutdown(self) -> None:
        super().shutdown()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()


def _parse_frame(message: bytes) -> can.Message | None:
    """``frame ID SECONDS HEX`` → a received message (anything else: None)."""
    words = message.split()
    if len(words) < 3 or words[0] != b"frame":
        return None
    try:
        can_id, stamp = int(words[1], 16), float(words[2])
        data = bytes.fromhex(words[3].decode("ascii")) if len(words) > 3 else b""
    except ValueError:
        return None
    return can.Message(timestamp=stamp, arbitration_id=can_id, data=data,
                       is_extended_id=len(words[1]) != 3, is_rx=True)


def open_bus(port: int = DEFAULT_PORT, host: str = "127.0.0.1",
             channel: str = DEFAULT_CHANNEL, fields: str = "--") -> HubBus:
    """Join the hub at ``host:port`` (a :class:`HubBus`); no hub there is one
    :class:`RehabError` saying so."""
    loopback_host(host, f"{fields}host")
    try:
        return HubBus(channel=channel, host=host, port=port)
    except (OSError, can.CanError) as exc:
        raise RehabError(f"no CAN hub answers at {host}:{port} ({fields}port): "
                         f"{getattr(exc, 'strerror', None) or exc}; start one (rehab-app "
                         "drive-sim serves one)") from None


def main(args: list[str]) -> int:
    """``python -m rehab_app.drives.bus [PORT]``: serve a hub until interrupted."""
    hub = CanHub(port=int(args[0]) if args else DEFAULT_PORT)
    print(f"CAN hub on {hub.host}:{hub.port}", flush=True)
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
