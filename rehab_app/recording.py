"""Crash-safe session records and their metrics.

Each run is a folder (default ``runs/<timestamp>-<name>/``) with

- ``session.json``: the fully resolved session, software versions, seed, the columns;
- ``samples.csv``: one row per step (:data:`rehab_app.engine.layout.LAYOUT`), handed to
  the operating system at least every :data:`FLUSH_EVERY_S` of simulated time, so a
  crash loses at most that;
- ``metrics.json``: written when the run starts with ``"status": "incomplete"`` and
  replaced atomically at the end with the final metrics.

A run whose ``metrics.json`` still says ``incomplete`` was interrupted (killed, power
loss); its ``samples.csv`` is readable up to its last complete line.

A full disk cannot take the record's end away: when the run starts, :data:`RESERVE_BYTES`
are set aside in the folder (``.reserve``), released just before the final
``metrics.json`` is written. ``samples.csv`` is cut back to its last complete row if a
write fails part-way, and the final metrics say how many rows it holds
(``samples_recorded``), why it stops there, and what the run's last row was
(``last_sample``: how the safe stop left the arm).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import errno
import math
import os
import pathlib
import platform
from typing import Any

import numpy as np

from rehab_app.engine.kernels.text import format_rows
from rehab_app.engine.layout import LAYOUT
from rehab_app.errors import InvalidInputError, RecordingError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import (
    check_name,
    display_name,
    printable,
    read_json_file,
    sanitize_name,
    write_json,
)
from rehab_app.metrics import Metrics, MetricsError
from rehab_app.version import VERSION

FLUSH_EVERY_S = 0.25
"""Samples reach the operating system at least this often (simulated time)."""

RESERVE_BYTES = 64 * 1024
"""Space set aside when a run starts for its final ``metrics.json`` (a few kB, more with
many events; beyond this the events are shortened to fit)."""

RESERVE_NAME = ".reserve"

KEPT_EVENTS = 20
"""A ``metrics.json`` that does not fit the reserve keeps this many first and last events."""


def metrics_summary(m: np.void, dt_s: float, steady_after_s: float) -> dict[str, Any]:
    """The reported metrics from a :data:`rehab_app.engine.kernels.metrics.METRICS`
    record: per-joint lists in joint order, angles in degrees, torques in N·m; tracking
    over the rows where the protocol moves, and the time held paused (``paused_s``) in
    how many pauses (``pauses``: each time the arm came to a halt paused, so a pause
    resumed before it halted is not one)."""
    steps = max(int(m["steps"]), 1)
    all_steps = max(int(m["all_steps"]), 1)
    steady = int(m["steady_steps"])
    rmse_steady = (np.degrees(np.sqrt(m["sq_error_steady"] / steady)) if steady
                   else np.full(len(JOINT_NAMES), np.nan))
    return {
        "rmse_deg": _list(np.degrees(np.sqrt(m["sq_error"] / steps))),
        "rmse_steady_deg": _list(rmse_steady),
        "steady_after_s": steady_after_s,
        "max_abs_error_deg": _list(np.degrees(m["max_abs_error"])),
        "first_cycle_max_error_deg": _list(np.degrees(m["max_abs_error_first"])),
        "peak_torque_nm": _list(m["peak_torque"]),
        "rms_torque_nm": _list(np.sqrt(m["sq_torque"] / all_steps)),
        "chattering_nm_per_s": _list(m["torque_variation"] / (all_steps * dt_s)),
        "chattering_rms_nm": _list(np.sqrt(m["sq_alternating"] / all_steps)),
        "energy_j": _list(m["energy"]),
        "paused_s": round(int(m["paused_steps"]) * dt_s, 6),
        "pauses": int(m["pauses"]),
        "range_reached_deg": [[lo, hi] for lo, hi in zip(_list(np.degrees(m["q_min"])),
                                                        _list(np.degrees(m["q_max"])),
                                                        strict=True)],
        "resistance_nm": _list(m["abs_tau_hum"] / all_steps),
        "protocol_t_s": round(float(m["last_t_protocol"]), 6),
    }


def _list(a: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(x) else round(float(x), 6) for x in a]


def software_versions() -> dict[str, str]:
    import numba
    import numpy
    import pinocchio
    import pydantic

    return {
        "rehab_app": VERSION,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "pinocchio": pinocchio.__version__,
        "pydantic": pydantic.__version__,
        "platform": platform.platform(),
    }


def new_run_dir(runs_dir: pathlib.Path, name: str) -> pathlib.Path:
    """A new, empty ``runs_dir/<timestamp>-<name>`` (suffixed if it exists)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-{sanitize_name(name)}"
    runs_dir = pathlib.Path(runs_dir)
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
        for k in range(1, 1000):
            path = runs_dir / (base if k == 1 else f"{base}-{k}")
            try:
                path.mkdir()
                return path
            except FileExistsError:
                continue
    except OSError as exc:
        raise RecordingError(f"cannot create a run folder in {runs_dir}: {exc}") from None
    raise RecordingError(f"too many runs named {base} in {runs_dir}")


