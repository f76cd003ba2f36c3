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
- the child asks for real-time scheduling (:func:`request_realtime_scheduling`), so that
  busy browsers on the same machine do not make it wait for a core; the record says
  what it got.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import multiprocessing
import multiprocessing.connection
import os
import pathlib
import signal
import sys
import threading
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.ring import SampleRing
from rehab_app.engine.runner import (
    RING_DECIMATION,
    RING_SECONDS,
    SessionResult,
    SessionRunner,
    Snapshot,
    Status,
)
from rehab_app.errors import SessionStateError
from rehab_app.protocols import Session, session_from_data, session_to_json_data
from rehab_app.trajectory import repetition

STATE_EVERY_S = 0.05
"""How often the child sends its state up the pipe."""

PARENT_CHECK_EVERY_S = 0.1
"""How often the child checks that the dashboard's process is alive."""

PARENT_GONE_REASON = "the dashboard's process ended: safe stop"

FIRST_STATE_TIMEOUT_S = 10.0
"""How long Start waits for the session's first report (a warm process: milliseconds)."""

START_TIMEOUT_S = 120.0
"""How long a session waits for its process to be ready (the first start after an
install compiles the kernels)."""


def _ring_capacity(dt_s: float) -> int:
    return int(RING_SECONDS / (dt_s * RING_DECIMATION)) * 2


# -- the child -------------------------------------------------------------------------------


