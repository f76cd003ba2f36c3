"""Safe file handling: atomic writes, sanitized names, paths kept inside their folder,
and JSON reading that rejects what Python's ``json`` would quietly accept.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pathlib
import re
import stat
import tempfile
import unicodedata
from typing import Any

from rehab_app.errors import WHOLE, InvalidInputError, Problem

MAX_JSON_BYTES = 1_000_000
"""Largest protocol/session file accepted (real ones are a few kB)."""

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_RESERVED = {
    "con", "prn", "aux", "nul",
    *(f"com{i}" for i in range(1, 10)),
    *(f"lpt{i}" for i in range(1, 10)),
}  # fmt: skip
NAME_RULE = (
    "must be 1-64 characters of letters, digits, '.', '_' or '-', starting with a letter "
    "or digit (no '/', '..', spaces or control characters)"
)


def is_reserved(name: str) -> bool:
    """Device names that Windows refuses as file names (``nul``, ``com1.json``…)."""
    return name.split(".")[0].lower() in _RESERVED


def check_name(name: str, field: str = "name") -> str:
    """Return ``name`` if it is safe as a file name, else raise :class:`InvalidInputError`."""
    if not isinstance(name, str) or not NAME_RE.fullmatch(name) or ".." in name \
            or is_reserved(name):
        raise InvalidInputError.single(field, name, NAME_RULE)
    return name


_LATIN_LETTERS = str.maketrans({
    "ß": "ss", "ẞ": "SS", "æ": "ae", "Æ": "AE", "œ": "oe", "Œ": "OE", "ø": "o", "Ø": "O",
    "đ": "d", "Đ": "D", "ł": "l", "Ł": "L", "þ": "th", "Þ": "Th", "ð": "d", "Ð": "D",
})
"""Latin letters that Unicode does not decompose into a base letter and accents."""


def transliterate(text: str) -> str:
    """``text`` with accented Latin letters as plain ones: ``"séance"`` → ``"seance"``,
    ``"Müller"`` → ``"Muller"``, ``"ß"`` → ``"ss"`` (compatibility forms such as ``ﬁ`` or
    full-width letters become their plain letters too). Other scripts are left as they
    are."""
    decomposed = unicodedata.normalize("NFKD", str(text).translate(_LATIN_LETTERS))
    return "".join(c for c in decomposed if not unicodedata.combining(c))


def sanitize_name(text: str, fallback: str = "session") -> str:
    """A safe file name made from free text (e.g. a title typed in the dashboard).

    Accented Latin letters lose their accents first (:func:`transliterate`:
    ``"Mme Dupont séance 1"`` → ``Mme-Dupont-seance-1``); then characters outside
    ``[A-Za-z0-9._-]`` (spaces, other scripts, symbols) become ``-``, NUL characters are
    dropped, leading dots and dashes go and ``..`` collapses; the result is cut to 64
    characters. Returns ``fallback`` if nothing usable is left or the name is one that
    Windows reserves (``con``, ``nul``, ``com1``…).
    """
    cleaned = transliterate(str(text).replace("\x00", ""))
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "-", cleaned).strip("-.")
    cleaned = re.sub(r"\.{2,}", ".", cleaned)[:64].rstrip("-.")
    if not cleaned or is_reserved(cleaned):
        return fallback
    return cleaned


def inside(folder: pathlib.Path, name: str, suffix: str = "") -> pathlib.Path:
    """``folder/name+suffix``, refusing any result that would not be directly in ``folder``."""
    check_name(name)
    folder = folder.resolve()
    path = (folder / f"{name}{suffix}").resolve()
    if path.parent != folder:
        raise InvalidInputError.single("name", name, "must stay inside " + str(folder))
    return path


def atomic_write_text(path: pathlib.Path, text: str) -> None:
    """Replace ``path`` with ``text`` so that readers see the old or the new file, never half."""
    atomic_write_bytes(path, text.encode("utf-8"))


def umask() -> int:
    """The process's file-mode creation mask (read from ``/proc`` where it can be, which
    changes nothing; else set and restored at once)."""
    with contextlib.suppress(OSError, ValueError):
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def new_file_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` less the user's umask."""
    return 0o666 & ~umask()


