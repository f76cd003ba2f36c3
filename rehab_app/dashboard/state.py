"""The dashboard's logic, without a GUI.

:class:`DashboardState` is what every connected browser tab shows (one state, shared):

- the **form** (:mod:`rehab_app.dashboard.form`): every input's value, the session it
  was loaded from, and its validation: the :class:`~rehab_app.protocols.Session` the
  form describes, or the problems, each naming its field;
- **who drives** (:mod:`rehab_app.dashboard.control`): one operator tab, any number of
  viewers, requests for control, the emergency stop's latch, the watchdog;
- the **live session**: at most one at a time, started here and never twice, in its own
  process (:mod:`rehab_app.engine.process`); while it runs the form is locked. Every
  command reaches its record as an event naming the screen that gave it.

Every command takes ``by``, the client id of the tab that gave it (``None``: a caller
that is not a browser, such as a test or a script): only the operator's are carried
out, except the emergency stop, which every tab may press. Every method may be called
from any thread (viser runs GUI callbacks concurrently in a thread pool); one re-entrant
lock guards the state.
"""

from __future__ import annotations

import dataclasses
import pathlib
import threading
import time
from typing import Any

import numpy as np

from rehab_app.clinic import Clinic
from rehab_app.controllers import Gains
from rehab_app.dashboard.control import Control, Latch, Takeover, client_name
from rehab_app.dashboard.desk import REFRESH_S, Desk
from rehab_app.dashboard.field_values import show_numbers
from rehab_app.dashboard.fields import FIELDS, GAIN_FIELDS
from rehab_app.dashboard.form import Form, Validation
from rehab_app.dashboard.results import RUN_FILES, RunShelf, titled
from rehab_app.dashboard.tune import BUDGET, DURATION_S, TuningJob
from rehab_app.device import limits_of
from rehab_app.engine.process import LiveSession, LiveSessions
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError, SessionStateError, UnknownNameError
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON
from rehab_app.files import (
    MAX_JSON_BYTES,
    display_name,
    dumps_json,
    parse_json,
    sanitize_name,
)
from rehab_app.protocols import Session, describe, paper_reproduction
from rehab_app.recording import RunInfo
from rehab_app.safety import torque_limits
from rehab_app.session_files import (
    list_sessions,
    load_session,
    save_session,
    session_from_data,
    session_to_json_data,
)

BUILTIN_SESSION = "paper-reproduction (built-in)"
"""Dropdown entry of the embedded default session."""

STOP_REASON = "stopped from the dashboard"
ESTOP_REASON = "emergency stop pressed on the dashboard"

DEFAULT_EXOSKELETON_EFFORT = np.array([j.effort_limit_nm for j in DEFAULT_EXOSKELETON.joints])


@dataclasses.dataclass(frozen=True)
class SessionChoice:
    """One entry of the session dropdown: the built-in default or a file."""

    label: str
    path: pathlib.Path | None


