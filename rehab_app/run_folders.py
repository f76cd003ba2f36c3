"""How a run folder is listed: the one decision ``rehab-app list``, the clinic's index
(``clinic reindex``, a run added to a patient's history) and the dashboard's lists share.

A run is listed with the status its ``metrics.json`` records only if its three files are
there, each a regular file (not a folder, a FIFO, a device or a symbolic link: nothing is
opened that could block or lead elsewhere), and agree: ``session.json`` is a valid session
of its format, ``samples.csv`` has the header of the columns ``session.json`` names, and
its rows are as many as the metrics' ``steps`` (or their ``samples_recorded``: a run whose
disk filled up says how many rows it kept). Otherwise it is listed as ``damaged``,
with why (:attr:`rehab_app.recording.RunInfo.problem`). A run still being recorded, or
interrupted (``incomplete``, or no ``metrics.json`` yet), is listed as such: its rows may
be fewer than any count, and its samples may not have been begun.

The rows are counted in binary chunks (a 10-minute run's 150 MB in a fraction of a second)
and remembered while the file stays the same (:data:`COUNT_CACHE`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pathlib
import stat

from rehab_app.errors import InvalidInputError
from rehab_app.files import read_json_file
from rehab_app.metrics import Metrics
from rehab_app.recording import RunInfo, read_run
from rehab_app.session_files import session_from_data

RUN_FILES = ("session.json", "metrics.json", "samples.csv")
"""The three files of a run folder."""
COUNT_CACHE = 256
"""Row counts remembered (by file, size and modification time)."""
_CHUNK = 1 << 20


def run_state(folder: pathlib.Path) -> RunInfo:
    """The run folder as listed (see the module docstring). Never raises."""
    folder = pathlib.Path(folder)
    info = read_run(folder)
    if info.damaged:
        return info
    why = damage(folder, info.metrics)
    if why is None:
        return info
    return dataclasses.replace(info, status="damaged", metrics=Metrics(), problem=why)


def damage(folder: pathlib.Path, metrics: Metrics) -> str | None:
    """Why the files of ``folder`` disagree or cannot be trusted (``None``: they can);
    ``metrics``: its ``metrics.json`` as read."""
    running = metrics.status == "incomplete"
    for name in RUN_FILES:
        why = _not_regular(folder / name)
        if why is not None and not (running and name != "session.json"
                                    and why == "is missing"):
            return f"{name} {why}"
    try:
        record = read_json_file(folder / "session.json")
        if not isinstance(record, dict) or not isinstance(record.get("session"), dict):
            return "session.json does not hold a run's session"
        session_from_data(record["session"])
    except InvalidInputError as exc:
        return f"session.json: {exc.problems[0]}"
    columns = record.get("columns")
    if not (isinstance(columns, list) and columns and all(isinstance(c, str) for c in columns)):
        return "session.json does not name the columns of samples.csv"
    samples = folder / "samples.csv"
    if not samples.exists():  # a run being begun
        return None
    try:  # a run still recording: its header only (its rows are still coming)
        header, rows = _header_and_rows(samples, count=not running)
    except OSError as exc:
        return f"samples.csv cannot be read ({exc.strerror})"
    if header != ",".join(columns).encode():
        return "samples.csv: its header is not the columns session.json names"
    if running:
        return None
    steps = metrics.steps
    if not _count_of_rows(steps):
        return f"metrics.json: steps {steps!r} is not a count of rows"
    recorded = metrics.extra.get("samples_recorded", steps)  # fewer: the disk was full
    if not _count_of_rows(recorded) or recorded > steps:
        return f"metrics.json: samples_recorded {recorded!r} is not a count of rows"
    if rows != recorded:
        return (f"samples.csv has {rows} rows, metrics.json says {recorded} "
                + ("steps" if recorded == steps else "recorded"))
    return None


def _count_of_rows(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _not_regular(path: pathlib.Path) -> str | None:
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return "is missing"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if stat.S_ISLNK(mode):
        return "is a symbolic link, not the run's own file"
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if not stat.S_ISREG(mode):
        return "is not a regular file (a pipe or a device?)"
    return None


def _header_and_rows(path: pathlib.Path, count: bool = True) -> tuple[bytes, int]:
    """``samples.csv``'s header line and how many complete rows follow it (a partial
    last line, from a crash, is not one; not counted unless ``count``: 0)."""
    seen = os.lstat(path)
    return _read(path, seen.st_ino, seen.st_size, seen.st_mtime_ns, count)


@functools.lru_cache(maxsize=COUNT_CACHE)
def _read(path: pathlib.Path, inode: int, size: int, mtime_ns: int,
          count: bool) -> tuple[bytes, int]:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0)
                 | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # changed since it was looked at
            raise OSError(0, "not a regular file")
        first = b""
        lines = 0
        while chunk := os.read(fd, _CHUNK):
            if len(first) < 65536 and b"\n" not in first:
                first += chunk[:65536]
            lines += chunk.count(b"\n")
            if not count and b"\n" in first:
                break
    finally:
        os.close(fd)
    header, newline, _ = first.partition(b"\n")
    return (header.rstrip(b"\r") if newline else b""), max(lines - 1, 0)


def list_run_folders(runs_dir: pathlib.Path, limit: int | None = None) -> list[RunInfo]:
    """Every folder of ``runs_dir`` (hidden ones aside), newest first, as listed by
    :func:`run_state`: a folder without a ``session.json`` is listed too, as damaged."""
    runs_dir = pathlib.Path(runs_dir)
    try:
        entries = list(runs_dir.iterdir()) if runs_dir.is_dir() else []
    except OSError:
        return []
    folders = sorted((p for p in entries if p.is_dir() and not p.name.startswith(".")),
                     key=lambda p: p.name, reverse=True)
    return [run_state(p) for p in folders[:limit]]


__all__ = ["RUN_FILES", "damage", "list_run_folders", "run_state"]
