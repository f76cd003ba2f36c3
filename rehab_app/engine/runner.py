"""The runner: one loop for a session (a batch of one arm) or a population (many), for
headless runs, tests, sweeps and the live dashboard.

:class:`Runner` owns the plant of a batch (:class:`rehab_app.engine.plant.SimulatedArms`
by default) and the records of its arms, and runs the fixed-step loop in chunks of
steps: between two chunks it applies the commands that arrived (``pause``, ``resume``,
``stop``, ``emergency_stop``, ``update_gains``, from any thread), hands the chunk's sample
rows to each arm's run folder, to the results and to the live ring, and notes what
happened (events: commands, faults, warnings, ends). Each arm ends on its own, at rest:
when its protocol completes, or its safe stop (after a Stop, an emergency stop, a fault or
a duration shorter than the protocol) has brought it to rest. The loop ends when all have.

Headless, the chunks are as long as the flush interval and the loop never waits. Paced
(live, and any run of a ``realtime_critical`` plant), it follows the wall clock through
:class:`rehab_app.timing.Pacer`: the steps due since the last wake-up are run at once,
so simulated time keeps up with wall time.

**Pause** holds the arm where it is: protocol time slows smoothly to a stop (and back on
resume) while the controller keeps running, so the reference stays continuous.
**Stop**, **emergency stop** and any fault hand over to the supervisor's safe stop, then
end the arm as ``stopped`` or ``fault`` with the reason.
"""

from __future__ import annotations

import contextlib
import pathlib
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rehab_app.arm import Arm
from rehab_app.controllers import Gains, gains_of
from rehab_app.engine import commands, live
from rehab_app.engine.arms import ArmBook
from rehab_app.engine.arms import record_incomplete as record_incomplete
from rehab_app.engine.commands import Command, Kind
from rehab_app.engine.kernels import batch as codes
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.plant import MAX_CHUNK, Plant, SimulatedArms
from rehab_app.engine.results import SessionResult, Snapshot, Status
from rehab_app.engine.ring import SampleRing
from rehab_app.errors import InvalidInputError, SessionStateError
from rehab_app.protocols import Session
from rehab_app.recording import FLUSH_EVERY_S
from rehab_app.session_checks import check_session
from rehab_app.timing import Pacer

BRING_TO_REST_LIMIT_S = 60.0
"""After an error, the safe stop gets this much simulated time at most (its own limit is
less); an arm still running then is ended as a fault."""