class RunRecorder:
    """Writes one run folder as the session goes (see the module docstring).

    Rows are formatted as they come and handed to the operating system once
    ``flush_rows`` of them are waiting (and at the end).
    """

    def __init__(self, run_dir: pathlib.Path, session_data: dict[str, Any],
                 flush_rows: int) -> None:
        self.run_dir = pathlib.Path(run_dir)
        self.started_at = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
        self.flush_rows = max(1, flush_rows)
        self._reserve = self.run_dir / RESERVE_NAME
        try:
            self._start(session_data)
        except OSError as exc:  # nothing has moved yet: no half-made run folder is left
            for name in ("samples.csv", RESERVE_NAME, "metrics.json", "session.json"):
                with contextlib.suppress(OSError):
                    (self.run_dir / name).unlink()
            with contextlib.suppress(OSError):
                self.run_dir.rmdir()
            why = "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or exc)
            raise RecordingError(f"cannot start the record in {self.run_dir}: {why}") from None

    def _start(self, session_data: dict[str, Any]) -> None:
        write_json(
            self.run_dir / "session.json",
            {
                "session": session_data,
                "software": software_versions(),
                "seed": session_data.get("seed", 0),
                "started_at": self.started_at,
                "columns": list(LAYOUT.columns),
                "units": {c: LAYOUT.unit(c) for c in LAYOUT.columns},
            },
        )
        write_json(self.run_dir / "metrics.json", {"status": "incomplete"})
        _reserve_space(self._reserve, RESERVE_BYTES)
        self._csv = open(self.run_dir / "samples.csv", "wb", buffering=0)  # noqa: SIM115
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self._on_disk = 0  # bytes of samples.csv that end with a complete row
        self.rows = 0  # rows handed to write()
        self.rows_on_disk = 0  # rows in samples.csv
        self._write_all(LAYOUT.header().encode())

    def write(self, rows: np.ndarray) -> None:
        """Append rows (shape ``(k, LAYOUT.width)``)."""
        if len(rows) == 0:
            return
        self._pending.append(format_rows(np.ascontiguousarray(rows)))
        self._pending_rows += len(rows)
        self.rows += len(rows)
        if self._pending_rows >= self.flush_rows:
            self.flush()

    def flush(self) -> None:
        """Hand the waiting rows to the operating system; if that fails (a full disk),
        ``samples.csv`` is cut back to its last complete row and the error raised."""
        if self._pending:
            data = b"".join(p.tobytes() for p in self._pending)
            rows = self._pending_rows
            self._pending.clear()
            self._pending_rows = 0
            self._write_all(data)
            self.rows_on_disk += rows

    def _write_all(self, data: bytes) -> None:
        fd = self._csv.fileno()
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(fd, view):]
        except BaseException:
            with contextlib.suppress(OSError):  # never half a row (truncating needs no space)
                os.ftruncate(fd, self._on_disk)
            raise
        self._on_disk += len(data)

    def close_samples(self) -> None:
        """Write what is waiting and close ``samples.csv``, synced to disk (the error of a
        write that failed is raised once the file is closed)."""
        if not self._csv.closed:
            try:
                self.flush()
                os.fsync(self._csv.fileno())
            finally:
                self._csv.close()

    def finish(self, metrics: Metrics) -> None:
        """Close the samples (see :meth:`close_samples`) if still open, release the reserve
        and replace ``metrics.json`` (its events shortened if even the reserve is not
        enough)."""
        try:
            self.close_samples()
        finally:
            with contextlib.suppress(FileNotFoundError):
                self._reserve.unlink()
            data = metrics.to_json()
            try:
                write_json(self.run_dir / "metrics.json", data)
            except OSError:
                write_json(self.run_dir / "metrics.json", _shortened(data))


def _reserve_space(path: pathlib.Path, size: int) -> None:
    """A file of ``size`` bytes that really holds its blocks (none if there is no room
    for them: the error is raised)."""
    try:
        with open(path, "wb") as f:
            try:
                os.posix_fallocate(f.fileno(), 0, size)
            except (AttributeError, OSError) as exc:
                if isinstance(exc, OSError) and exc.errno not in (errno.EINVAL,
                                                                  errno.EOPNOTSUPP):
                    raise
                f.write(bytes(size))  # a file system that cannot preallocate
            f.flush()
    except BaseException:
        with contextlib.suppress(OSError):
            path.unlink()
        raise


