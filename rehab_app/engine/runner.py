"""The runner: one loop for a session (a batch of one arm) or a population (many), for
headless runs, tests, sweeps and the live dashboard.

:class:`Runner` owns the plant of a batch (:class:`rehab_app.engine.plant.SimulatedArms`
by default) and the records of its arms, and runs the fixed-step loop in chunks of
steps: between two chunks it applies the commands that arrived (``pause``, ``resume``,
``stop``, ``emergency_stop``, ``update_gains``, from any thread), hands the chunk's sample
rows to each arm's run folder, to the results and to the live ring, and notes what
happened (events: commands, faults, warnings, ends). Each arm ends on its own: when its
protocol completes, or its safe stop (after a Stop, an emergency stop or a fault) has
brought it to rest. The loop ends when every arm has.

Headless, the chunks are as long as the flush interval and the loop never waits. Paced
(live), it follows the wall clock through :class:`rehab_app.timing.Pacer`: the steps due
since the last wake-up are run at once, so simulated time keeps up with wall time.

**Pause** holds the arm where it is: protocol time slows smoothly to a stop (and back on
resume) while the controller keeps running, so the reference stays continuous.
**Stop**, **emergency stop** and any fault hand over to the supervisor's safe stop, then
end the arm as ``stopped`` or ``fault`` with the reason.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import errno
import pathlib
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rehab_app.arm import Arm
from rehab_app.controllers import CONFIGS, Gains
from rehab_app.device import limits_of
from rehab_app.engine.kernels import safety as fault_codes
from rehab_app.engine.kernels import step as sk
from rehab_app.engine.layout import LAYOUT, T
from rehab_app.engine.model import controller_gains, first_cycle_s
from rehab_app.engine.plant import MAX_CHUNK, Plant, SimulatedArms
from rehab_app.engine.ring import SampleRing
from rehab_app.errors import InvalidInputError, SessionStateError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session, check_session, session_to_json_data
from rehab_app.recording import (
    FLUSH_EVERY_S,
    RunRecorder,
    metrics_summary,
    new_run_dir,
)
from rehab_app.safety import fault_message
from rehab_app.timing import Pacer
from rehab_app.trajectory import repetition

RING_DECIMATION = 10
"""Every 10th step (100 Hz at 1 kHz) goes to the live ring."""

RING_SECONDS = 30.0
"""History the live ring keeps."""

BRING_TO_REST_LIMIT_S = 60.0
"""After an error, the safe stop gets this much simulated time at most (its own limit is
less); an arm still running then is ended as a fault."""


_ENDING_A_STOP = frozenset({fault_codes.NOT_AT_REST, fault_codes.SIMULATION_UNSTABLE})
"""Faults that can end a safe stop already under way."""


def record_incomplete(exc: Exception) -> str:
    """The reason of a record that could not be written."""
    if isinstance(exc, OSError):
        if exc.errno == errno.ENOSPC:
            return "record incomplete: disk full"
        return f"record incomplete: {exc.strerror or exc}"
    return f"record incomplete: internal error: {type(exc).__name__}: {exc}"


class Status(enum.StrEnum):
    """An arm's status (the kernel's codes, in the same order)."""

    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPING = "stopping"  # safe stop under way
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAULT = "fault"

    @property
    def finished(self) -> bool:
        return self in (Status.COMPLETED, Status.STOPPED, Status.FAULT)

    @property
    def active(self) -> bool:
        return self in (Status.RUNNING, Status.PAUSED, Status.STOPPING)

    @classmethod
    def of(cls, code: int) -> Status:
        return _STATUSES[int(code)]


_STATUSES = tuple(Status)
assert [s.name for s in _STATUSES] == ["IDLE", "RUNNING", "PAUSED", "STOPPING", "COMPLETED",
                                       "STOPPED", "FAULT"]
assert tuple(range(7)) == (sk.IDLE, sk.RUNNING, sk.PAUSED, sk.STOPPING, sk.COMPLETED, sk.STOPPED,
        sk.FAULT)


@dataclasses.dataclass(frozen=True)
class Event:
    """Something that happened during a session, for the record.

    Attributes:
        t_s: Session time, s.
        kind: ``pause``, ``resume``, ``stop``, ``emergency stop``, ``gains``, ``fault``,
            ``warning`` or ``end``.
        detail: What exactly (the reason, the new gains…).
        source: Who asked (a client of the dashboard, ``cli``…); empty if nobody.
    """

    t_s: float
    kind: str
    detail: str = ""
    source: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "kind": self.kind, "detail": self.detail,
                "source": self.source}


@dataclasses.dataclass
class SessionResult:
    """The outcome of one arm's run: status, metrics and (if kept) the sampled arrays.

    ``samples`` maps each column of :data:`rehab_app.engine.layout.LAYOUT` to an array.
    """

    session: Session
    status: Status
    reason: str | None
    metrics: dict[str, Any]
    run_dir: pathlib.Path | None
    samples: dict[str, np.ndarray] | None
    events: tuple[Event, ...] = ()

    @property
    def completed(self) -> bool:
        return self.status == Status.COMPLETED

    def joint(self, quantity: str) -> np.ndarray:
        """Per-joint columns of ``quantity`` as an array of shape ``(steps, n_joints)``."""
        if self.samples is None:
            raise ValueError("this result kept no samples (keep_samples=False)")
        return np.column_stack([self.samples[f"{quantity}_{j}"] for j in JOINT_NAMES])

    @property
    def t(self) -> np.ndarray:
        if self.samples is None:
            raise ValueError("this result kept no samples (keep_samples=False)")
        return self.samples["t"]


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """What the live view needs of one arm, copied from the running loop."""

    status: Status
    reason: str | None
    t_s: float
    protocol_t_s: float
    duration_s: float
    repetition: tuple[int, int]
    samples: np.ndarray
    sample_count: int
    metrics: dict[str, Any]
    lag_s: float  # largest simulated-time lag behind the wall clock over the last second
    steps_per_s: float
    warnings: tuple[tuple[float, str], ...]
    run_dir: pathlib.Path | None

    @property
    def progress(self) -> float:
        return min(self.protocol_t_s / self.duration_s, 1.0) if self.duration_s > 0 else 1.0


class _Command(enum.Enum):
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "emergency stop"
    FAULT = "fault"
    GAINS = "gains"
    NOTE = "note"


class _Arm:
    """The runner's bookkeeping of one arm: its record, its reason, its events."""

    def __init__(self, index: int, session: Session) -> None:
        self.index = index
        self.session = session
        self.limits = limits_of(session)  # the device's, tightened by the session
        self.recorder: RunRecorder | None = None
        self.run_dir: pathlib.Path | None = None
        self.kept: list[np.ndarray] = []
        self.recorded = 0  # steps whose rows have been handed on
        self.chunk_start = 0  # this arm's step count when the last chunk began
        self.reason: str | None = None
        self.stop_reason = ""  # of the last Stop or emergency stop asked for
        self.stopped_at_s: float | None = None
        self.fault_seen = (fault_codes.NO_FAULT, -1.0)
        self.events: list[Event] = []
        self.warnings: list[tuple[float, str]] = []
        self.record_error: str | None = None
        self.result: SessionResult | None = None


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
        self._arms = [_Arm(i, s) for i, s in enumerate(self.sessions)]
        self._block = np.zeros((MAX_CHUNK, len(self.sessions), LAYOUT.width))
        if ring is True:
            ring = SampleRing(int(RING_SECONDS / (self.dt_s * RING_DECIMATION)) * 2, LAYOUT.width)
        self.ring: SampleRing | None = ring if isinstance(ring, SampleRing) else None
        self.record_info = dict(record_info or {})
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._hooks: list[tuple[int, Callable[[], None]]] = []
        self._lock = threading.Lock()
        self._started = False
        self._done = threading.Event()
        self.pacer = Pacer(self.dt_s, paced=False)
        self._k = 0  # steps of the batch
        self._wall_start = 0.0
        self._wall_s = 0.0
        self._lag_warned = False
        self._lag_faulted = False

    # -- commands (any thread) ----------------------------------------------------------------

    def pause(self, arm: int = 0, source: str = "") -> None:
        self._commands.put((_Command.PAUSE, arm, None, source))

    def resume(self, arm: int = 0, source: str = "") -> None:
        self._commands.put((_Command.RESUME, arm, None, source))

    def stop(self, reason: str = "stopped by the user", arm: int | None = None,
             source: str = "") -> None:
        """Safe stop, then end as ``stopped`` (every arm if ``arm`` is None)."""
        for i in self._targets(arm):
            self._commands.put((_Command.STOP, i, reason, source))

    def emergency_stop(self, reason: str = "emergency stop", arm: int | None = None,
                       source: str = "") -> None:
        """Safe stop at once (shortest deceleration); always accepted."""
        for i in self._targets(arm):
            self._commands.put((_Command.ESTOP, i, reason, source))

    def note(self, kind: str, detail: str, arm: int | None = None, source: str = "") -> None:
        """An event for the record that changes nothing in the loop (who started a
        session, who took control), timed by the step it is read at."""
        for i in self._targets(arm):
            self._commands.put((_Command.NOTE, i, (kind, detail), source))

    def fault(self, reason: str, arm: int | None = None) -> None:
        """A fault found outside the step: emergency safe stop, then end as ``fault``."""
        for i in self._targets(arm):
            self._commands.put((_Command.FAULT, i, reason, ""))

    def update_gains(self, gains: Gains, arm: int = 0, source: str = "") -> None:
        """New gains for an arm's running controller, applied between two steps."""
        expected = CONFIGS[self.sessions[arm].controller.name].model_fields["gains"].annotation
        if not isinstance(gains, expected):
            raise InvalidInputError.single(
                "gains", type(gains).__name__, f"must be {expected.__name__} for this controller"
            )
        self._commands.put((_Command.GAINS, arm, gains, source))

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
        """The live state record of an arm (:data:`rehab_app.engine.kernels.step.ARM_STATE`):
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
        ``paced`` to the wall clock. ``progress(t, total)`` is called about once a
        simulated second with arm 0's protocol time; ``between()`` after every chunk
        of steps (a live process reads its commands there)."""
        with self._lock:
            if self._started:
                raise SessionStateError("this runner has already run")
            self._started = True
        self.pacer = Pacer(self.dt_s, paced=paced)
        try:
            self._begin()
        except BaseException:  # nothing has moved yet
            self._end_all(Status.FAULT, "the session could not start")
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
        for arm in self._arms:
            if self.runs_dir is not None:
                arm.run_dir = new_run_dir(self.runs_dir, arm.session.name)
                arm.recorder = RunRecorder(arm.run_dir, session_to_json_data(arm.session),
                                           self.flush_rows)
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
        return bool((self.plant.data["status"] < sk.COMPLETED).any())

    def _run_hooks(self) -> None:
        while self._hooks and self._hooks[0][0] <= self._k:
            _, action = self._hooks.pop(0)
            action()

    def _drain_commands(self) -> None:
        data, model = self.plant.data, self.plant.model
        while True:
            try:
                command, i, arg, source = self._commands.get_nowait()
            except queue.Empty:
                return
            if Status.of(data["status"][i]).finished:
                continue
            arm = self._arms[i]
            t = int(data["k"][i]) * self.dt_s
            if command in (_Command.FAULT, _Command.ESTOP, _Command.STOP):
                request = {_Command.FAULT: sk.FAULT_STOP, _Command.ESTOP: sk.EMERGENCY_STOP,
                           _Command.STOP: sk.STOP}[command]
                if request >= data["stop_request"][i]:  # a fault outranks a stop
                    data["stop_request"][i] = request
                    arm.stop_reason = arg
            elif command is _Command.PAUSE:
                data["pause_request"][i] = sk.PAUSE
            elif command is _Command.RESUME:
                data["pause_request"][i] = sk.RESUME
            elif command is _Command.GAINS:
                controller_gains(model["controller"][i], arm.session.controller.name, arg,
                                 self.dt_s)
                arg = arg.model_dump_json()
            elif command is _Command.NOTE:
                kind, detail = arg
                arm.events.append(Event(t, kind, detail, source))
                continue
            arm.events.append(Event(t, command.value, arg or "", source))

    # -- after each chunk ---------------------------------------------------------------------

    def _collect(self) -> None:
        """Hand the rows of the steps run since the last call to records and results."""
        k = self.plant.data["k"]
        for arm in self._arms:
            done = int(k[arm.index])
            first = arm.recorded - arm.chunk_start
            if done <= arm.recorded:
                continue
            rows = self._block[first:done - arm.chunk_start, arm.index]
            arm.recorded = done
            if arm.recorder is not None and arm.record_error is None:
                try:
                    arm.recorder.write(rows)
                except Exception as exc:  # stop recording, keep controlling, stop safely
                    arm.record_error = record_incomplete(exc)
                    self.fault(arm.record_error, arm.index)
            if self.keep_samples:
                arm.kept.append(rows.copy())
            if self.ring is not None and arm.index == 0:
                t = rows[:, T]
                ticks = np.rint(t / self.dt_s).astype(np.int64) % RING_DECIMATION == 0
                if ticks.any():
                    self.ring.extend(rows[ticks])

    def _notice(self) -> None:
        """Faults and stops that started, and arms that ended, in the last chunk."""
        data = self.plant.data
        for arm in self._arms:
            i = arm.index
            fault = data["fault"][i]
            key = (int(fault["code"]), float(fault["t_s"]))
            if key[0] != fault_codes.NO_FAULT and key != arm.fault_seen:
                arm.fault_seen = key
                if key[0] in (fault_codes.STOP_REQUESTED, fault_codes.EMERGENCY_STOP_REQUESTED,
                              fault_codes.EXTERNAL_FAULT):
                    arm.reason = arm.stop_reason
                    arm.stopped_at_s = key[1]
                elif key[0] in _ENDING_A_STOP and arm.reason is not None:
                    # The stop under way could not finish: say both.
                    message = fault_message(fault, arm.limits, self.dt_s)
                    arm.events.append(Event(key[1], "fault", message))
                    arm.reason = f"{message} (safe stop after: {arm.reason})"
                else:
                    arm.reason = fault_message(fault, arm.limits, self.dt_s)
                    arm.stopped_at_s = key[1]
                    arm.events.append(Event(key[1], "fault", arm.reason))
            if arm.result is None and Status.of(data["status"][i]).finished:
                self._finish_arm(arm)

    def _check_lag(self) -> None:
        lag = self.pacer.record_lag(self._k)
        t = self._k * self.dt_s
        config = self._arms[0].limits
        if self.plant.realtime_critical and lag > config.lag_fault_s:
            if self._lag_faulted:
                return
            self._lag_faulted = True
            self.fault(f"loop overrun: simulated time {lag:.2f} s behind the wall clock "
                       f"(limit {config.lag_fault_s:g} s)")
            return
        if lag > config.lag_warning_s and not self._lag_warned:
            self._lag_warned = True
            message = f"loop is {lag * 1000:.0f} ms behind the wall clock"
            for arm in self._arms:
                arm.warnings.append((t, message))
                arm.events.append(Event(t, "warning", message))
        elif lag < 0.5 * config.lag_warning_s:
            self._lag_warned = False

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

    def _finish_arm(self, arm: _Arm) -> None:
        data = self.plant.data
        i = arm.index
        status = Status.of(data["status"][i])
        wall = self._wall_s or (time.perf_counter() - self._wall_start)
        if arm.reason is None and status in (Status.FAULT, Status.STOPPED):
            with contextlib.suppress(Exception):  # it may be what failed
                self._notice()
            arm.reason = arm.reason or arm.stop_reason or "(the reason was not recorded)"
        arm.events.append(Event(int(data["k"][i]) * self.dt_s, "end", status.value))
        metrics = self._final_metrics(arm, status, wall)
        if arm.recorder is not None:
            try:
                arm.recorder.finish(metrics)
            except Exception as exc:  # e.g. disk full: the result still says what happened
                arm.record_error = arm.record_error or record_incomplete(exc)
        if arm.record_error and arm.record_error not in (arm.reason or ""):
            arm.reason = f"{arm.reason or status.value}; {arm.record_error}"
        samples = None
        if self.keep_samples:
            rows = np.vstack(arm.kept) if arm.kept else np.empty((0, LAYOUT.width))
            samples = {name: rows[:, c] for c, name in enumerate(LAYOUT.columns)}
            arm.kept = []
        arm.result = SessionResult(arm.session, status, arm.reason, metrics, arm.run_dir,
                                   samples, tuple(arm.events))

    def _final_metrics(self, arm: _Arm, status: Status, wall_s: float) -> dict[str, Any]:
        steps = int(self.plant.data["k"][arm.index])
        simulated = steps * self.dt_s
        session = arm.session
        metrics: dict[str, Any] = {
            "status": status.value,
            "fault_reason": arm.reason if status == Status.FAULT else None,
            "stop_reason": arm.reason if status == Status.STOPPED else None,
            "stopped_at_s": arm.stopped_at_s,
            "duration_s": round(simulated, 6),
            "protocol_duration_s": session.run_duration_s,
            "steps": steps,
            "wall_time_s": round(wall_s, 6),
            "realtime_factor": round(simulated / wall_s, 3) if wall_s > 0 else None,
            "joints": list(JOINT_NAMES),
            "controller": session.controller.name,
            "warnings": [{"t_s": round(t, 3), "message": m} for t, m in arm.warnings],
            "events": [e.as_json() for e in arm.events],
        }
        metrics.update(metrics_summary(self.plant.data["metrics"][arm.index], self.dt_s,
                                       first_cycle_s(session)))
        if self.pacer.paced:
            metrics["lag"] = self.pacer.lag_stats()
        metrics.update(self.record_info)
        return metrics

    # -- reading (any thread) -----------------------------------------------------------------

    def snapshot(self, window_s: float = 10.0, arm: int = 0) -> Snapshot:
        """The latest samples of arm 0 (``window_s`` at 100 Hz) and its state."""
        data = self.plant.data
        state = self._arms[arm]
        k = int(data["k"][arm])
        status = Status.of(data["status"][arm])
        elapsed = self.pacer.elapsed_s() if not self._done.is_set() else self._wall_s
        duration = state.session.run_duration_s
        tau = min(float(data["tau_steps"][arm]) * self.dt_s, duration)
        n = int(window_s / (self.dt_s * RING_DECIMATION))
        samples = self.ring.latest(n) if self.ring is not None else np.empty((0, LAYOUT.width))
        metrics = (metrics_summary(data["metrics"][arm], self.dt_s, first_cycle_s(state.session))
                   if int(data["metrics"]["steps"][arm]) else {})
        return Snapshot(
            status=status,
            reason=state.reason,
            t_s=k * self.dt_s,
            protocol_t_s=tau,
            duration_s=duration,
            repetition=repetition(state.session.protocol, tau),
            samples=samples,
            sample_count=self.ring.count if self.ring is not None else 0,
            metrics=metrics,
            lag_s=self.pacer.recent_max_lag_s(),
            steps_per_s=k / elapsed if elapsed > 0 else 0.0,
            warnings=tuple(state.warnings),
            run_dir=state.run_dir,
        )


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


def run_session(
    session: Session,
    runs_dir: pathlib.Path | str | None = "runs",
    progress: Callable[[float, float], None] | None = None,
    keep_samples: bool = True,
) -> SessionResult:
    """Run ``session`` headless and return its result (the run folder is in ``run_dir``)."""
    return SessionRunner(session, runs_dir=runs_dir, keep_samples=keep_samples).run(progress)