class Runner:
    """Runs a batch of sessions (see the module docstring).

    Args:
        sessions: The sessions, one per arm (validated again here; one step for all).
        runs_dir: Where each arm's run folder is created; ``None`` records nothing.
        keep_samples: Keep every sample in memory for the results (headless analysis).
        plant: Replace the simulated arms (a real device would plug in here).
        arms: The arms to use (built from the sessions' subjects if not given).
        ring: Keep a live ring of arm 0's samples (for :meth:`snapshot`).
        record_info: More fields for every arm's ``metrics.json`` (how it was run).
    """

    def __init__(
        self,
        sessions: Sequence[Session],
        runs_dir: pathlib.Path | str | None = None,
        keep_samples: bool = False,
        plant: Plant | None = None,
        arms: Sequence[Arm] | None = None,
        ring: SampleRing | bool = False,
        record_info: dict[str, Any] | None = None,
    ) -> None:
        for session in sessions:
            check_session(session)
        self.sessions = tuple(sessions)
        self.plant: Plant = plant if plant is not None else SimulatedArms(self.sessions, arms)
        self.dt_s = self.plant.dt_s
        self.runs_dir = pathlib.Path(runs_dir) if runs_dir is not None else None
        self.keep_samples = keep_samples
        self.flush_rows = max(1, min(round(FLUSH_EVERY_S / self.dt_s), MAX_CHUNK))
        self._arms = [ArmBook(i, s, self.dt_s) for i, s in enumerate(self.sessions)]
        self._block = np.zeros((MAX_CHUNK, len(self.sessions), LAYOUT.width))
        if ring is True:
            ring = SampleRing(live.ring_capacity(self.dt_s), LAYOUT.width)
        self.ring: SampleRing | None = ring if isinstance(ring, SampleRing) else None
        self.record_info = dict(record_info or {})
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._hooks: list[tuple[int, Callable[[], None]]] = []
        self._lock = threading.Lock()
        self._started = False
        self._done = threading.Event()
        self.pacer = Pacer(self.dt_s, paced=False)
        self._k = 0  # steps of the batch
        self._wall_start = 0.0
        self._wall_s = 0.0
        self._lag = live.LagWatch(self._arms[0].limits, self.plant.realtime_critical)

    # -- commands (any thread) ----------------------------------------------------------------

    def pause(self, arm: int = 0, source: str = "") -> None:
        self._commands.put(Command(Kind.PAUSE, arm, source=source))

    def resume(self, arm: int = 0, source: str = "") -> None:
        self._commands.put(Command(Kind.RESUME, arm, source=source))

    def stop(self, reason: str = "stopped by the user", arm: int | None = None,
             source: str = "") -> None:
        """Safe stop, then end as ``stopped`` (every arm if ``arm`` is None)."""
        for i in self._targets(arm):
            self._commands.put(Command(Kind.STOP, i, reason, source))

    def emergency_stop(self, reason: str = "emergency stop", arm: int | None = None,
                       source: str = "") -> None:
        """Safe stop at once (shortest deceleration); always accepted."""
        for i in self._targets(arm):
            self._commands.put(Command(Kind.ESTOP, i, reason, source))

    def note(self, kind: str, detail: str, arm: int | None = None, source: str = "") -> None:
        """An event for the record that changes nothing in the loop (who started a
        session, who took control), timed by the step it is read at."""
        for i in self._targets(arm):
            self._commands.put(Command(Kind.NOTE, i, (kind, detail), source))

    def fault(self, reason: str, arm: int | None = None) -> None:
        """A fault found outside the step: emergency safe stop, then end as ``fault``."""
        for i in self._targets(arm):
            self._commands.put(Command(Kind.FAULT, i, reason))

    def update_gains(self, gains: Gains, arm: int = 0, source: str = "") -> None:
        """New gains for an arm's running controller, applied between two steps."""
        expected = gains_of(self.sessions[arm].controller)
        if not isinstance(gains, expected):
            raise InvalidInputError.single(
                "gains", type(gains).__name__, f"must be {expected.__name__} for this controller"
            )
        self._commands.put(Command(Kind.GAINS, arm, gains, source))

    def call_at(self, step: int, action: Callable[[], None]) -> None:
        """Call ``action`` in the loop's thread before batch step ``step`` runs (tests and
        scripted sessions: a command at an exact step)."""
        self._hooks.append((step, action))
        self._hooks.sort(key=lambda hook: hook[0])

    def _targets(self, arm: int | None) -> range:
        return range(len(self._arms)) if arm is None else range(arm, arm + 1)

    # -- state (any thread) -------------------------------------------------------------------

    def status(self, arm: int = 0) -> Status:
        return Status.of(self.plant.data["status"][arm])

    def reason(self, arm: int = 0) -> str | None:
        return self._arms[arm].reason

    def arm_state(self, arm: int = 0) -> np.void:
        """The live state record of an arm (:data:`rehab_app.engine.kernels.batch.ARM_STATE`):
        the controller's estimates, the supervisor's counters… Read it between steps
        (from :meth:`call_at`, or once the run has ended)."""
        return self.plant.data[arm]

    @property
    def results(self) -> list[SessionResult | None]:
        return [a.result for a in self._arms]

    @property
    def finished(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the run has ended; whether it has."""
        return self._done.wait(timeout)

    # -- running ------------------------------------------------------------------------------

    def run(self, progress: Callable[[float, float], None] | None = None,
            paced: bool = False, between: Callable[[], None] | None = None,
            ) -> list[SessionResult]:
        """Run every arm to its end in this thread; headless (as fast as possible) or
        ``paced`` to the wall clock — always for a ``realtime_critical`` plant (a device
        cannot run faster than real time). ``progress(t, total)`` is called about once a
        simulated second with arm 0's protocol time; ``between()`` after every chunk
        of steps (a live process reads its commands there)."""
        with self._lock:
            if self._started:
                raise SessionStateError("this runner has already run")
            self._started = True
        self.pacer = Pacer(self.dt_s, paced=paced or self.plant.realtime_critical)
        try:
            self._begin()
        except BaseException as exc:  # nothing has moved yet; the reason says why
            self._end_all(Status.FAULT, f"the session could not start: {exc}".rstrip(": "))
            self._finish()
            raise
        try:
            self._loop(progress, between)
        except KeyboardInterrupt:  # Ctrl-C in the caller's thread: like Stop, then re-raise
            self.stop("interrupted (Ctrl-C)")
            self._bring_to_rest()
            raise
        except BaseException as exc:  # a bug: the arms are brought to rest first
            self.fault(f"internal error: {type(exc).__name__}: {exc}")
            self._bring_to_rest()
            raise
        finally:
            self._finish()
        return [a.result for a in self._arms]  # type: ignore[misc]

    def _bring_to_rest(self) -> None:
        """After an error in the loop: run the steps (the compiled safe stop) until every
        arm has ended, with nothing else that could fail again — no commands, hooks or
        callbacks; the rows still go to the records if they can."""
        for _ in range(int(BRING_TO_REST_LIMIT_S / self.dt_s / MAX_CHUNK) + 1):
            if not self._any_running():
                return
            self._drain_commands()
            for arm in self._arms:
                arm.chunk_start = int(self.plant.data["k"][arm.index])
            try:
                self._k += self.plant.advance(MAX_CHUNK, self._block)
            except BaseException:  # the plant itself fails: nothing more can be done here
                self._end_all(Status.FAULT, "internal error: the arm could not be brought to "
                              "rest (the plant failed)")
                return
            for bookkeeping in (self._collect, self._notice):
                with contextlib.suppress(Exception):  # the record suffers, not the arm
                    bookkeeping()
            if self.pacer.paced:
                try:
                    self.pacer.sleep(self._k)
                except Exception:  # keep to about real time without it
                    time.sleep(MAX_CHUNK * self.dt_s)

    def _begin(self) -> None:
        self.plant.reset()
        if self.runs_dir is not None:
            for arm in self._arms:
                arm.open_record(self.runs_dir, self.flush_rows)
        self._wall_start = time.perf_counter()
        self.pacer.start()

    def _loop(self, progress: Callable[[float, float], None] | None,
              between: Callable[[], None] | None) -> None:
        dt, data = self.dt_s, self.plant.data
        last_progress = 0.0
        while self._any_running():
            self._run_hooks()
            self._drain_commands()
            due = self.pacer.steps_due(self._k) if self.pacer.paced else self.flush_rows
            if self._hooks:
                due = min(due, self._hooks[0][0] - self._k)
            if due > 0:
                for arm in self._arms:
                    arm.chunk_start = int(data["k"][arm.index])
                steps = self.plant.advance(min(due, MAX_CHUNK), self._block)
                self._k += steps
                self._collect()
                self._notice()
            if between is not None:
                between()
            if self.pacer.paced and self._any_running():  # after the end, lag means nothing
                self._check_lag()
                self.pacer.sleep(self._k)
            if progress is not None and self._k * dt - last_progress >= 1.0:
                last_progress = self._k * dt
                progress(float(data["tau_steps"][0]) * dt, self._arms[0].session.run_duration_s)
        if progress is not None:
            total = self._arms[0].session.run_duration_s
            progress(min(float(data["tau_steps"][0]) * dt, total), total)

    def _any_running(self) -> bool:
        return bool((self.plant.data["status"] < codes.COMPLETED).any())

    def _run_hooks(self) -> None:
        while self._hooks and self._hooks[0][0] <= self._k:
            _, action = self._hooks.pop(0)
            action()

    def _drain_commands(self) -> None:
        data, model = self.plant.data, self.plant.model
        while not self._commands.empty():  # the loop is the only reader
            command = self._commands.get_nowait()
            commands.apply(command, self._arms[command.arm], data, model)

    # -- after each chunk ---------------------------------------------------------------------

    def _collect(self) -> None:
        """Hand the rows of the steps run since the last call to records and results."""
        k = self.plant.data["k"]
        for arm in self._arms:
            rows = arm.new_rows(self._block, int(k[arm.index]))
            if rows is None:
                continue
            failed = arm.hand_on(rows, self.keep_samples)
            if failed is not None:  # keep controlling, stop safely
                self.fault(failed, arm.index)
            if self.ring is not None and arm.index == 0:
                live.feed_ring(self.ring, rows, self.dt_s)

    def _notice(self) -> None:
        """Faults and stops that started, and arms that ended, in the last chunk."""
        data = self.plant.data
        for arm in self._arms:
            arm.notice(data["fault"][arm.index], data["supervisor"][arm.index])
            if arm.result is None and Status.of(data["status"][arm.index]).finished:
                self._finish_arm(arm)

    def _check_lag(self) -> None:
        found = self._lag.check(self.pacer.record_lag(self._k))
        if found is None:
            return
        kind, message = found
        if kind == "fault":
            self.fault(message)
        else:
            for arm in self._arms:
                arm.warn(self._k * self.dt_s, message)

    # -- ending -------------------------------------------------------------------------------

    def _end_all(self, status: Status, reason: str) -> None:
        """End every arm that has not ended, at once, with ``status`` and ``reason``."""
        data = self.plant.data
        for arm in self._arms:
            if arm.result is None:
                data["status"][arm.index] = list(Status).index(status)
                arm.reason = reason
                if arm.stopped_at_s is None:
                    arm.stopped_at_s = int(data["k"][arm.index]) * self.dt_s

    def _finish(self) -> None:
        self._wall_s = time.perf_counter() - self._wall_start
        try:
            self._collect()
        finally:
            for arm in self._arms:
                if arm.result is None:
                    self._finish_arm(arm)
            self._done.set()

    def _finish_arm(self, arm: ArmBook) -> None:
        data = self.plant.data
        i = arm.index
        status = Status.of(data["status"][i])
        wall = self._wall_s or (time.perf_counter() - self._wall_start)
        if arm.reason is None and status in (Status.FAULT, Status.STOPPED):
            with contextlib.suppress(Exception):  # it may be what failed
                self._notice()
            arm.reason = arm.reason or arm.stop_reason or "(the reason was not recorded)"
        more = {"lag": self.pacer.lag_stats()} if self.pacer.paced else {}
        more.update(self.plant.record_fields())  # the bus's timing over a device's drives
        arm.finish(status, int(data["k"][i]), wall, data["metrics"][i],
                   {**more, **self.record_info}, self.keep_samples)

    # -- reading (any thread) -----------------------------------------------------------------

    def snapshot(self, window_s: float = 10.0, arm: int = 0) -> Snapshot:
        """The latest samples of arm 0 (``window_s`` at 100 Hz) and the state of ``arm``."""
        elapsed = self.pacer.elapsed_s() if not self._done.is_set() else self._wall_s
        return live.snapshot(self._arms[arm], self.plant.data[arm], self.ring, window_s,
                             elapsed, self.pacer.recent_max_lag_s())


class SessionRunner(Runner):
    """A :class:`Runner` of one session (the batch of one arm), with its result."""

    def __init__(self, session: Session, runs_dir: pathlib.Path | str | None = "runs",
                 keep_samples: bool = True, plant: Plant | None = None,
                 arm: Arm | None = None, ring: SampleRing | bool = False,
                 record_info: dict[str, Any] | None = None) -> None:
        super().__init__([session], runs_dir=runs_dir, keep_samples=keep_samples, plant=plant,
                         arms=None if arm is None else [arm], ring=ring, record_info=record_info)
        self.session = session
        self.duration_s = session.run_duration_s

    def run(self, progress: Callable[[float, float], None] | None = None,  # type: ignore[override]
            paced: bool = False, between: Callable[[], None] | None = None) -> SessionResult:
        return super().run(progress, paced, between)[0]

    @property
    def result(self) -> SessionResult | None:
        return self.results[0]

    @property
    def run_dir(self) -> pathlib.Path | None:
        return self._arms[0].run_dir


def run_session(session: Session, runs_dir: pathlib.Path | str | None = "runs",
                progress: Callable[[float, float], None] | None = None,
                keep_samples: bool = True) -> SessionResult:
    """Run ``session`` headless and return its result (the run folder is in ``run_dir``)."""
    return SessionRunner(session, runs_dir=runs_dir, keep_samples=keep_samples).run(progress)
