"""Exceptions raised by rehab_app.

Every error a user can cause derives from :class:`RehabError`, and the ones about
bad input also derive from :class:`ValueError`. Their message is one line that names
the field, the value and what is allowed, so the CLI and the dashboard can show it
as it is; a traceback reaching a user is a bug.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple


class RehabError(Exception):
    """Root of every error rehab_app raises on purpose."""


class InvalidInputError(RehabError, ValueError):
    """A value from a file, the command line or the GUI is not allowed.

    Attributes:
        problems: One ``Problem`` per offending field, in the order found.
    """

    def __init__(self, problems: Sequence[Problem], source: str | None = None) -> None:
        if not problems:
            raise ValueError("InvalidInputError needs at least one problem")
        self.problems = tuple(problems)
        self.source = source
        super().__init__(self._format())

    @classmethod
    def single(
        cls, field: str, value: Any, allowed: str, source: str | None = None
    ) -> InvalidInputError:
        return cls([Problem(field, value, allowed)], source=source)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(p.field for p in self.problems)

    def _format(self) -> str:
        prefix = f"{_printable(self.source)}: " if self.source else ""
        first = str(self.problems[0])
        more = len(self.problems) - 1
        suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
        return prefix + first + suffix

    def lines(self) -> list[str]:
        """All problems, one per line (the message shows only the first)."""
        prefix = f"{_printable(self.source)}: " if self.source else ""
        return [prefix + str(p) for p in self.problems]


class Cause(NamedTuple):
    """Why a value is refused, as data: a ``kind`` (pydantic's error type, or one of
    ours, e.g. ``joint_limits``), its context (the bound, the limits, the joint…) and the
    engineer's sentence made from them. Interfaces word a problem from the kind and the
    context, never by reading the sentence."""

    kind: str
    ctx: Mapping[str, Any]
    message: str


class Problem:
    """One invalid field: where it is, what it was, and what would be accepted.

    ``allowed`` is the engineer's text; ``causes`` the same as data (one, or one per
    member of a union that refused the value: "a number, or a pair")."""

    __slots__ = ("causes", "field", "value")

    def __init__(self, field: str, value: Any, allowed: str, kind: str = "",
                 ctx: Mapping[str, Any] | None = None) -> None:
        self.field = field
        self.value = value
        self.causes: list[Cause] = [Cause(kind, dict(ctx or {}), allowed)]

    @property
    def allowed(self) -> str:
        return ", or ".join(c.message for c in self.causes)

    @property
    def kind(self) -> str:
        return self.causes[0].kind

    @property
    def ctx(self) -> Mapping[str, Any]:
        return self.causes[0].ctx

    def also(self, kind: str, ctx: Mapping[str, Any], message: str) -> None:
        """Add another member's reason (a union's), unless it says the same."""
        if all(c.message != message for c in self.causes):
            self.causes.append(Cause(kind, dict(ctx), message))

    def at(self, field: str) -> Problem:
        """The same problem, of another field (its causes kept)."""
        moved = Problem(field, self.value, "")
        moved.causes = list(self.causes)
        return moved

    def __str__(self) -> str:
        where = _printable(self.field or "(file)")
        allowed = _printable(self.allowed)
        if self.value is _MISSING:
            return f"{where}: missing; {allowed}"
        if self.value is WHOLE:
            return allowed if where == "(file)" else f"{where}: {allowed}"
        return f"{where} = {_short_repr(self.value)}: {allowed}"

    def __repr__(self) -> str:
        return f"Problem({self.field!r}, {self.value!r}, {self.allowed!r}, {self.kind!r})"


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _Missing()
MISSING = _MISSING
"""Sentinel for a required field that is absent."""

WHOLE: Any = _Missing()
"""Sentinel value of a problem with a whole group of fields (the message names them)."""


class UnknownNameError(InvalidInputError):
    """A name (controller, condition, joint, protocol…) that is not one of the known ones."""

    def __init__(self, field: str, value: str, known: Iterable[str]) -> None:
        names = sorted(known)
        allowed = (f"must be one of: {', '.join(names)}" if names
                   else "is not known (there are none yet)")
        super().__init__([Problem(field, value, allowed, "unknown_name", {"known": names})])


class UnknownPatientError(UnknownNameError):
    """A patient code the clinic does not know (the message points to the list of patients
    rather than printing every code of the clinic)."""

    def __init__(self, field: str, code: str) -> None:
        InvalidInputError.__init__(self, [Problem(
            field, WHOLE, f"no patient {code} (see `rehab-app patient list`)",
            "unknown_patient", {"code": code})])


class SessionStateError(RehabError, RuntimeError):
    """A command that the session cannot accept in its current state (e.g. Start while running)."""


class ClinicBusyError(RehabError):
    """Another program holds the clinic database's write lock: nothing was changed, try
    again."""


class RecordingError(RehabError, OSError):
    """A run folder could not be written or read."""


def _short_repr(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _printable(text: str) -> str:
    """``text`` with control characters escaped: a message may be echoed to a terminal."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(text))
