"""The dashboard's logic, without a GUI.

:class:`DashboardState` is what every connected browser shows (one state, shared):

- the **form**: the value of every input (see :mod:`rehab_app.dashboard.fields`) and the
  session it was loaded from, which supplies everything the form does not edit (start
  posture, safety limits, plant options, seed…);
- its **validation**: the :class:`~rehab_app.protocols.Session` the form describes, or
  the problems, each naming the field path, the value and what is allowed (the same
  checks as a session file: ``session_from_data`` then ``check_session``);
- the **live session**: at most one at a time, started here and never twice, in its own
  process (:mod:`rehab_app.engine.process`); while it runs the form is locked.

Every method may be called from any thread (viser runs GUI callbacks concurrently in a
thread pool); one re-entrant lock guards the state.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import re
import threading
from typing import Any

import numpy as np

from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.dashboard.fields import (
    CUSTOM_SUBJECT,
    DEFAULT_MOTION,
    FIELDS,
    GAIN_FIELDS,
    PROTOCOL_FIELDS,
    SUBJECT_PRESETS,
    Field,
    Kind,
)
from rehab_app.device import limits_of
from rehab_app.engine.process import LiveSession, LiveSessions
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError, Problem, SessionStateError, UnknownNameError
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.files import (
    MAX_JSON_BYTES,
    display_name,
    dumps_json,
    parse_json,
    read_capped,
    sanitize_name,
)
from rehab_app.human import CONDITION_KINDS, condition_from_kind
from rehab_app.protocols import (
    Session,
    list_sessions,
    load_session,
    paper_reproduction,
    save_session,
    session_from_data,
    session_to_json_data,
)
from rehab_app.recording import RunInfo, list_runs
from rehab_app.safety import torque_limits

BUILTIN_SESSION = "paper-reproduction (built-in)"
"""Dropdown entry of the embedded default session."""

RUN_FILES = ("samples.csv", "metrics.json", "session.json")
"""Files of a run folder that can be downloaded."""

MAX_DOWNLOAD_BYTES = 200_000_000
"""Largest file sent to a browser (a 10-minute session's samples are about 150 MB)."""

_NUMBER_SPLIT = re.compile(r"[,;\s]+")
DEFAULT_EXOSKELETON_EFFORT = np.array([j.effort_limit_nm for j in DEFAULT_EXOSKELETON.joints])


@dataclasses.dataclass(frozen=True)
class Validation:
    """The session the form describes, or why there is none."""

    session: Session | None
    problems: tuple[Problem, ...]

    @property
    def valid(self) -> bool:
        return self.session is not None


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
    """

    def __init__(
        self,
        sessions_dir: pathlib.Path | str = "sessions",
        runs_dir: pathlib.Path | str = "runs",
        session: Session | None = None,
    ) -> None:
        self.sessions_dir = pathlib.Path(sessions_dir)
        self.runs_dir = pathlib.Path(runs_dir)
        self._lock = threading.RLock()
        self._form: dict[str, Any] = {}
        self._base: dict[str, Any] = {}
        # Configurations kept per controller and per condition kind, so that switching
        # away and back keeps what was loaded or edited.
        self._controllers: dict[str, dict[str, Any]] = {
            name: default_config(name).model_dump(mode="json") for name in CONTROLLER_NAMES
        }
        self._conditions: dict[str, dict[str, Any]] = {
            kind: condition_from_kind(kind).model_dump(mode="json") for kind in CONDITION_KINDS
        }
        self._validation = Validation(None, ())
        self._validated_revision = -1
        self._runner: LiveSession | None = None
        self._live = LiveSessions()
        self._started_by: int | None = None
        self._choices: dict[str, SessionChoice] = {}
        self.invalid_files: tuple[str, ...] = ()
        self.form_revision = 0
        """Bumped when the form changes other than by typing in an input (load, preset,
        reset, refused edit): the GUI copies the form back into its inputs."""
        self.edit_revision = 0
        """Bumped on every change of the form."""
        self.run_revision = 0
        """Bumped when a session starts."""
        self.source = BUILTIN_SESSION
        """Where the loaded session came from (a dropdown entry, a file name)."""
        self._init_form()
        self.refresh_session_files()
        self.load(session if session is not None else paper_reproduction(), BUILTIN_SESSION)

    # -- the form -----------------------------------------------------------------------------

    def _init_form(self) -> None:
        for joint in JOINT_NAMES:
            self._set_motion(joint, None)
        for controller in CONTROLLER_NAMES:
            self._set_gains(controller)
        self._form["condition.severity"] = 1.0

    def value(self, key: str) -> Any:
        """The current value of input ``key``."""
        with self._lock:
            return self._form[key]

    def values(self) -> dict[str, Any]:
        """A copy of every input's value, by key."""
        with self._lock:
            return dict(self._form)

    def set_value(self, key: str, value: Any) -> bool:
        """An input changed (a user typed). Returns whether the form changed.

        Refused while a session runs (the inputs are locked; a client may still send an
        edit): the form stays and ``form_revision`` is bumped so the GUI puts it back.
        """
        field = FIELDS.get(key)
        if field is None:
            raise UnknownNameError("input", key, FIELDS)
        value = _coerce(field, value)
        with self._lock:
            if self.locked:
                self.form_revision += 1
                return False
            if _same(self._form.get(key), value):
                return False
            self._form[key] = value
            self.edit_revision += 1
            if key == "subject.preset":
                self._apply_preset(value)
            elif key.startswith("subject."):
                self._match_preset()
            return True

    def refresh_form(self) -> None:
        """Ask the GUI to copy the form into its inputs again (an input shows a value the
        state refused)."""
        with self._lock:
            self.form_revision += 1

    def reset_gains(self, controller: str) -> None:
        """Put the default gains (the paper's, for the AITSMC) back for ``controller``."""
        if controller not in CONTROLLER_NAMES:
            raise UnknownNameError("controller.name", controller, CONTROLLER_NAMES)
        with self._lock:
            self._check_unlocked("reset the gains")
            self._controllers[controller] = default_config(controller).model_dump(mode="json")
            self._set_gains(controller)
            self._changed()

    def _apply_preset(self, name: str) -> None:
        subject = SUBJECT_PRESETS.get(name)
        if subject is None:
            return  # "Custom" (or an unknown entry): keep the numbers
        self._form["subject.height_m"] = subject.height_m
        self._form["subject.mass_kg"] = subject.mass_kg
        self._form["subject.sex"] = subject.sex
        self._form["subject.anthropometry"] = subject.anthropometry
        self.form_revision += 1

    def _match_preset(self) -> None:
        preset = CUSTOM_SUBJECT
        for name, subject in SUBJECT_PRESETS.items():
            if (
                self._form.get("subject.height_m") == subject.height_m
                and self._form.get("subject.mass_kg") == subject.mass_kg
                and self._form.get("subject.sex") == subject.sex
                and self._form.get("subject.anthropometry") == subject.anthropometry
            ):
                preset = name
                break
        if self._form.get("subject.preset") != preset:
            self._form["subject.preset"] = preset
            self.form_revision += 1

    def _set_motion(self, joint: str, motion: dict[str, Any] | None) -> None:
        """Form values of one joint's motion; ``None`` keeps the shown values (or the
        defaults) and unticks the joint."""
        fields = {f.key.split(".", 1)[1]: f for f in PROTOCOL_FIELDS[joint]}
        shown = motion
        if shown is None:
            if f"{joint}.period_s" in self._form:
                self._form[fields["moves"].key] = False
                return
            shown = DEFAULT_MOTION[joint]
        a, b = shown["range_deg"]
        self._form[fields["moves"].key] = motion is not None
        self._form[fields["from_deg"].key] = float(a)
        self._form[fields["to_deg"].key] = float(b)
        for name in ("period_s", "repetitions", "ramp_s", "hold_s"):
            self._form[fields[name].key] = float(shown.get(name, DEFAULT_MOTION[joint][name]))

    def _set_gains(self, controller: str) -> None:
        config = self._controllers[controller]
        for field in GAIN_FIELDS[controller]:
            self._form[field.key] = _to_form(field, _get_path(config, _config_path(field)))

    # -- loading and saving -------------------------------------------------------------------

    def load(self, session: Session, source: str) -> None:
        """Show ``session`` in the form (refused while a session runs)."""
        data = session_to_json_data(session)
        with self._lock:
            self._check_unlocked("load another session")
            self._base = copy.deepcopy(data)
            protocol = data["protocol"]
            for joint in JOINT_NAMES:
                self._set_motion(joint, protocol.get(joint))
            subject = data["subject"]
            for key in ("height_m", "mass_kg", "sex", "anthropometry"):
                self._form[f"subject.{key}"] = _to_form(FIELDS[f"subject.{key}"], subject[key])
            self._match_preset()
            condition = data["condition"]
            self._conditions[condition["kind"]] = copy.deepcopy(condition)
            self._form["condition.kind"] = condition["kind"]
            if "severity" in condition:
                self._form["condition.severity"] = float(condition["severity"])
            controller = data["controller"]
            self._controllers[controller["name"]] = copy.deepcopy(controller)
            self._form["controller.name"] = controller["name"]
            self._set_gains(controller["name"])
            self.source = source
            self._changed()

    @property
    def session_name(self) -> str:
        """Name of the loaded (or last saved) session."""
        with self._lock:
            return str(self._base.get("name", "session"))

    def session_choices(self) -> tuple[str, ...]:
        """Labels of the session dropdown: the built-in default, then valid files."""
        with self._lock:
            return tuple(self._choices)

    def refresh_session_files(self) -> None:
        """Read the sessions folder again (valid files are offered, invalid ones named)."""
        choices = {BUILTIN_SESSION: SessionChoice(BUILTIN_SESSION, None)}
        invalid = []
        if self.sessions_dir.is_dir():
            for entry in list_sessions(self.sessions_dir):
                if entry.session is not None:
                    choices[entry.name] = SessionChoice(entry.name, entry.path)
                else:
                    invalid.append(display_name(entry.path.name))
        with self._lock:
            self._choices = choices
            self.invalid_files = tuple(invalid)

    def load_choice(self, label: str) -> Session:
        """Load a dropdown entry (the file is read and validated again)."""
        with self._lock:
            choice = self._choices.get(label)
        if choice is None:
            raise UnknownNameError("session", label, self.session_choices())
        session = paper_reproduction() if choice.path is None else load_session(choice.path)
        self.load(session, label)
        return session

    def load_upload(self, filename: str, content: bytes) -> Session:
        """Load an uploaded session file; an invalid one raises and changes nothing.

        The size is checked before anything is parsed.
        """
        source = filename[:80] or "upload"
        if len(content) > MAX_JSON_BYTES:
            raise InvalidInputError.single(
                "(file)", f"{len(content)} bytes",
                f"must be at most {MAX_JSON_BYTES} bytes (a session file is a few kB)",
                source=source,
            )
        session = session_from_data(parse_json(content, source=source), source=source)
        self.load(session, f"upload {source}")
        return session

    def export(self) -> tuple[str, bytes]:
        """File name and content of the session the form describes (it must be valid)."""
        session = self.valid_session()
        return f"{session.name}.json", dumps_json(session_to_json_data(session)).encode()

    def save_as(self, name: str, overwrite: bool = False) -> pathlib.Path:
        """Write the session as ``sessions_dir/<sanitized name>.json`` (atomically).

        Raises :class:`FileExistsError` if that file exists and ``overwrite`` is false.
        """
        session = self.valid_session()
        safe = sanitize_name(name)
        path = save_session(session, self.sessions_dir, name=safe, overwrite=overwrite)
        with self._lock:
            self._base["name"] = safe
            self.source = safe
            self._changed()
        self.refresh_session_files()
        return path

    def saved_name(self, name: str) -> str:
        """The file name ``name`` would be saved under."""
        return sanitize_name(name)

    def exists(self, name: str) -> bool:
        return (self.sessions_dir / f"{sanitize_name(name)}.json").exists()

    # -- validation ---------------------------------------------------------------------------

    def validate(self) -> Validation:
        """The session the form describes, or its problems (cached per edit)."""
        with self._lock:
            if self._validated_revision == self.edit_revision:
                return self._validation
            data, problems = self._session_data()
            session = None
            try:
                session = session_from_data(data)
            except InvalidInputError as exc:
                problems.extend(exc.problems)
            self._validation = Validation(None if problems else session, tuple(problems))
            self._validated_revision = self.edit_revision
            return self._validation

    def valid_session(self) -> Session:
        validation = self.validate()
        if validation.session is None:
            raise InvalidInputError(validation.problems)
        return validation.session

    def _session_data(self) -> tuple[dict[str, Any], list[Problem]]:
        """The session's JSON data from the form, and the inputs that are not even numbers."""
        form = self._form
        problems: list[Problem] = []
        data = copy.deepcopy(self._base)
        protocol = data.setdefault("protocol", {})
        for joint in JOINT_NAMES:
            if form[f"{joint}.moves"]:
                protocol[joint] = {
                    "range_deg": [form[f"{joint}.from_deg"], form[f"{joint}.to_deg"]],
                    "period_s": form[f"{joint}.period_s"],
                    "repetitions": _json(FIELDS[f"{joint}.repetitions"],
                                         form[f"{joint}.repetitions"], problems),
                    "ramp_s": form[f"{joint}.ramp_s"],
                    "hold_s": form[f"{joint}.hold_s"],
                }
            else:
                protocol.pop(joint, None)
        subject = data.setdefault("subject", {})
        for key in ("height_m", "mass_kg", "sex", "anthropometry"):
            subject[key] = form[f"subject.{key}"]
        kind = form["condition.kind"]
        condition = copy.deepcopy(self._conditions.get(kind, {"kind": kind}))
        if kind != "relaxed":
            condition["severity"] = form["condition.severity"]
        data["condition"] = condition
        name = form["controller.name"]
        controller = copy.deepcopy(self._controllers.get(name, {"name": name}))
        for field in GAIN_FIELDS.get(name, ()):
            value = _json(field, form[field.key], problems)
            if value is not _INVALID:
                _set_path(controller, _config_path(field), value)
        data["controller"] = controller
        return data, problems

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
        """Client id of the browser that started the current session."""
        return self._started_by

    def start(self, client_id: int | None = None) -> LiveSession:
        """Start the session the form describes, live (paced to the wall clock).

        Raises :class:`SessionStateError` if one is already running (from any browser)
        and :class:`InvalidInputError` if the form is not valid.
        """
        with self._lock:
            if self.locked:
                by = self._started_by
                who = "" if by is None else f" (started from browser {by})"
                raise SessionStateError(
                    f"a session is already running{who}: stop it before starting another"
                )
            session = self.valid_session()
            runner = self._live.start(session, self.runs_dir)
            self._runner = runner
            self._started_by = client_id
            self.run_revision += 1
            return runner

    def pause(self) -> bool:
        """Pause the running session; ``False`` if none is running."""
        runner = self._runner
        if runner is None or runner.status != Status.RUNNING:
            return False
        runner.pause()
        return True

    def resume(self) -> bool:
        runner = self._runner
        if runner is None or runner.status not in (Status.PAUSED, Status.RUNNING):
            return False
        runner.resume()
        return True

    def stop(self, reason: str = "stopped from the dashboard") -> bool:
        """Stop the session through the supervisor's safe stop."""
        runner = self._runner
        if runner is None or runner.status.finished:
            return False
        runner.stop(reason)
        return True

    def emergency_stop(self, reason: str = "emergency stop pressed on the dashboard") -> bool:
        """Safe stop at once (shortest deceleration); the reason goes into the record."""
        runner = self._runner
        if runner is None or runner.status.finished:
            return False
        runner.emergency_stop(reason)
        return True

    @property
    def torque_limit(self) -> np.ndarray:
        """The torque limits of the live (or last) session, N·m per joint."""
        runner = self._runner
        session = runner.session if runner is not None else paper_reproduction()
        return torque_limits(limits_of(session), DEFAULT_EXOSKELETON_EFFORT)

    def warm(self) -> None:
        """Start the next live session's process now, so that Start does not wait for it."""
        self._live.warm()

    def close(self, reason: str, wait_s: float) -> None:
        """Stop the live session (its record is finished) and the warm process."""
        runner = self._runner
        if runner is not None and not runner.status.finished:
            runner.stop(reason, source="dashboard")
            runner.wait(timeout=wait_s)
        self._live.close()

    # -- results ------------------------------------------------------------------------------

    def recent_runs(self, limit: int | None = 20) -> list[RunInfo]:
        """Run folders in ``runs_dir``, newest first."""
        return list_runs(self.runs_dir, limit=limit)

    def run_file(self, run_name: str, filename: str) -> bytes:
        """Content of ``filename`` (one of :data:`RUN_FILES`) of the listed run ``run_name``.

        Names are looked up, never joined into a path, so nothing outside ``runs_dir``
        can be read.
        """
        if filename not in RUN_FILES:
            raise UnknownNameError("file", filename, RUN_FILES)
        run = self._listed_run(run_name)
        path = run.path / filename
        if not (path.exists() or path.is_symlink()):
            raise InvalidInputError.single("file", filename, f"is missing from run {run_name}")
        size = path.stat().st_size if path.is_file() else 0  # anything else: read_capped says
        if size > MAX_DOWNLOAD_BYTES:
            raise InvalidInputError.single(
                "file", filename, f"is {size / 1e6:.0f} MB, too large to send to a browser "
                f"(at most {MAX_DOWNLOAD_BYTES / 1e6:.0f} MB): it is in the run folder "
                f"{run.label}")
        return read_capped(path, MAX_DOWNLOAD_BYTES)

    def _listed_run(self, label: str) -> RunInfo:
        runs = {run.label: run for run in self.recent_runs(limit=None)}
        if label not in runs:
            raise InvalidInputError.single("run", label, "must be one of the listed runs")
        return runs[label]

    def run_report(self, run_name: str) -> tuple[str, bytes]:
        """Write the report of the listed run ``run_name`` into its folder and return a
        self-contained copy (figures inlined) as ``(file name, HTML bytes)``.

        The running session's run (its report is made when it ends) and a damaged run
        (see :func:`rehab_app.recording.read_run`) are refused, saying why.
        """
        from rehab_app.report import self_contained_html, write_report

        run = self._listed_run(run_name)
        runner = self._runner
        if runner is not None and not runner.status.finished and runner.run_dir is not None \
                and runner.run_dir.name == run.path.name:
            raise SessionStateError(
                f"run {run_name} is still running: its report can be made when it ends")
        if run.damaged:
            raise InvalidInputError.single("run", run_name, f"is damaged: {run.problem}")
        path = write_report(run.path)
        return f"{sanitize_name(run_name, 'run')}-report.html", \
            self_contained_html(path).encode("utf-8")

    # -- helpers ------------------------------------------------------------------------------

    def _changed(self) -> None:
        self.edit_revision += 1
        self.form_revision += 1

    def _check_unlocked(self, what: str) -> None:
        if self.locked:
            raise SessionStateError(f"cannot {what} while a session is running")


_INVALID = object()


def _config_path(field: Field) -> str:
    return field.path.removeprefix("controller.")


def _coerce(field: Field, value: Any) -> Any:
    """A GUI value in the form's type (anything else is kept for validation to reject)."""
    if field.kind in (Kind.NUMBER, Kind.INTEGER):
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif field.kind is Kind.PER_JOINT:
        if isinstance(value, list | tuple) and len(value) == len(JOINT_NAMES):
            try:
                return tuple(float(v) for v in value)
            except (TypeError, ValueError):
                pass
    elif field.kind is Kind.FLAG:
        return bool(value)
    elif field.kind in (Kind.NUMBERS, Kind.CHOICE):
        return str(value)
    return value


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b


def _to_form(field: Field, value: Any) -> Any:
    """A session value shown in an input."""
    if field.kind in (Kind.NUMBER, Kind.INTEGER):
        return float(value)
    if field.kind is Kind.PER_JOINT:
        if isinstance(value, list | tuple):
            return tuple(float(v) for v in value)
        return (float(value),) * len(JOINT_NAMES)
    if field.kind is Kind.NUMBERS:
        values = value if isinstance(value, list | tuple) else [value]
        return ", ".join(f"{float(v):g}" for v in values)
    return value


def _json(field: Field, value: Any, problems: list[Problem]) -> Any:
    """A form value as session JSON; text that is not numbers becomes a problem."""
    if field.kind is Kind.INTEGER:
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)
        return value
    if field.kind is Kind.PER_JOINT:
        if isinstance(value, tuple) and len(set(value)) == 1:
            return value[0]
        return list(value) if isinstance(value, tuple) else value
    if field.kind is Kind.NUMBERS:
        tokens = [t for t in _NUMBER_SPLIT.split(str(value).strip()) if t]
        try:
            numbers = [float(t) for t in tokens]
        except ValueError:
            numbers = []
        if not numbers:
            problems.append(
                Problem(field.path, value, "must be numbers separated by commas")
            )
            return _INVALID
        return numbers[0] if len(numbers) == 1 else numbers
    return value


def _get_path(data: dict[str, Any], path: str) -> Any:
    node: Any = data
    for part in path.split("."):
        node = node[part]
    return node


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    parts = path.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


__all__ = [
    "BUILTIN_SESSION",
    "RUN_FILES",
    "DashboardState",
    "SessionChoice",
    "Validation",
]
