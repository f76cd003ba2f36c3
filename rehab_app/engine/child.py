"""The live session's own process (the child of :mod:`rehab_app.engine.process`): it warms
up, asks for real-time scheduling, waits for one session, runs it paced to the wall
clock with a :class:`rehab_app.engine.runner.SessionRunner` on the device profile's plant
(:func:`rehab_app.drives.runner.device_runner`, as ``rehab-app run`` does), reports, and
exits.

The pipe carries, down: ``("start", session JSON, runs folder, shared memory name)``,
then the commands (``pause``, ``resume``, ``stop``, ``estop``, ``gains``, ``note``); up:
``("ready", scheduling)``, the loop's ``("state", fields of its snapshot)`` every
:data:`STATE_EVERY_S`, then ``("result", result)`` or ``("error", message, result)``.
The samples go through a :class:`rehab_app.engine.ring.SampleRing` in shared memory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from multiprocessing import shared_memory

import numpy as np

from rehab_app.drives.runner import device_runner
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.live import ring_capacity
from rehab_app.engine.ring import SampleRing
from rehab_app.engine.runner import SessionRunner
from rehab_app.session_files import session_from_data

STATE_EVERY_S = 0.05
"""How often the child sends its state up the pipe."""

PARENT_CHECK_EVERY_S = 0.1
"""How often the child checks that the dashboard's process is alive."""

PARENT_GONE_REASON = "the dashboard's process ended: safe stop"


def child_main(conn: multiprocessing.connection.Connection) -> None:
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
        capacity = ring_capacity(session.plant.dt_s)
        size = SampleRing.size_for(capacity, LAYOUT.width)
        ring = SampleRing(capacity, LAYOUT.width,
                          np.ndarray((size,), dtype=np.float64, buffer=shm.buf))
        with contextlib.ExitStack() as on_device:  # the plant closed at the end
            try:  # the device profile's plant (drives join their bus when the run starts)
                runner = on_device.enter_context(device_runner(
                    session, runs_dir=runs_dir, keep_samples=False, ring=ring,
                    record_info={"scheduling": scheduling}))
            except Exception as exc:  # a bug: nothing has moved, the dashboard is told
                with contextlib.suppress(OSError):
                    conn.send(("error", f"{type(exc).__name__}: {exc}", None))
                return
            _run(conn, runner)
        del ring, runner
    finally:
        shm.close()


def _run(conn: multiprocessing.connection.Connection, runner: SessionRunner) -> None:
    """Run the session paced, with the pipe's link, and report its result."""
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
            conn.send(("error", f"{type(exc).__name__}: {exc}", runner.result))
        return
    link.stop()
    link.send_state()
    with contextlib.suppress(OSError):
        conn.send(("result", result))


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
        state = {f.name: getattr(snapshot, f.name) for f in dataclasses.fields(snapshot)
                 if f.name != "samples"}  # the values as they are (pickled down the pipe)
        with contextlib.suppress(OSError, EOFError):
            self.conn.send(("state", state))

