"""Helpers of the dashboard tests: short sessions, a sessions folder, a fake browser,
polling with a deadline, and Debian's Chromium for Playwright."""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest

from rehab_app.protocols import (
    JointMotion,
    Protocol,
    Session,
    load_session,
    save_session,
)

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
