"""The dashboard's live session: at most one at a time, in its own process
(:mod:`rehab_app.engine.process`), with the next one's process started in advance.

:class:`LiveRun` holds the current (or last) session and carries out what is asked of
it: pause, resume, stop, the emergency stop, gains changed while it runs, the watchdog's
stop, and notes for its record, each naming the screen it came from. Plain logic:
:class:`rehab_app.dashboard.state.DashboardState` decides who may ask, and calls this
under its lock.
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from rehab_app.controllers import ControllerConfig, Gains
from rehab_app.dashboard.control import client_name
from rehab_app.dashboard.field_values import show_numbers
from rehab_app.dashboard.fields import FIELDS, GAIN_FIELDS
from rehab_app.device import limits_of
from rehab_app.engine.process import LiveSession, LiveSessions
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import SessionStateError
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.safety import required, torque_limits

DEFAULT_EXOSKELETON_EFFORT = np.array([j.effort_limit_nm for j in DEFAULT_EXOSKELETON.joints])


class LiveRun:
    """The current (or last) live session (see the module docstring)."""

    def __init__(self) -> None:
        self._sessions = LiveSessions()
        self.runner: LiveSession | None = None
        """The current (or last) live session."""
        self.started_by: int | None = None
        """Client id of the tab that started it."""
        self.paused = False
        """Pause was pressed and Resume not yet."""
        self._paused_at_s: float | None = None  # session time the pause was first seen
        self.indexed: LiveSession | None = None
        """The last session whose run joined the clinic's index (:meth:`newly_finished`)."""
        self._watchdog_stopped: LiveSession | None = None
        self._gains: Gains | None = None
        """The gains the running session's controller has now."""

    @property
    def locked(self) -> bool:
        """A session is running."""
        runner = self.runner
        return runner is not None and not runner.status.finished

    def start(self, session: Session, runs_dir: pathlib.Path, by: int | None) -> LiveSession:
        """Start ``session`` live, recorded under ``runs_dir`` (nothing may be running)."""
        runner = self._sessions.start(session, runs_dir)
        self.runner = runner
        self._gains = session.controller.gains
        self.started_by = by
        self.paused = False
        return runner

    # -- gains while it runs --------------------------------------------------------------

    @property
    def takes_gains(self) -> bool:
        """The running session takes new gains (it runs or is paused; not while it stops)."""
        runner = self.runner
        return runner is not None and runner.status in (Status.RUNNING, Status.PAUSED)

    @property
    def gain_keys(self) -> frozenset[str]:
        """The inputs that stay editable while a session runs: its controller's gains."""
        runner = self.runner
        if runner is None or not self.takes_gains:
            return frozenset()
        return frozenset(f.key for f in GAIN_FIELDS[runner.session.controller.name]
                         if f.path.startswith("controller.gains."))

    def check_takes_gains(self) -> None:
        if not self.takes_gains:
            raise SessionStateError("no session is running: edited gains are used "
                                    "from the next Start")

    def apply_gains(self, config: ControllerConfig, by: int | None) -> Gains:
        """Send ``config``'s gains to the running controller; its record says who changed
        which gains (a ``gains`` event in words, then the loop's own with every gain)."""
        self.check_takes_gains()
        runner = self.runner
        assert runner is not None
        controller = runner.session.controller.name
        if config.name != controller:
            raise SessionStateError(f"the running controller is {controller}, not "
                                    f"{config.name}")
        changes = _gain_changes(controller, self._gains, config.gains)
        if not changes:
            raise SessionStateError("these are the gains the session runs with")
        self.note("gains", f"changed live from {client_name(by)}: {changes}", by)
        runner.update_gains(config.gains, source=source(by))
        self._gains = config.gains
        return config.gains

    # -- commands -------------------------------------------------------------------------

    def pause(self, by: int | None) -> bool:
        """Pause the running session; ``False`` if none is running."""
        runner = self.runner
        if runner is None or runner.status != Status.RUNNING:
            return False
        runner.pause(source=source(by))
        self.paused = True
        return True

    def resume(self, by: int | None) -> bool:
        runner = self.runner
        if runner is None or runner.status not in (Status.PAUSED, Status.RUNNING):
            return False
        runner.resume(source=source(by))
        self.paused = False
        return True

    def pause_left_s(self, snapshot: Snapshot | None) -> float | None:
        """How long the pause under way may still last before the supervisor brings the
        arm to rest (``safety.max_pause_s``, counted from when it was first shown), or
        ``None`` without a pause."""
        runner = self.runner
        if not self.paused or runner is None or snapshot is None or snapshot.status.finished:
            self._paused_at_s = None
            return None
        if self._paused_at_s is None:
            self._paused_at_s = snapshot.t_s
        limit = float(required(limits_of(runner.session).max_pause_s, "max_pause_s"))
        return limit - (snapshot.t_s - self._paused_at_s)

    def stop(self, reason: str, by: int | None) -> bool:
        """Stop the session through the supervisor's safe stop."""
        runner = self.runner
        if runner is None or runner.status.finished:
            return False
        runner.stop(reason, source=source(by))
        return True

    def emergency_stop(self, reason: str, by: int | None) -> bool:
        """Stop the session at once (shortest deceleration), if one runs."""
        runner = self.runner
        if runner is None or runner.status.finished:
            return False
        runner.emergency_stop(f"{reason} ({client_name(by)})", source=source(by))
        return True

    def watchdog_stop(self, reason: str) -> bool:
        """Stop the running session for the watchdog, once (the stop is then under way)."""
        runner = self.runner
        if runner is None or runner is self._watchdog_stopped:
            return False
        runner.stop(reason, source="watchdog")
        self._watchdog_stopped = runner
        return True

    def note(self, kind: str, detail: str, by: int | None) -> None:
        """An event in the running session's record (nothing if none runs)."""
        runner = self.runner
        if runner is not None and not runner.status.finished:
            runner.note(kind, detail, source=source(by))

    # -- what it is -----------------------------------------------------------------------

    def newly_finished(self) -> pathlib.Path | None:
        """The run folder of a session that ended and was recorded, once (it is to join
        the clinic's index)."""
        runner = self.runner
        if runner is None or runner is self.indexed or not runner.status.finished \
                or runner.result is None or runner.run_dir is None:
            return None
        self.indexed = runner
        return runner.run_dir

    @property
    def running_dir(self) -> pathlib.Path | None:
        """The run folder of the running session (its report waits for its end)."""
        runner = self.runner
        return runner.run_dir if runner is not None and not runner.status.finished else None

    def operator_timeout_s(self, session: Session | None) -> float:
        """How long the live (or last) session, else ``session``, may run with no
        operator tab (its safety settings, within the device's)."""
        runner = self.runner
        shown = runner.session if runner is not None else session
        limits = limits_of(shown or paper_reproduction())
        return float(required(limits.operator_timeout_s, "operator_timeout_s"))

    @property
    def torque_limit(self) -> np.ndarray:
        """The torque limits of the live (or last) session, N·m per joint."""
        runner = self.runner
        session = runner.session if runner is not None else paper_reproduction()
        return torque_limits(limits_of(session), DEFAULT_EXOSKELETON_EFFORT)

    # -- processes ------------------------------------------------------------------------

    def warm(self) -> None:
        """Start the next live session's process now, so that Start does not wait for it."""
        self._sessions.warm()

    def stop_all(self, reason: str, wait_s: float) -> None:
        """Stop the live session, if one runs, and wait for its record to be finished."""
        runner = self.runner
        if runner is not None and not runner.status.finished:
            runner.stop(reason, source="dashboard")
            runner.wait(timeout=wait_s)

    def close(self, reason: str, wait_s: float) -> None:
        """Stop the live session (its record is finished) and the warm process."""
        self.stop_all(reason, wait_s)
        self._sessions.close()


def _gain_changes(controller: str, before: Gains | None, after: Gains) -> str:
    """Which gains differ, as the record says it: ``ε boundary layer (rad/s) 0.01 → 0.02``."""
    old = before.model_dump(mode="json") if before is not None else {}
    new = after.model_dump(mode="json")

    def shown(value: Any) -> str:
        return value if isinstance(value, str) else show_numbers(value)

    return "; ".join(f"{FIELDS[f'{controller}.{name}'].label} {shown(old.get(name, '?'))} → "
                     f"{shown(value)}" for name, value in new.items() if old.get(name) != value)


def source(by: int | None) -> str:
    """Who gave a command, as the record says it."""
    return "dashboard" if by is None else client_name(by)


__all__ = ["DEFAULT_EXOSKELETON_EFFORT", "LiveRun", "source"]
