"""Shared fixtures: the default arm, the shipped sessions, short sessions for fast tests."""

from __future__ import annotations

import concurrent.futures.thread
import pathlib
import signal
import threading

import pytest

from rehab_app.arm import Arm
from rehab_app.protocols import JointMotion, Protocol, Session
from rehab_app.session_files import load_session
from tests.rigs import device_profile

REPO = pathlib.Path(__file__).resolve().parent.parent
SESSIONS = REPO / "sessions"


@pytest.fixture(autouse=True)
def no_thread_left_running():
    """A test that leaves a (non-daemon) thread running fails: Python waits for such a thread
    at exit, so one that never ends would keep the whole test run from finishing. Threads
    of a ``concurrent.futures`` pool (asyncio's executor among them) are let be: the pools'
    own exit handler stops them."""
    before = set(threading.enumerate())
    yield
    pooled = concurrent.futures.thread._threads_queues  # stopped by the pools' exit handler
    left = [t for t in threading.enumerate()
            if t not in before and not t.daemon and t not in pooled]
    for thread in left:
        thread.join(timeout=10)
    running = [t.name for t in left if t.is_alive()]
    assert not running, f"threads still running after the test: {running}"


@pytest.fixture(scope="session")
def arm() -> Arm:
    """The paper's subject in the default exoskeleton."""
    return Arm()


@pytest.fixture(scope="session")
def paper_session() -> Session:
    return load_session(SESSIONS / "paper-reproduction.json")


def short_session(duration_s: float = 3.0, **changes) -> Session:
    """A few seconds of elbow and shoulder motion (fast tests of the loop)."""
    session = Session(
        name="short",
        protocol=Protocol(
            shoulder=JointMotion(range_deg=(0.0, 30.0), period_s=4.0, repetitions=1, ramp_s=1.0),
            elbow=JointMotion(range_deg=(10.0, 50.0), period_s=4.0, repetitions=1, ramp_s=1.0),
            settle_s=0.0,
        ),
        duration_s=duration_s,
    )
    return session.with_changes(**changes) if changes else session


@pytest.fixture
def short() -> Session:
    return short_session()


@pytest.fixture
def rig(tmp_path, monkeypatch):
    """Use a device profile with the given limits for this test: ``rig(tracking_error_deg=45)``."""
    from rehab_app.device import ENV

    def use(**safety) -> pathlib.Path:
        path = device_profile(tmp_path, **safety)
        monkeypatch.setenv(ENV, str(path))
        return path

    return use


def slow_except(fast: set[str], cases: list, ids: list[str]) -> list:
    """``parametrize`` values: the cases named in ``fast`` run by default, the others are
    marked slow (the full run takes them all)."""
    unknown = fast - set(ids)
    assert not unknown, f"no such case: {sorted(unknown)}"
    return [pytest.param(*case, id=i, marks=() if i in fast else pytest.mark.slow)
            for case, i in zip(cases, ids, strict=True)]


def interactive_signals(ignored: tuple[int, ...] = ()):
    """``preexec_fn`` for a child started as from an interactive shell: SIGINT, SIGTERM
    and SIGHUP at their defaults (tests run in the background inherit SIGINT ignored,
    which the tool, like any Unix program, keeps ignoring), except ``ignored``."""
    def preexec() -> None:
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN if s in ignored else signal.SIG_DFL)
    return preexec
