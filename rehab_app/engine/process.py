"""The live session in its own process.

The dashboard's process renders the page, serves websockets and may block, stall or be
starved by the browsers; none of that may delay the 1 kHz loop. So a live session runs in
a child process (``multiprocessing``, spawned), paced to the wall clock by the same
:class:`rehab_app.engine.runner.SessionRunner` as a headless run:

- commands (pause, resume, stop, emergency stop, gains) go down a pipe and are applied
  between two wake-ups of the loop (within a millisecond);
- the loop's state (status, reason, times, metrics, lag, warnings) comes back up the
  pipe several times a second, and the sample rows through a :class:`SampleRing` in
  shared memory that the dashboard reads without waiting for the child;
- if the dashboard's process dies, the child notices within a tenth of a second, stops
  the session safely (the supervisor's safe stop) and finishes its record;
- the child runs one session and exits; :class:`LiveSessions` keeps the next one warm
  (imported, kernels loaded) so that Start does not wait for Python to start;
- the child asks for real-time scheduling
  (:func:`rehab_app.engine.child.request_realtime_scheduling`), so that busy browsers on
  the same machine do not make it wait for a core; the record says what it got.

This module is the dashboard's side; :mod:`rehab_app.engine.child` is the child's.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import pathlib
import threading
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from rehab_app.engine.child import PARENT_GONE_REASON as PARENT_GONE_REASON
from rehab_app.engine.child import child_main
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.live import RING_DECIMATION, ring_capacity
from rehab_app.engine.results import SessionResult, Snapshot, Status
from rehab_app.engine.ring import SampleRing
from rehab_app.errors import SessionStateError
from rehab_app.metrics import Metrics
from rehab_app.protocols import Session
from rehab_app.session_files import session_to_json_data
from rehab_app.trajectory import repetition

FIRST_STATE_TIMEOUT_S = 10.0
"""How long Start waits for the session's first report (a warm process: milliseconds)."""

START_TIMEOUT_S = 120.0
"""How long a session waits for its process to be ready (the first start after an
install compiles the kernels)."""


class _Child:
    """A started child process and the dashboard's end of its pipe."""

    def __init__(self, context) -> None:
        self.conn, child_conn = context.Pipe()
        self.process = context.Process(target=child_main, args=(child_conn,),
                                       name="rehab-live-session", daemon=True)
        self.process.start()
        child_conn.close()
        self.ready = False
        self.scheduling = ""

    def wait_ready(self, timeout: float) -> bool:
        if not self.ready and self.conn.poll(timeout):
            try:
                message = self.conn.recv()
            except (EOFError, OSError):
                return False
            self.ready = message[0] == "ready"
            self.scheduling = message[1]
        return self.ready

    def close(self, grace_s: float = 2.0) -> None:
        """Close the pipe, give the process ``grace_s`` to end, then SIGTERM it (a session's
        process stops as on Stop; before a session starts, SIGTERM just ends it)."""
        with contextlib.suppress(OSError):
            self.conn.close()
        self.process.join(timeout=grace_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=2.0)


