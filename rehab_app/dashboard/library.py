"""The sessions folder as the dashboard offers it: the session dropdown's entries, the
files that could not be read, an uploaded file read with the same checks, and Save as.

Plain logic: :class:`rehab_app.dashboard.state.DashboardState` decides who may load or
save, and when (it calls this under its lock, except for the file writes).
"""

from __future__ import annotations

import dataclasses
import pathlib

from rehab_app.errors import InvalidInputError, UnknownNameError
from rehab_app.files import MAX_JSON_BYTES, display_name, parse_json, sanitize_name
from rehab_app.protocols import Session, describe, paper_reproduction
from rehab_app.session_files import list_sessions, load_session, save_session, session_from_data

BUILTIN_SESSION = "paper-reproduction (built-in)"
"""Dropdown entry of the embedded default session."""


@dataclasses.dataclass(frozen=True)
class SessionChoice:
    """One entry of the session dropdown: the built-in default or a file."""

    label: str
    path: pathlib.Path | None


class SessionLibrary:
    """The session files of ``sessions_dir`` (Save as writes there and nowhere else)."""

    def __init__(self, sessions_dir: pathlib.Path | str) -> None:
        self.sessions_dir = pathlib.Path(sessions_dir)
        self.choices: dict[str, SessionChoice] = {}
        """The dropdown's entries by label: the built-in default, then valid files."""
        self.invalid_files: tuple[str, ...] = ()
        self.refresh()

    def refresh(self) -> None:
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
        self.choices = choices
        self.invalid_files = tuple(invalid)

    def read(self, label: str) -> Session:
        """The session of a dropdown entry (the file is read and validated again)."""
        choice = self.choices.get(label)
        if choice is None:
            raise UnknownNameError("session", label, tuple(self.choices))
        return paper_reproduction() if choice.path is None else load_session(choice.path)

    @staticmethod
    def read_upload(filename: str, content: bytes) -> tuple[Session, str]:
        """An uploaded session file and what to call where it came from; an invalid one
        raises with every problem. The size is checked before anything is parsed."""
        source = display_name(filename[:80]) or "upload"
        if len(content) > MAX_JSON_BYTES:
            raise InvalidInputError.single(
                "(file)", f"{len(content)} bytes",
                f"must be at most {MAX_JSON_BYTES} bytes (a session file is a few kB)",
                source=source,
            )
        session = session_from_data(parse_json(content, source=source), source=source)
        return session, f"upload {source}"

    def save(self, session: Session, name: str, overwrite: bool = False) -> tuple[Session,
                                                                                   pathlib.Path]:
        """Write ``session`` as ``sessions_dir/<sanitized name>.json`` (atomically), with
        ``name`` as its title and its description made again from its values; returns
        the session as written and its path. The folder is read again.

        Raises :class:`FileExistsError` if that file exists and ``overwrite`` is false.
        """
        session = session.with_changes(name=sanitize_name(name), title=str(name),
                                       description=describe(session))
        path = save_session(session, self.sessions_dir, overwrite=overwrite)
        self.refresh()
        return session, path

    def label_of(self, path: pathlib.Path, default: str) -> str:
        """The dropdown entry of the file at ``path`` (``default`` if none is)."""
        return next((label for label, choice in self.choices.items()
                     if choice.path is not None and choice.path.resolve() == path), default)


__all__ = ["BUILTIN_SESSION", "SessionChoice", "SessionLibrary"]