def _shortened(data: dict[str, Any]) -> dict[str, Any]:
    """``metrics.json`` data with only the first and last :data:`KEPT_EVENTS` events and
    warnings (a note says how many were left out)."""
    out = dict(data)
    for key in ("events", "warnings"):
        items = list(data.get(key) or [])
        if len(items) > 2 * KEPT_EVENTS:
            said = f"{len(items) - 2 * KEPT_EVENTS} {key} left out: the disk was full"
            t_s = items[KEPT_EVENTS].get("t_s")
            note = ({"t_s": t_s, "kind": "note", "detail": said, "source": ""}
                    if key == "events" else {"t_s": t_s, "message": said})
            out[key] = [*items[:KEPT_EVENTS], note, *items[-KEPT_EVENTS:]]
    return out


@dataclasses.dataclass(frozen=True)
class RunInfo:
    """A run folder as found on disk.

    Attributes:
        path: The folder.
        label: Its name as text that can be shown anywhere (escaped).
        name: The session's title, or its name if it has none (the folder's label if
            neither can be read).
        status: ``completed``, ``stopped``, ``fault``, ``incomplete`` (interrupted) or
            ``damaged`` (its ``metrics.json`` cannot be trusted: ``problem`` says why).
        metrics: The metrics (nothing set if damaged).
        problem: Why the run is damaged, or ``None``.
        patient: The code of the patient the run was for ("" for a demo run).
        started_at: When it started (ISO 8601), if recorded.
    """

    path: pathlib.Path
    name: str
    status: str
    metrics: Metrics
    problem: str | None = None
    label: str = ""
    patient: str = ""
    started_at: str = ""

    @property
    def title(self) -> str:
        """What a list of runs shows: patient (or demo), date and time, session."""
        when = self.started_at[:16].replace("T", " ") if self.started_at else self.label
        return f"{self.patient or 'demo'} · {when} · {self.name}"

    @property
    def complete(self) -> bool:
        return self.status not in ("incomplete", "damaged")

    @property
    def damaged(self) -> bool:
        return self.problem is not None


def read_run(path: pathlib.Path) -> RunInfo:
    """Read a run folder's metrics: ``incomplete`` if it was interrupted, ``damaged``
    (with why) if they cannot be trusted. Never raises."""
    path = pathlib.Path(path)
    label = display_name(path.name)
    metrics_path = path / "metrics.json"
    problem = None
    metrics = Metrics()
    if metrics_path.exists():
        try:
            metrics = Metrics.from_json(read_json_file(metrics_path))
        except InvalidInputError as exc:
            problem = f"metrics.json: {exc.problems[0]}"
        except MetricsError as exc:
            problem = printable(str(exc))
    name = label
    about: dict[str, str] = {}
    with contextlib.suppress(InvalidInputError, KeyError, TypeError, AttributeError):
        record = read_json_file(path / "session.json")
        session = record["session"]
        for key, value in (("patient", session.get("patient")),
                           ("started_at", record.get("started_at"))):
            if isinstance(value, str):
                about[key] = printable(value)[:40]
        session_name = session.get("title") or session["name"]
        if isinstance(session_name, str):
            name = printable(session_name)
    if problem is not None:
        return RunInfo(path, name, "damaged", Metrics(), problem=problem, label=label, **about)
    return RunInfo(path, name, metrics.status, metrics, label=label, **about)


def list_runs(runs_dir: pathlib.Path, limit: int | None = None) -> list[RunInfo]:
    """Run folders in ``runs_dir`` (those with a ``session.json``), newest first; damaged
    ones included, as such."""
    runs_dir = pathlib.Path(runs_dir)
    try:
        entries = list(runs_dir.iterdir()) if runs_dir.is_dir() else []
    except OSError:
        return []
    folders = sorted((p for p in entries if p.is_dir() and (p / "session.json").exists()),
                     key=lambda p: p.name, reverse=True)
    return [read_run(p) for p in folders[:limit]]


def load_samples(run_dir: pathlib.Path) -> dict[str, np.ndarray]:
    """``samples.csv`` of a run as columns (a partial last line of a crashed run is skipped)."""
    path = pathlib.Path(run_dir) / "samples.csv"
    if not path.is_file():
        raise InvalidInputError.single("(file)", str(path), "is not a regular file")
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
        lines = [line for line in f if line.endswith("\n") and line.count(",") == len(header) - 1]
    data = np.empty((0, len(header))) if not lines else np.loadtxt(lines, delimiter=",", ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


__all__ = [
    "FLUSH_EVERY_S",
    "RunInfo",
    "RunRecorder",
    "check_name",
    "list_runs",
    "load_samples",
    "metrics_summary",
    "new_run_dir",
    "read_run",
]