class LiveSession:
    """A session running live in its own process (see the module docstring); the same
    commands and reading as a :class:`rehab_app.engine.runner.SessionRunner`."""

    def __init__(self, session: Session, runs_dir: pathlib.Path | str, child: _Child) -> None:
        self.session = session
        self.duration_s = session.run_duration_s
        self._child = child
        dt = session.plant.dt_s
        capacity = ring_capacity(dt)
        size = SampleRing.size_for(capacity, LAYOUT.width)
        self._shm = shared_memory.SharedMemory(create=True, size=size * 8)
        buffer = np.ndarray((size,), dtype=np.float64, buffer=self._shm.buf)
        buffer[:] = 0.0
        self.ring = SampleRing(capacity, LAYOUT.width, buffer)
        self._ring_lock = threading.Lock()  # the ring's memory is released by close()
        self._released: tuple[np.ndarray, int] | None = None
        self._lock = threading.Lock()
        self._state: dict[str, Any] = {
            "status": Status.RUNNING, "reason": None, "t_s": 0.0, "protocol_t_s": 0.0,
            "duration_s": self.duration_s, "repetition": repetition(session.protocol, 0.0),
            "sample_count": 0, "metrics": Metrics(), "lag_s": 0.0, "steps_per_s": 0.0,
            "warnings": (), "run_dir": None,
        }
        self._result: SessionResult | None = None
        self._done = threading.Event()
        self._reported = threading.Event()
        self._reader = threading.Thread(target=self._read, name="rehab-live-reader",
                                        daemon=True)
        self.scheduling = ""
        if not child.wait_ready(START_TIMEOUT_S):
            self._fail("the session's process did not start")
            return
        self.scheduling = child.scheduling
        """How the operating system schedules the loop's process (real-time or not)."""
        child.conn.send(("start", json.dumps(session_to_json_data(session)), str(runs_dir),
                         self._shm.name))
        self._reader.start()
        # The first state says the session runs, and where it is recorded.
        self._reported.wait(FIRST_STATE_TIMEOUT_S)

    # -- commands -----------------------------------------------------------------------------

    def _send(self, *message: Any) -> None:
        if self._done.is_set():
            return
        with self._lock, contextlib.suppress(OSError):
            self._child.conn.send(message)

    def pause(self, source: str = "") -> None:
        self._send("pause", source)

    def resume(self, source: str = "") -> None:
        self._send("resume", source)

    def stop(self, reason: str = "stopped by the user", source: str = "") -> None:
        self._send("stop", reason, source)

    def emergency_stop(self, reason: str = "emergency stop", source: str = "") -> None:
        self._send("estop", reason, source)

    def update_gains(self, gains, source: str = "") -> None:
        self._send("gains", gains, source)

    def note(self, kind: str, detail: str, source: str = "") -> None:
        """An event for the record (see :meth:`rehab_app.engine.runner.Runner.note`)."""
        self._send("note", kind, detail, source)

    # -- reading ------------------------------------------------------------------------------

    @property
    def status(self) -> Status:
        return Status(self._state["status"])

    @property
    def reason(self) -> str | None:
        return self._state["reason"]

    @property
    def result(self) -> SessionResult | None:
        return self._result

    @property
    def run_dir(self) -> pathlib.Path | None:
        return self._state["run_dir"]

    @property
    def pid(self) -> int | None:
        """The id of the session's process (SIGTERM or SIGHUP to it end the session like
        Stop: the safe stop, then the record)."""
        return self._child.process.pid

    def wait(self, timeout: float | None = None) -> SessionResult | None:
        """Block until the session has ended (or ``timeout``) and return its result."""
        self._done.wait(timeout)
        return self._result

    def snapshot(self, window_s: float = 10.0) -> Snapshot:
        """The state and the newest ``window_s`` of samples (after :meth:`close`, the
        samples the ring held then)."""
        state = dict(self._state)
        n = int(window_s / (self.session.plant.dt_s * RING_DECIMATION))
        with self._ring_lock:
            if self._released is not None:
                rows, count = self._released
                samples = rows[-n:] if n > 0 else rows[:0]
            else:
                samples = self.ring.latest(n) if n > 0 else np.empty((0, LAYOUT.width))
                count = self.ring.count
        state["sample_count"] = count
        state["status"] = Status(state["status"])
        return Snapshot(samples=samples, **state)

    def _read(self) -> None:
        conn = self._child.conn
        try:
            while True:
                kind, *payload = conn.recv()
                if kind == "state":
                    self._state = payload[0]
                    self._reported.set()
                elif kind == "result":
                    self._finish(payload[0])
                    return
                elif kind == "error":
                    message, result = payload
                    if result is not None:
                        self._finish(result)
                    else:
                        self._fail(f"internal error in the session's process: {message}")
                    return
        except (EOFError, OSError):
            code = self._child.process.exitcode
            self._fail(f"the session's process ended unexpectedly (exit code {code})")

    def _finish(self, result: SessionResult) -> None:
        self._result = result
        state = dict(self._state)
        state.update(status=result.status, reason=result.reason, run_dir=result.run_dir)
        self._state = state
        self._close()

    def _fail(self, reason: str) -> None:
        state = dict(self._state)
        state.update(status=Status.FAULT, reason=reason)
        self._state = state
        self._close()

    def _close(self) -> None:
        self._reported.set()
        self._done.set()
        self._child.close()
        # The ring stays readable for the last plots; its memory is released on close().

    def close(self) -> None:
        """Release the shared memory (after the session has ended); what the ring holds
        is kept, for the last plots."""
        if not self._done.is_set():
            raise SessionStateError("the live session is still running")
        with self._ring_lock:
            if self._released is not None:
                return
            self._released = (self.ring.latest(), self.ring.count)
            with contextlib.suppress(FileNotFoundError):
                self._shm.close()
                self._shm.unlink()


class LiveSessions:
    """Starts live sessions, keeping the next process warm (see the module docstring)."""

    def __init__(self) -> None:
        self._context = multiprocessing.get_context("spawn")
        self._warm: _Child | None = None
        self._lock = threading.Lock()
        self._last: LiveSession | None = None
        self._closed = False

    def warm(self) -> None:
        """Start the next session's process now (it imports and loads in the background)."""
        with self._lock:
            if self._warm is None and not self._closed:
                self._warm = _Child(self._context)

    def start(self, session: Session, runs_dir: pathlib.Path | str) -> LiveSession:
        """Start ``session`` live, recorded in ``runs_dir``."""
        with self._lock:
            if self._closed:
                raise SessionStateError("the live sessions are closed")
            child = self._warm if self._warm is not None else _Child(self._context)
            self._warm = None
        previous, self._last = self._last, None
        if previous is not None and previous.result is not None:
            previous.close()
        live = LiveSession(session, runs_dir, child)
        self._last = live
        self.warm()
        return live

    def close(self) -> None:
        """Stop the warm process (a running session must have been stopped first)."""
        with self._lock:
            self._closed = True
            warm, self._warm = self._warm, None
        if warm is not None:
            # No session started in it: nothing to finish, and it may still be importing,
            # which would take a second to notice the closed pipe. Numba writes its cache
            # files whole (a temporary file, then a rename): ending a compilation loses nothing.
            warm.close(grace_s=0.0)
        if self._last is not None and self._last.result is not None:
            self._last.close()