def atomic_write_bytes(path: pathlib.Path, data: bytes) -> None:
    """Like :func:`atomic_write_text`. The file gets the mode any new file gets (the
    user's umask), not the temporary file's private 0600."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), new_file_mode())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def dumps_json(data: Any) -> str:
    """Indented JSON with lists of numbers (or of true/false/null) kept on one line;
    NaN and inf are refused. Built from the data, never by editing the text, so strings
    are written exactly as they are."""
    return _dump(data, 0) + "\n"


def _dump(value: Any, level: int) -> str:
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(value, dict) and value:
        items = (f"{inner}{json.dumps(str(k), ensure_ascii=False)}: {_dump(v, level + 1)}"
                 for k, v in value.items())
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list | tuple) and value:
        if all(v is None or isinstance(v, bool | int | float) for v in value):
            return "[" + ", ".join(_scalar(v) for v in value) + "]"
        return "[\n" + ",\n".join(f"{inner}{_dump(v, level + 1)}" for v in value) + \
            f"\n{pad}]"
    return _scalar(value)


def _scalar(value: Any) -> str:
    return json.dumps(value, allow_nan=False, ensure_ascii=False)


def write_json(path: pathlib.Path, data: Any) -> None:
    """Atomically write ``data`` as indented JSON (NaN and inf are refused)."""
    atomic_write_text(path, dumps_json(data))


MAX_INTEGER_DIGITS = 30
"""Longest integer literal accepted (Python refuses more than 4300 digits, with a traceback)."""


class _Object(dict):
    """A JSON object that remembers the keys it saw twice."""

    duplicates: tuple[str, ...] = ()


class _Bad:
    """A JSON value refused while parsing (kept to name its field afterwards)."""

    def __init__(self, text: str, why: str) -> None:
        self.text = text
        self.why = why


def _pairs(pairs: list[tuple[str, Any]]) -> _Object:
    obj = _Object()
    seen = []
    for key, value in pairs:
        if key in obj:
            seen.append(key)
        obj[key] = value
    obj.duplicates = tuple(seen)
    return obj


def _constant(name: str) -> _Bad:
    return _Bad(name, "must be a finite number (NaN and Infinity are not JSON numbers)")


def _float(text: str) -> float | _Bad:
    value = float(text)
    return value if math.isfinite(value) else _Bad(text, "is too large a number")


def _int(text: str) -> int | _Bad:
    if len(text.lstrip("-")) > MAX_INTEGER_DIGITS:
        return _Bad(text[:12] + "…", f"must have at most {MAX_INTEGER_DIGITS} digits")
    return int(text)


def _is_unicode(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _refusals(node: Any, path: str, out: list[Problem]) -> None:
    """The values refused while parsing, each with its field path."""
    if isinstance(node, _Bad):
        out.append(Problem(path or "(file)", node.text, node.why))
    elif isinstance(node, str):
        if not _is_unicode(node):
            out.append(Problem(path or "(file)", WHOLE, "must be Unicode text (it holds a "
                                                        "lone surrogate, \\ud800–\\udfff)"))
    elif isinstance(node, dict):
        for key in getattr(node, "duplicates", ()):
            field = f"{path}.{key}" if path else key
            out.append(Problem(field, WHOLE, "appears twice in the same object (a JSON key "
                                             "may appear once: which would count?)"))
        for key, value in node.items():
            field = f"{path}.{key}" if path else str(key)
            if not _is_unicode(key):
                out.append(Problem(field, WHOLE, "is not Unicode text (a lone surrogate)"))
                continue
            _refusals(value, field, out)
    elif isinstance(node, list):
        for k, value in enumerate(node):
            _refusals(value, f"{path}[{k}]", out)


def parse_json(data: bytes | str, source: str | None = None) -> Any:
    """Parse JSON strictly: size-capped, UTF-8; duplicate keys, ``NaN``/``Infinity``,
    numbers beyond float range and integers of more than :data:`MAX_INTEGER_DIGITS` digits
    refused, each naming its field."""
    if len(data) > MAX_JSON_BYTES:
        raise InvalidInputError.single(
            "(file)", f"{len(data)} bytes", f"must be at most {MAX_JSON_BYTES} bytes",
            source=source,
        )
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidInputError.single(
                "(file)", f"byte {exc.start}", "must be UTF-8 text (JSON)", source=source
            ) from None
    try:
        parsed = json.loads(data, object_pairs_hook=_pairs, parse_constant=_constant,
                            parse_float=_float, parse_int=_int)
    except json.JSONDecodeError as exc:
        raise InvalidInputError.single(
            "(file)", f"line {exc.lineno} column {exc.colno}",
            f"must be valid JSON ({exc.msg})", source=source,
        ) from None
    except RecursionError:
        raise InvalidInputError.single(
            "(file)", "nesting", "must not be nested this deeply", source=source
        ) from None
    problems: list[Problem] = []
    _refusals(parsed, "", problems)
    if problems:
        raise InvalidInputError(problems, source=source)
    return parsed


def read_capped(path: pathlib.Path, limit: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them (checked while
    reading: a file that grows, or lies about its size, cannot exceed it). A FIFO, a
    device or a folder is refused without waiting for it."""
    source = str(path)

    def refused(why: str) -> InvalidInputError:
        return InvalidInputError.single("(file)", WHOLE, why, source=source)

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise refused("no such file") from None
    except PermissionError:
        raise refused("is not readable") from None
    except OSError as exc:
        raise refused(f"cannot be opened ({exc.strerror})") from None
    try:
        kind = os.fstat(fd).st_mode
        if stat.S_ISDIR(kind):
            raise refused("is a folder, not a file")
        if not stat.S_ISREG(kind):
            raise refused("is not a regular file (a pipe or a device?)")
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > limit:
            raise refused(f"must be at most {limit} bytes (it has more)")
        return b"".join(chunks)
    except OSError as exc:
        raise refused(f"cannot be read ({exc.strerror})") from None
    finally:
        os.close(fd)


def read_json_file(path: pathlib.Path) -> Any:
    """Read and strictly parse a JSON file, with errors naming the file."""
    path = pathlib.Path(path)
    return parse_json(read_capped(path), source=str(path))


def display_name(name: str) -> str:
    """A file name as text that can be shown anywhere: bytes that are not UTF-8 (kept by
    the operating system as surrogates) and control characters escaped."""
    text = name.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return printable(text)


def printable(text: str) -> str:
    """``text`` with control characters (a terminal's escape sequences) escaped."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)
