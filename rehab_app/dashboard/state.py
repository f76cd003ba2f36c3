"""The dashboard's logic, without a GUI.

:class:`DashboardState` is what every connected browser tab shows (one state, shared):

- the **form** (:mod:`rehab_app.dashboard.form`): every input's value, the session it
  was loaded from, and its validation: the :class:`~rehab_app.protocols.Session` the
  form describes, or the problems, each naming its field;
- **who drives** (:mod:`rehab_app.dashboard.control`): one operator tab, any number of
  viewers, requests for control, the emergency stop's latch, the watchdog;
- the **live session** (:mod:`rehab_app.dashboard.live`): at most one at a time, started
  here and never twice, in its own process (:mod:`rehab_app.engine.process`); while it
  runs the form is locked. Every command reaches its record as an event naming the
  screen that gave it.

Its other parts are in modules of their own: the form and the session files
(:mod:`rehab_app.dashboard.state_form`), tuning for the patient
(:mod:`rehab_app.dashboard.state_tuning`), the patient and the recorded runs
(:mod:`rehab_app.dashboard.state_clinic`); this module holds who drives and the live
session, and the check of who may do what.

Every command takes ``by``, the client id of the tab that gave it (``None``: a caller
that is not a browser, such as a test or a script): only the operator's are carried
out, except the emergency stop, which every tab may press. Every method may be called
from any thread (viser runs GUI callbacks concurrently in a thread pool); one re-entrant
lock guards the state.
"""

from __future__ import annotations

import pathlib
import threading
import time
from typing import Any

import numpy as np

from rehab_app.clinic import Clinic
from rehab_app.controllers import Gains
from rehab_app.dashboard.control import Control, Latch, Takeover, client_name
from rehab_app.dashboard.desk import REFRESH_S, Desk
from rehab_app.dashboard.form import Form
from rehab_app.dashboard.library import BUILTIN_SESSION, SessionLibrary
from rehab_app.dashboard.live import LiveRun
from rehab_app.dashboard.results import RunShelf
from rehab_app.dashboard.state_clinic import ClinicState
from rehab_app.dashboard.state_form import FormState
from rehab_app.dashboard.state_tuning import TuningState
from rehab_app.dashboard.tune import TuningJob
from rehab_app.engine.process import LiveSession
from rehab_app.errors import SessionStateError
from rehab_app.protocols import Session, paper_reproduction

STOP_REASON = "stopped from the dashboard"
ESTOP_REASON = "emergency stop pressed on the dashboard"


