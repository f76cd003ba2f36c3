"""Session files: JSON with a ``format_version``, read and fully validated (every problem
names its field), written atomically, listed from a sessions folder."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

from pydantic import ValidationError

from rehab_app.errors import MISSING, InvalidInputError
from rehab_app.files import display_name, inside, read_json_file, write_json
from rehab_app.protocols import FORMAT_VERSION, Session
from rehab_app.session_checks import check_session
from rehab_app.validation import json_text, pydantic_problems


def session_from_data(data: Any, source: str | None = None) -> Session:
    """Validate parsed JSON as a :class:`Session`; every problem names its field."""
    if not isinstance(data, dict):
        raise InvalidInputError.single(
            "(file)", type(data).__name__, "must be a JSON object (a session)", source=source
        )
    version = data.get("format_version", MISSING)
    if version is MISSING:
        raise InvalidInputError.single(
            "format_version", MISSING, f"this software reads format_version {FORMAT_VERSION}",
            source=source,
        )
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InvalidInputError.single(
            "format_version", version, f"must be the integer {FORMAT_VERSION}", source=source
        )
    if version > FORMAT_VERSION:
        raise InvalidInputError.single(
            "format_version", version,
            f"is newer than this software reads ({FORMAT_VERSION}): upgrade rehab_app",
            source=source,
        )
    try:
        session = Session.model_validate_json(json_text(data))
    except ValidationError as exc:
        raise InvalidInputError(pydantic_problems(exc, data), source=source) from None
    try:
        check_session(session)
    except InvalidInputError as exc:  # the session's, unless it is the device profile's
        if exc.source is not None:
            raise
        raise InvalidInputError(exc.problems, source=source) from None
    return session


def load_session(path: pathlib.Path | str) -> Session:
    """Read, parse and fully validate a session file."""
    path = pathlib.Path(path)
    return session_from_data(read_json_file(path), source=str(path))


def session_to_json_data(session: Session) -> dict[str, Any]:
    """The session as JSON data; an empty title is left out, so that a session without
    one is written as it was before titles existed."""
    data = session.model_dump(mode="json", exclude_none=True)
    if not data.get("title"):
        data.pop("title", None)
    return data


def save_session(
    session: Session, folder: pathlib.Path, name: str | None = None, overwrite: bool = False
) -> pathlib.Path:
    """Write ``session`` atomically as ``folder/<name>.json`` and return the path.

    Raises :class:`FileExistsError` if the file exists and ``overwrite`` is false.
    """
    name = name if name is not None else session.name
    path = inside(pathlib.Path(folder), name, ".json")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    if session.name != name:
        session = session.model_copy(update={"name": name})
    check_session(session)
    write_json(path, session_to_json_data(session))
    return path


@dataclasses.dataclass(frozen=True)
class SessionFile:
    """One entry of a sessions folder: a valid session, or why it is not."""

    path: pathlib.Path
    session: Session | None
    error: str | None

    @property
    def name(self) -> str:
        """The file's name without ``.json``, as text that can be shown anywhere."""
        return display_name(self.path.stem)


def list_sessions(folder: pathlib.Path) -> list[SessionFile]:
    """Every ``*.json`` in ``folder``, sorted by name, each loaded or with its error."""
    entries = []
    try:
        paths = sorted(pathlib.Path(folder).glob("*.json"))
    except OSError:
        return []
    for path in paths:
        try:
            entries.append(SessionFile(path, load_session(path), None))
        except InvalidInputError as exc:
            entries.append(SessionFile(path, None, str(exc)))
    return entries