class DashboardState:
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
        self.sessions_dir = pathlib.Path(sessions_dir)
        self.runs_dir = pathlib.Path(runs_dir)
        self.clock = clock
        self._lock = threading.RLock()
        self._form = Form(session if session is not None else paper_reproduction())
        self.control = Control()
        self.shelf = RunShelf(self.runs_dir)
        self.desk = Desk(Clinic(data_dir if data_dir is not None
                                else self.runs_dir.parent / "clinic"))
        self._indexed: LiveSession | None = None
        self._desk_read = clock()
        self._runner: LiveSession | None = None
        self._live = LiveSessions()
        self._started_by: int | None = None
        self._watchdog_stopped: LiveSession | None = None
        self._pause_requested = False
        self._choices: dict[str, SessionChoice] = {}
        self.invalid_files: tuple[str, ...] = ()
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
        self._live_gains: Gains | None = None
        """The gains the running session's controller has now."""
        self.refresh_session_files()
        if patient is not None:
            self.select_patient(patient)

    # -- the form -----------------------------------------------------------------------------

    @property
    def form_revision(self) -> int:
        return self._form.form_revision

    @property
    def edit_revision(self) -> int:
        return self._form.edit_revision

    def value(self, key: str) -> Any:
        """The current value of input ``key`` (numbers: the text typed)."""
        with self._lock:
            return self._form.value(key)

    def values(self) -> dict[str, Any]:
        """A copy of every input's value, by key."""
        with self._lock:
            return self._form.values()

    def set_value(self, key: str, value: Any, by: int | None = None) -> bool:
        """An input changed (a user typed). Returns whether the form changed.

        Refused from a viewer (a client may still send an edit) and, while a session
        runs, for every input but the running controller's gains (see
        :meth:`apply_live_gains`): the form stays, and ``form_revision`` is bumped so the
        GUI puts it back.
        """
        with self._lock:
            refused = self.locked and key not in self.live_gain_keys
            if refused or not self.control.is_operator(by):
                if key not in FIELDS:
                    raise UnknownNameError("input", key, FIELDS)
                self._form.refresh()
                return False
            changed = self._form.set_value(key, value)
            if changed:
                self.edited_by = by
            return changed

    def refresh_form(self) -> None:
        """Ask the GUI to copy the form into its inputs again (an input shows a value the
        state refused)."""
        with self._lock:
            self._form.refresh()

    def reset_gains(self, controller: str, by: int | None = None) -> None:
        """Put the default gains (the paper's, for the AITSMC) back for ``controller``."""
        with self._lock:
            self._check(by, "reset the gains")
            self._form.reset_gains(controller)

    # -- tuning -------------------------------------------------------------------------------

    def start_tuning(self, by: int | None = None, budget: int | None = None,
                     duration_s: float | None = None) -> TuningJob:
        """Search gains for the form's session and patient in the background (see
        :mod:`rehab_app.dashboard.tune`). Refused while a session runs (the live loop
        must have the machine) or a search is already running."""
        from rehab_app.tuning import space_for

        with self._lock:
            self._check(by, "tune the gains")
            if self.locked:
                raise SessionStateError("a session is running: tune the gains before or "
                                        "after it, not during it")
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is already running")
            session = self.desk.prepare(self.valid_session())
            space_for(session)
            self.tuning = TuningJob(session, by, budget or BUDGET,
                                    duration_s or DURATION_S).start()
            return self.tuning

    def apply_tuning(self, by: int | None = None) -> dict[str, Any]:
        """Put the proposed gains into the form (the user accepted them); a session
        started with them records that they came from tuning."""
        with self._lock:
            self._check(by, "apply the tuned gains")
            job = self.tuning
            gains = None if job is None else job.proposed_gains
            if gains is None:
                raise SessionStateError("no tuned gains to apply")
            controller = job.session.controller.name
            self._form.set_value("controller.name", controller)
            self._form.set_gains(controller, gains)
            self._tuned = (controller, gains, job.note())
            self.tuning = None
            return gains

    def discard_tuning(self, by: int | None = None) -> None:
        with self._lock:
            self._check(by, "discard the tuning")
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is still running")
            self.tuning = None

    def _tuned_note(self, session: Session) -> str | None:
        """What a run of ``session`` records of its gains' origin (if it uses the gains
        accepted from tuning, unchanged)."""
        if self._tuned is None:
            return None
        controller, gains, note = self._tuned
        if (session.controller.name == controller
                and session.controller.gains.model_dump(mode="json") == gains):
            return note
        return None

    def validate(self) -> Validation:
        """The session the form describes, or its problems (cached per edit)."""
        with self._lock:
            return self._form.validate()

    def valid_session(self) -> Session:
        validation = self.validate()
        if validation.session is None:
            raise InvalidInputError(validation.problems)
        return validation.session

    @property
    def unsaved(self) -> bool:
        """The form differs from the session loaded (or last saved)."""
        with self._lock:
            return self._form.dirty

    @property
    def session_name(self) -> str:
        """What the loaded (or last saved) session is called: its title if it has one
        (as typed), else its file name."""
        with self._lock:
            return self._form.session_name

    # -- loading and saving -------------------------------------------------------------------

    def load(self, session: Session, source: str, by: int | None = None) -> None:
        """Show ``session`` in the form (refused while a session runs); what the last
        session showed is cleared."""
        with self._lock:
            self._check(by, "load another session")
            self._form.load(session)
            self.source = source
            self.shows_run = False
            self.shown_revision += 1

    def session_choices(self) -> tuple[str, ...]:
        """Labels of the session dropdown: the built-in default, then valid files."""
        with self._lock:
            return tuple(self._choices)

    def refresh_session_files(self) -> None:
        """Read the sessions folder again (valid files are offered, invalid ones named).

        A file is offered under its session's title (what the "Loaded:" line then shows)
        if it has one that no other entry is called, else under its file name.
        """
        choices = {BUILTIN_SESSION: SessionChoice(BUILTIN_SESSION, None)}
        invalid = []
        if self.sessions_dir.is_dir():
            entries = list_sessions(self.sessions_dir)
            taken = {BUILTIN_SESSION, *(entry.name for entry in entries)}
            for entry in entries:
                if entry.session is not None:
                    title = entry.session.title
                    label = entry.name if not title or title in taken else title
                    taken.add(label)
                    choices[label] = SessionChoice(label, entry.path)
                else:
                    invalid.append(display_name(entry.path.name))
        with self._lock:
            self._choices = choices
            self.invalid_files = tuple(invalid)

    def load_choice(self, label: str, by: int | None = None) -> Session:
        """Load a dropdown entry (the file is read and validated again)."""
        with self._lock:
            self._check(by, "load another session")
            choice = self._choices.get(label)
        if choice is None:
            raise UnknownNameError("session", label, self.session_choices())
        session = paper_reproduction() if choice.path is None else load_session(choice.path)
        self.load(session, label, by)
        return session

    def load_upload(self, filename: str, content: bytes, by: int | None = None) -> Session:
        """Load an uploaded session file; an invalid one raises (with every problem) and
        changes nothing. The size is checked before anything is parsed."""
        with self._lock:
            self._check(by, "load another session")
        source = display_name(filename[:80]) or "upload"
        if len(content) > MAX_JSON_BYTES:
            raise InvalidInputError.single(
                "(file)", f"{len(content)} bytes",
                f"must be at most {MAX_JSON_BYTES} bytes (a session file is a few kB)",
                source=source,
            )
        session = session_from_data(parse_json(content, source=source), source=source)
        self.load(session, f"upload {source}", by)
        return session

    def export(self) -> tuple[str, bytes]:
        """File name and content of the session the form describes (it must be valid)."""
        session = self.valid_session()
        return f"{session.name}.json", dumps_json(session_to_json_data(session)).encode()

    def save_as(self, name: str, overwrite: bool = False, by: int | None = None) -> pathlib.Path:
        """Write the session as ``sessions_dir/<sanitized name>.json`` (atomically).

        The text typed is kept as the session's ``title`` (stripped of surrounding spaces;
        a control character in it is refused, naming ``title``), the file name is made
        from it by :func:`~rehab_app.files.sanitize_name`, and the ``description`` is made
        again from the values saved (:func:`~rehab_app.protocols.describe`).

        Raises :class:`FileExistsError` if that file exists and ``overwrite`` is false.
        """
        with self._lock:  # what is written is what is marked saved, edits or not
            self._check(by, "save the session")
            session = self.valid_session()
            data, _ = self._form.session_data()
        safe = sanitize_name(name)
        session = session.with_changes(name=safe, title=str(name),
                                       description=describe(session))
        path = save_session(session, self.sessions_dir, overwrite=overwrite)
        self.refresh_session_files()
        with self._lock:
            self._form.mark_saved(safe, data, title=session.title,
                                  description=session.description)
            self.source = next((label for label, choice in self._choices.items()
                                if choice.path is not None and choice.path.resolve() == path),
                               safe)
        return path

    def saved_name(self, name: str) -> str:
        """The file name ``name`` would be saved under."""
        return sanitize_name(name)

    def exists(self, name: str) -> bool:
        return (self.sessions_dir / f"{sanitize_name(name)}.json").exists()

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

    # -- the live session ---------------------------------------------------------------------

    @property
    def runner(self) -> LiveSession | None:
        """The current (or last) live session."""
        return self._runner

    @property
    def locked(self) -> bool:
        """A session is running: the form cannot change."""
        runner = self._runner
        return runner is not None and not runner.status.finished

    @property
    def started_by(self) -> int | None:
        """Client id of the tab that started the current session."""
        return self._started_by

    @property
    def pause_requested(self) -> bool:
        """Pause was pressed and Resume not yet."""
        return self._pause_requested and self.locked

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
                    f"{client_name(self._started_by)}): stop it before starting another")
            self._check(by, "start a session")
            self.control.check_can_start()
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is running: wait for it (or discard it) "
                                        "before starting")
            session = self.desk.prepare(self.valid_session())
            runner = self._live.start(session, self.runs_dir)
            self._runner = runner
            self._live_gains = session.controller.gains
            if self.control.operator is None:  # started by a program: watched from now
                self.control.operator_left_at = self.clock()
            self._started_by = by
            self._pause_requested = False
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
        runner = self._runner
        return runner is not None and runner.status in (Status.RUNNING, Status.PAUSED)

    @property
    def live_gain_keys(self) -> frozenset[str]:
        """The inputs that stay editable while a session runs: its controller's gains."""
        runner = self._runner
        if runner is None or not self.live_gains_allowed:
            return frozenset()
        return frozenset(f.key for f in GAIN_FIELDS[runner.session.controller.name]
                         if f.path.startswith("controller.gains."))

    def apply_live_gains(self, by: int | None = None) -> Gains:
        """Send the form's gains of the running controller to the running session (the
        engineer's "Apply gains now"; the operator only).

        The form is validated as at Start: a problem (shown at its input) raises
        :class:`InvalidInputError` and nothing is sent. The run records who changed which
        gains (a ``gains`` event in words, then the loop's own with every gain).
        """
        with self._lock:
            self._check(by, "apply the gains")
            runner = self._runner
            if runner is None or not self.live_gains_allowed:
                raise SessionStateError("no session is running: edited gains are used "
                                        "from the next Start")
            controller = runner.session.controller.name
            gains = self.valid_session().controller
            if gains.name != controller:
                raise SessionStateError(f"the running controller is {controller}, not "
                                        f"{gains.name}")
            changes = _gain_changes(controller, self._live_gains, gains.gains)
            if not changes:
                raise SessionStateError("these are the gains the session runs with")
            self._note("gains", f"changed live from {client_name(by)}: {changes}", by=by)
            runner.update_gains(gains.gains, source=_source(by))
            self._live_gains = gains.gains
            return gains.gains

    def pause(self, by: int | None = None) -> bool:
        """Pause the running session; ``False`` if none is running."""
        with self._lock:
            self._check(by, "pause")
            runner = self._runner
            if runner is None or runner.status != Status.RUNNING:
                return False
            runner.pause(source=_source(by))
            self._pause_requested = True
            return True

    def resume(self, by: int | None = None) -> bool:
        with self._lock:
            self._check(by, "resume")
            runner = self._runner
            if runner is None or runner.status not in (Status.PAUSED, Status.RUNNING):
                return False
            runner.resume(source=_source(by))
            self._pause_requested = False
            return True

    def stop(self, reason: str = STOP_REASON, by: int | None = None) -> bool:
        """Stop the session through the supervisor's safe stop."""
        with self._lock:
            self._check(by, "stop")
            runner = self._runner
            if runner is None or runner.status.finished:
                return False
            runner.stop(reason, source=_source(by))
            return True

    def emergency_stop(self, by: int | None = None, reason: str = ESTOP_REASON) -> bool:
        """Latch the emergency stop and, if a session runs, stop it at once (shortest
        deceleration); every tab may. Returns whether a session was stopped."""
        with self._lock:
            self.control.press_emergency_stop(by, self.clock())
            runner = self._runner
            if runner is None or runner.status.finished:
                return False
            runner.emergency_stop(f"{reason} ({client_name(by)})", source=_source(by))
            return True

    def acknowledge(self, by: int | None = None) -> None:
        """Clear the emergency stop's latch (the operator, once the arm is at rest)."""
        with self._lock:
            self.control.acknowledge(by, arm_at_rest=not self.locked)

    def operator_timeout_s(self) -> float:
        """How long a live session may run with no operator tab (the session's safety
        settings, within the device's)."""
        runner = self._runner
        session = runner.session if runner is not None else self.validate().session
        limits = limits_of(session or paper_reproduction())
        return float(limits.operator_timeout_s)

    def supervise(self) -> str | None:
        """Called often (the UI tick): grant requests for control left unanswered, and
        stop a session that has had no operator tab for too long. Returns the reason
        if it stopped one."""
        with self._lock:
            now = self.clock()
            new = self.control.expire(now)
            if new is not None:
                self._note("control",
                           f"{client_name(new)} took control (the operator did not answer)",
                           by=new)
            self._index_finished()
            if now - self._desk_read >= REFRESH_S:
                self._desk_read = now
                if self.desk.refresh() and self.desk.patient is not None and not self.locked:
                    self._form.show_subject(self.desk.patient.subject())  # edited elsewhere
            if not self.locked:
                return None
            timeout = self.operator_timeout_s()
            if not self.control.watchdog_expired(now, timeout):
                return None
            runner = self._runner
            if runner is None or runner is self._watchdog_stopped:
                return None
            reason = f"no operator screen connected for {timeout:g} s"
            runner.stop(reason, source="watchdog")
            self._watchdog_stopped = runner  # once: the stop is under way
            return reason

    def without_operator_s(self) -> float | None:
        """How long a running session has had no operator tab, or ``None``."""
        with self._lock:
            if not self.locked:
                return None
            return self.control.without_operator_s(self.clock())

    @property
    def torque_limit(self) -> np.ndarray:
        """The torque limits of the live (or last) session, N·m per joint."""
        runner = self._runner
        session = runner.session if runner is not None else paper_reproduction()
        return torque_limits(limits_of(session), DEFAULT_EXOSKELETON_EFFORT)

    def warm(self) -> None:
        """Start the next live session's process now, so that Start does not wait for it."""
        self._live.warm()

    def stop_all(self, reason: str, wait_s: float) -> None:
        """Stop the live session, if one runs, and wait for its record to be finished."""
        runner = self._runner
        if runner is not None and not runner.status.finished:
            runner.stop(reason, source="dashboard")
            runner.wait(timeout=wait_s)

    def close(self, reason: str, wait_s: float) -> None:
        """Stop the live session (its record is finished) and the warm process."""
        self.stop_all(reason, wait_s)
        self._live.close()

    # -- patients ------------------------------------------------------------------------------

    def select_patient(self, option: str, by: int | None = None) -> None:
        """Choose whom the next session is for: a patient's entry, the demo or nobody."""
        with self._lock:
            self._check(by, "choose the patient")
            self.desk.select(option)
            patient = self.desk.patient
            if patient is not None:  # the form shows the patient's body
                self._form.show_subject(patient.subject())

    def add_patient(self, data: dict[str, Any], by: int | None = None):
        """Add a patient record (the New patient dialog) and select it."""
        with self._lock:
            self._check(by, "add a patient")
            patient = self.desk.add(data)
            self._form.show_subject(patient.subject())
            return patient

    def patient_problems(self):
        """Why the form's session cannot be run for the selected patient."""
        with self._lock:
            return self.desk.problems(self.validate().session)

    def set_run_note(self, title: str, note: str, by: int | None = None):
        """The therapist's note on a listed run (kept in its folder)."""
        with self._lock:
            self.control.check(by, "write a note")
        run = self._listed_run(title)
        with self._lock:
            return self.desk.set_note(run.path, note)

    def _index_finished(self) -> None:
        """A run that ended joins the clinic's index (once)."""
        runner = self._runner
        if runner is None or runner is self._indexed or not runner.status.finished \
                or runner.result is None or runner.run_dir is None:
            return
        self._indexed = runner
        self.desk.index(runner.run_dir)

    def _check(self, by: int | None, what: str) -> None:
        if self.locked and what in ("load another session", "reset the gains",
                                    "save the session", "choose the patient",
                                    "add a patient", "apply the tuned gains",
                                    "tune the gains"):
            raise SessionStateError(f"cannot {what} while a session is running")
        self.control.check(by, what)

    def _note(self, kind: str, detail: str, by: int | None) -> None:
        """Who started the session, and changes of control, into its record."""
        runner = self._runner
        if runner is not None and not runner.status.finished:
            runner.note(kind, detail, source=_source(by))

    # -- results ------------------------------------------------------------------------------

    def recent_runs(self, limit: int | None = 20) -> list[RunInfo]:
        """Run folders in ``runs_dir``, newest first."""
        return self.shelf.recent(limit)

    def run_file(self, run_name: str, filename: str) -> bytes:
        """Content of ``filename`` (one of :data:`RUN_FILES`) of the listed run."""
        return self.shelf.file(run_name, filename)

    def _listed_run(self, name: str) -> RunInfo:
        return self.shelf.listed(name)

    def run_report(self, run_name: str) -> tuple[str, bytes]:
        """The report of a listed run, as one self-contained page (``(file name, HTML
        bytes)``); the running session's run is refused until it ends."""
        runner = self._runner
        running = (runner.run_dir if runner is not None and not runner.status.finished
                   else None)
        return self.shelf.report(run_name, running, self.desk.clinic)


def _gain_changes(controller: str, before: Gains | None, after: Gains) -> str:
    """Which gains differ, as the record says it: ``ε boundary layer (rad/s) 0.01 → 0.02``."""
    old = before.model_dump(mode="json") if before is not None else {}
    new = after.model_dump(mode="json")

    def shown(value: Any) -> str:
        return value if isinstance(value, str) else show_numbers(value)

    return "; ".join(f"{FIELDS[f'{controller}.{name}'].label} {shown(old.get(name, '?'))} → "
                     f"{shown(value)}" for name, value in new.items() if old.get(name) != value)


def _source(by: int | None) -> str:
    """Who gave a command, as the record says it."""
    return "dashboard" if by is None else client_name(by)


__all__ = [
    "BUILTIN_SESSION",
    "ESTOP_REASON",
    "RUN_FILES",
    "STOP_REASON",
    "DashboardState",
    "SessionChoice",
    "Validation",
    "titled",
]