class DashboardState(FormState, TuningState, ClinicState):
    """The shared state of the dashboard (see the module docstring).

    Args:
        sessions_dir: Folder of session files offered in the dropdown; Save-as writes
            there and nowhere else.
        runs_dir: Folder where live sessions are recorded.
        session: The session loaded at first (the paper's experiment by default).
        clock: Monotonic time, s (tests pass their own).
        data_dir: The clinic's data (its database of patients and runs); by default
            ``clinic`` beside ``runs_dir``.
        patient: The patient picker's entry chosen at first (a code, or
            :data:`~rehab_app.dashboard.desk.DEMO` for a script's demo runs); by default
            nobody, and nothing can be started until someone is chosen.
    """

    def __init__(
        self,
        sessions_dir: pathlib.Path | str = "sessions",
        runs_dir: pathlib.Path | str = "runs",
        session: Session | None = None,
        clock=time.monotonic,
        data_dir: pathlib.Path | str | None = None,
        patient: str | None = None,
    ) -> None:
        self.library = SessionLibrary(sessions_dir)
        self.sessions_dir = self.library.sessions_dir
        self.runs_dir = pathlib.Path(runs_dir)
        self.clock = clock
        self._lock = threading.RLock()
        self._form = Form(session if session is not None else paper_reproduction())
        self.control = Control()
        self.live = LiveRun()
        self.shelf = RunShelf(self.runs_dir)
        self.desk = Desk(Clinic(data_dir if data_dir is not None
                                else self.runs_dir.parent / "clinic"))
        self._desk_read = clock()
        self.run_revision = 0
        """Bumped when a session starts."""
        self.shown_revision = 0
        """Bumped when what the live view shows must be cleared: a session starts, or
        another session is loaded."""
        self.edited_by: int | None = None
        """The tab that typed the last edit (the others are shown it)."""
        self.source = BUILTIN_SESSION
        """Where the loaded session came from (a dropdown entry, a file name)."""
        self.shows_run = False
        """The last live session is what the screens show (it started after the last
        load); loading another session clears it from view."""
        self.tuning: TuningJob | None = None
        """The last search of gains for this patient (running, or what it proposed)."""
        self._tuned: tuple[str, dict[str, Any], str] | None = None
        """Gains accepted from tuning: (controller, gains, what a run records of them)."""
        if patient is not None:
            self.select_patient(patient)

    # -- who drives ---------------------------------------------------------------------------

    @property
    def operator(self) -> int | None:
        """The client id of the operator tab, if one is connected."""
        return self.control.operator

    @property
    def takeover(self) -> Takeover | None:
        """A viewer's request for control awaiting the operator's answer."""
        return self.control.takeover

    @property
    def latch(self) -> Latch | None:
        """The emergency stop's latch, while it is not acknowledged."""
        return self.control.latch

    def connect(self, client: int) -> None:
        """A tab connected (it operates if nobody does)."""
        with self._lock:
            if self.control.connect(client, self.clock()):
                self._note("control", f"{client_name(client)} operates", by=client)

    def heartbeat(self, client: int) -> None:
        """A sign of life from ``client``'s page (see :mod:`.control`). It takes no lock
        but the heartbeats' own, so that it is never held up by a command (viser calls it
        on its event loop)."""
        self.control.alive(client, self.clock())

    def disconnect(self, client: int) -> None:
        with self._lock:
            was = self.control.operator == client
            self.control.disconnect(client, self.clock())
            if was:
                self._note("control", f"{client_name(client)} (the operator) disconnected",
                           by=client)

    def take_control(self, client: int) -> bool:
        """``client`` takes control: at once if nobody operates (``True``), else the
        operator is asked (``False``)."""
        with self._lock:
            before = self.control.operator
            granted = self.control.take_control(client, self.clock())
            if granted and before != client:
                self._note("control", f"{client_name(client)} took control", by=client)
            return granted

    def answer_takeover(self, by: int, hand_over: bool, asked: int | None = None) -> None:
        """The operator's answer to a request for control (by ``asked``, if given)."""
        with self._lock:
            new = self.control.answer(by, hand_over, asked)
            if new is not None:
                self._note("control", f"{client_name(by)} handed control to {client_name(new)}",
                           by=by)

    # -- the live session (:mod:`rehab_app.dashboard.live`) ---------------------------------

    @property
    def runner(self) -> LiveSession | None:
        """The current (or last) live session."""
        return self.live.runner

    @property
    def locked(self) -> bool:
        """A session is running: the form cannot change."""
        return self.live.locked

    @property
    def started_by(self) -> int | None:
        """Client id of the tab that started the current session."""
        return self.live.started_by

    @property
    def pause_requested(self) -> bool:
        """Pause was pressed and Resume not yet."""
        return self.live.paused and self.locked

    def start(self, by: int | None = None) -> LiveSession:
        """Start the session the form describes, live (paced to the wall clock).

        Raises :class:`SessionStateError` if one is already running (from any tab), the
        emergency stop is latched or ``by`` does not operate, and
        :class:`InvalidInputError` if the form is not valid.
        """
        with self._lock:
            if self.locked:
                raise SessionStateError(
                    f"a session is already running (started from "
                    f"{client_name(self.started_by)}): stop it before starting another")
            self._check(by, "start a session")
            self.control.check_can_start()
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is running: wait for it (or discard it) "
                                        "before starting")
            session = self.desk.prepare(self.valid_session())
            runner = self.live.start(session, self.runs_dir, by)
            if self.control.operator is None:  # started by a program: watched from now
                self.control.operator_left_at = self.clock()
            self.run_revision += 1
            self.shown_revision += 1
            self.shows_run = True
            self._note("start", f"started from {client_name(by)}", by=by)
            tuned = self._tuned_note(session)
            if tuned is not None:
                self._note("gains", tuned, by=by)
            return runner

    @property
    def live_gains_allowed(self) -> bool:
        """The running session takes new gains (it runs or is paused; not while it stops)."""
        return self.live.takes_gains

    @property
    def live_gain_keys(self) -> frozenset[str]:
        """The inputs that stay editable while a session runs: its controller's gains."""
        return self.live.gain_keys

    def apply_live_gains(self, by: int | None = None) -> Gains:
        """Send the form's gains of the running controller to the running session (the
        engineer's "Apply gains now"; the operator only).

        The form is validated as at Start: a problem (shown at its input) raises
        :class:`InvalidInputError` and nothing is sent. The run records who changed which
        gains (a ``gains`` event in words, then the loop's own with every gain).
        """
        with self._lock:
            self._check(by, "apply the gains")
            self.live.check_takes_gains()
            return self.live.apply_gains(self.valid_session().controller, by)

    def pause(self, by: int | None = None) -> bool:
        """Pause the running session; ``False`` if none is running."""
        with self._lock:
            self._check(by, "pause")
            return self.live.pause(by)

    def resume(self, by: int | None = None) -> bool:
        with self._lock:
            self._check(by, "resume")
            return self.live.resume(by)

    def stop(self, reason: str = STOP_REASON, by: int | None = None) -> bool:
        """Stop the session through the supervisor's safe stop."""
        with self._lock:
            self._check(by, "stop")
            return self.live.stop(reason, by)

    def emergency_stop(self, by: int | None = None, reason: str = ESTOP_REASON) -> bool:
        """Latch the emergency stop and, if a session runs, stop it at once (shortest
        deceleration); every tab may. Returns whether a session was stopped."""
        with self._lock:
            self.control.press_emergency_stop(by, self.clock())
            return self.live.emergency_stop(reason, by)

    def acknowledge(self, by: int | None = None) -> None:
        """Clear the emergency stop's latch (the operator, once the arm is at rest)."""
        with self._lock:
            self.control.acknowledge(by, arm_at_rest=not self.locked)

    def operator_timeout_s(self) -> float:
        """How long a live session may run with no operator tab (the session's safety
        settings, within the device's)."""
        return self.live.operator_timeout_s(self.validate().session)

    def supervise(self) -> str | None:
        """Called often (the UI tick): grant requests for control left unanswered, and
        stop a session that has had no operator tab, or whose operator tab has been
        silent, for too long. Returns the reason if it stopped one."""
        with self._lock:
            now = self.clock()
            new = self.control.expire(now)
            if new is not None:
                self._note("control",
                           f"{client_name(new)} took control (the operator did not answer)",
                           by=new)
            finished = self.live.newly_finished()
            if finished is not None:  # a run that ended joins the clinic's index
                self.desk.index(finished)
            if now - self._desk_read >= REFRESH_S:
                self._desk_read = now
                if self.desk.refresh() and self.desk.patient is not None and not self.locked:
                    self._form.show_subject(self.desk.patient.subject())  # edited elsewhere
            if not self.locked:
                return None
            reason = self.control.watchdog(now, self.operator_timeout_s())
            if reason is None:
                return None
            return reason if self.live.watchdog_stop(reason) else None

    def without_operator_s(self) -> float | None:
        """How long a running session has had no operator tab, or ``None``."""
        with self._lock:
            if not self.locked:
                return None
            return self.control.without_operator_s(self.clock())

    def operator_silent_s(self) -> float | None:
        """How long the operator tab of a running session has been silent, or ``None``
        (no session runs, or nobody operates)."""
        with self._lock:
            if not self.locked:
                return None
            return self.control.operator_silent_s(self.clock())

    @property
    def torque_limit(self) -> np.ndarray:
        """The torque limits of the live (or last) session, N·m per joint."""
        return self.live.torque_limit

    def warm(self) -> None:
        """Start the next live session's process now, so that Start does not wait for it."""
        self.live.warm()

    def stop_all(self, reason: str, wait_s: float) -> None:
        """Stop the live session, if one runs, and wait for its record to be finished."""
        self.live.stop_all(reason, wait_s)

    def close(self, reason: str, wait_s: float) -> None:
        """Stop the live session (its record is finished) and the warm process."""
        self.live.close(reason, wait_s)

    def _check(self, by: int | None, what: str) -> None:
        if self.locked and what in ("load another session", "reset the gains",
                                    "save the session", "choose the patient",
                                    "add a patient", "apply the tuned gains",
                                    "tune the gains"):
            raise SessionStateError(f"cannot {what} while a session is running")
        self.control.check(by, what)

    def _note(self, kind: str, detail: str, by: int | None) -> None:
        """Who started the session, and changes of control, into its record."""
        self.live.note(kind, detail, by)


__all__ = [
    "ESTOP_REASON",
    "STOP_REASON",
    "DashboardState",
]
