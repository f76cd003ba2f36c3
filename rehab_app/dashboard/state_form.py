"""The dashboard state's form and its persistence: the inputs' values and their
validation (:mod:`rehab_app.dashboard.form`), loading a session into the form (a
dropdown entry, an upload), Download and Save as (:mod:`rehab_app.dashboard.library`).
"""

from __future__ import annotations

import pathlib
import threading
from typing import TYPE_CHECKING, Any

from rehab_app.dashboard.fields import FIELDS
from rehab_app.dashboard.form import Form, Validation
from rehab_app.dashboard.library import SessionLibrary
from rehab_app.errors import InvalidInputError, UnknownNameError
from rehab_app.files import dumps_json, sanitize_name
from rehab_app.protocols import Session
from rehab_app.session_files import session_to_json_data

if TYPE_CHECKING:
    from rehab_app.dashboard.control import Control
    from rehab_app.dashboard.desk import Desk


class FormState:
    """The form, what it describes, and the sessions it is loaded from and saved to.

    Part of :class:`~rehab_app.dashboard.state.DashboardState`, which holds what these
    methods use (its lock, form, components) and the checks of who may act (``_check``).
    """

    _lock: threading.RLock
    _form: Form
    control: Control
    desk: Desk
    library: SessionLibrary
    sessions_dir: pathlib.Path
    source: str
    edited_by: int | None
    shows_run: bool
    shown_revision: int

    if TYPE_CHECKING:
        @property
        def locked(self) -> bool: ...

        @property
        def live_gain_keys(self) -> frozenset[str]: ...

        def _check(self, by: int | None, what: str) -> None: ...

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
            if self.desk.patient is not None:  # what runs is the patient's body
                self._form.show_subject(self.desk.patient.subject())
            self.source = source
            self.shows_run = False
            self.shown_revision += 1

    def session_choices(self) -> tuple[str, ...]:
        """Labels of the session dropdown: the built-in default, then valid files."""
        with self._lock:
            return tuple(self.library.choices)

    @property
    def invalid_files(self) -> tuple[str, ...]:
        """The files of the sessions folder that are not valid sessions."""
        return self.library.invalid_files

    def refresh_session_files(self) -> None:
        """Read the sessions folder again (see :meth:`SessionLibrary.refresh`)."""
        self.library.refresh()

    def load_choice(self, label: str, by: int | None = None) -> Session:
        """Load a dropdown entry (the file is read and validated again)."""
        with self._lock:
            self._check(by, "load another session")
        session = self.library.read(label)
        self.load(session, label, by)
        return session

    def load_upload(self, filename: str, content: bytes, by: int | None = None) -> Session:
        """Load an uploaded session file; an invalid one raises (with every problem) and
        changes nothing. The size is checked before anything is parsed."""
        with self._lock:
            self._check(by, "load another session")
        session, source = self.library.read_upload(filename, content)
        self.load(session, source, by)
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
        session, path = self.library.save(session, name, overwrite=overwrite)
        with self._lock:
            self._form.mark_saved(session.name, data, title=session.title,
                                  description=session.description)
            self.source = self.library.label_of(path, session.name)
        return path

    def saved_name(self, name: str) -> str:
        """The file name ``name`` would be saved under."""
        return sanitize_name(name)

    def exists(self, name: str) -> bool:
        return (self.sessions_dir / f"{sanitize_name(name)}.json").exists()


__all__ = ["FormState"]