def _child_main(conn: multiprocessing.connection.Connection) -> None:
    """The child process: warm up, wait for one session, run it paced, report, exit.

    Ctrl-C in a terminal reaches every process of the group: the child ignores it, and
    stops when the dashboard says so or when the dashboard is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    _warm_up()
    scheduling = request_realtime_scheduling()
    try:
        conn.send(("ready", scheduling))
        message = conn.recv()
    except (EOFError, OSError):  # the dashboard went away before a session started
        return
    if message[0] != "start":
        return
    _, session_json, runs_dir, ring_name = message
    session = session_from_data(json.loads(session_json))
    shm = shared_memory.SharedMemory(name=ring_name)
    try:
        capacity = _ring_capacity(session.plant.dt_s)
        size = SampleRing.size_for(capacity, LAYOUT.width)
        ring = SampleRing(capacity, LAYOUT.width,
                          np.ndarray((size,), dtype=np.float64, buffer=shm.buf))
        runner = SessionRunner(session, runs_dir=runs_dir, keep_samples=False, ring=ring,
                               record_info={"scheduling": scheduling})
        link = _ChildLink(conn, runner)
        for signum in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if signum is not None:  # ended like Stop: the safe stop, then the record
                signal.signal(signum, _stop_on_signal(runner))
        # Everything allocated so far (the libraries, the kernels) is kept for good: a
        # full collection during the session then never walks it (tens of milliseconds).
        gc.collect()
        gc.freeze()
        sys.setswitchinterval(0.0005)  # the reporter thread hands the interpreter back fast
        link.start()
        try:
            result = runner.run(paced=True, between=link.between)
        except BaseException as exc:  # the record says it; the dashboard is told
            link.stop()
            link.send_state()
            with contextlib.suppress(OSError):
                conn.send(("error", f"{type(exc).__name__}: {exc}", _result_of(runner)))
            return
        link.stop()
        link.send_state()
        with contextlib.suppress(OSError):
            conn.send(("result", result))
        del ring, runner, link
    finally:
        shm.close()


def _stop_on_signal(runner: SessionRunner):
    def handler(signum: int, frame: object) -> None:
        runner.stop(f"the session's process was ended ({signal.Signals(signum).name})",
                    source="signal")
    return handler


REALTIME_PRIORITY = 10
"""``SCHED_FIFO`` priority the live loop asks for (1–99; modest: above every ordinary
process, below the kernel's own real-time threads)."""

NICE_FALLBACK = -10


def request_realtime_scheduling() -> str:
    """Ask the operating system to run this process before ordinary ones, and say what
    it got.

    The loop sleeps most of each millisecond; what delays it is waiting for a core while
    other processes (browsers rendering the page in software, above all) use them all.
    ``SCHED_FIFO`` removes that wait where the OS allows it (root, ``CAP_SYS_NICE``, or an
    ``rtprio`` limit); Linux still keeps 5 % of every second for ordinary processes
    (``sched_rt_runtime_us``), so a loop that could not keep up would not lock the
    machine. Otherwise a raised priority (nice −10) if allowed, else the normal one.
    ``REHAB_APP_REALTIME=0`` in the environment asks for nothing.
    """
    if os.environ.get("REHAB_APP_REALTIME", "1") == "0":
        return "normal (REHAB_APP_REALTIME=0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        return f"real-time (SCHED_FIFO, priority {REALTIME_PRIORITY})"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, NICE_FALLBACK)
        return f"raised priority (nice {NICE_FALLBACK}; real-time scheduling not permitted)"
    except (AttributeError, PermissionError, OSError):
        return "normal (raising the priority is not permitted)"


def _result_of(runner) -> SessionResult | None:
    return runner.result


def _warm_up() -> None:
    """Load every kernel (from the disk cache; compiled on the first run after an install)
    by running a small session headless, recorded, for longer than one chunk of steps (so
    that every entry point of the step has been called once)."""
    import tempfile

    from rehab_app.protocols import paper_reproduction

    with tempfile.TemporaryDirectory(prefix="rehab-warm-up-") as folder:
        SessionRunner(paper_reproduction().with_changes(duration_s=0.6), runs_dir=folder,
                      keep_samples=False, ring=True).run()


class _ChildLink:
    """The child's end of the pipe.

    The loop calls :meth:`between` after every chunk: it only polls for commands, which
    never waits. The state goes up the pipe from a reporter thread: when the dashboard
    reads late and the pipe is full, only that thread waits, never the loop. The reporter
    also watches the dashboard's process.
    """

    def __init__(self, conn: multiprocessing.connection.Connection, runner) -> None:
        self.conn = conn
        self.runner = runner
        self.parent = multiprocessing.parent_process()
        self._parent_gone = threading.Event()
        self._done = threading.Event()
        self._reporter = threading.Thread(target=self._report, name="rehab-live-reporter",
                                          daemon=True)

    def start(self) -> None:
        self._reporter.start()

    def stop(self) -> None:
        self._done.set()
        self._reporter.join(timeout=5.0)

    def between(self) -> None:
        try:
            while self.conn.poll():
                self._apply(self.conn.recv())
        except (EOFError, OSError):  # the pipe is gone with the dashboard
            self._lost_parent()

    def _lost_parent(self) -> None:
        if not self._parent_gone.is_set():
            self._parent_gone.set()
            self.runner.stop(PARENT_GONE_REASON, source="watchdog")

    def _report(self) -> None:
        next_check = 0.0
        while not self._done.wait(STATE_EVERY_S):
            now = time.perf_counter()
            if now >= next_check:
                next_check = now + PARENT_CHECK_EVERY_S
                if self.parent is not None and not self.parent.is_alive():
                    self._lost_parent()
            if not self._parent_gone.is_set():
                self.send_state()

    def _apply(self, message: tuple) -> None:
        command, *args = message
        runner = self.runner
        if command == "pause":
            runner.pause(source=args[0])
        elif command == "resume":
            runner.resume(source=args[0])
        elif command == "stop":
            runner.stop(args[0], source=args[1])
        elif command == "estop":
            runner.emergency_stop(args[0], source=args[1])
        elif command == "gains":
            runner.update_gains(args[0], source=args[1])
        elif command == "note":
            runner.note(args[0], args[1], source=args[2])

    def send_state(self) -> None:
        snapshot = self.runner.snapshot(window_s=0.0)
        state = dataclasses.asdict(snapshot)
        state.pop("samples")
        with contextlib.suppress(OSError, EOFError):
            self.conn.send(("state", state))


# -- the dashboard's side --------------------------------------------------------------------


class _Child:
    """A started child process and the dashboard's end of its pipe."""

    def __init__(self, context) -> None:
        self.conn, child_conn = context.Pipe()
        self.process = context.Process(target=_child_main, args=(child_conn,),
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

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()
        self.process.join(timeout=2.0)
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
        capacity = _ring_capacity(dt)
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
            "sample_count": 0, "metrics": {}, "lag_s": 0.0, "steps_per_s": 0.0,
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
            warm.close()
        if self._last is not None and self._last.result is not None:
            self._last.close()
