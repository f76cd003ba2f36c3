"""The runner's bookkeeping of each arm of a batch: its run folder and record, the rows
kept for its result, what happened to it (events, warnings, the reason it ended) and the
:class:`~rehab_app.engine.results.SessionResult` it ends with.

An :class:`ArmBook` reads the arm's rows and records after the kernels have written them;
it never changes what the loop does (the runner turns a record that fails into a fault).
"""

from __future__ import annotations

import errno
import pathlib
from typing import Any

import numpy as np

from rehab_app.device import limits_of
from rehab_app.engine.kernels import safety as fault_codes
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.model import first_cycle_s
from rehab_app.engine.results import Event, SessionResult, Status
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import DURATION_REACHED, Metrics
from rehab_app.protocols import Session
from rehab_app.recording import RunRecorder, metrics_summary, new_run_dir
from rehab_app.safety import buzz_warning, fault_message
from rehab_app.session_files import session_to_json_data

_ASKED_FOR = frozenset({fault_codes.STOP_REQUESTED, fault_codes.EMERGENCY_STOP_REQUESTED,
                        fault_codes.EXTERNAL_FAULT})
"""Fault codes of a safe stop that was asked for (its reason is the request's)."""

_ENDING_A_STOP = frozenset({fault_codes.NOT_AT_REST, fault_codes.SIMULATION_UNSTABLE,
                            fault_codes.REST_NOT_CONFIRMED})
"""Faults that can end a safe stop already under way."""


PROTOCOL_ENDED_MOVING = "the protocol ended with the arm moving: safe stop to rest"
"""The event of a completed protocol whose arm was not at rest at its end."""


def record_incomplete(exc: Exception) -> str:
    """The reason of a record that could not be written."""
    if isinstance(exc, OSError):
        if exc.errno == errno.ENOSPC:
            return "record incomplete: disk full"
        return f"record incomplete: {exc.strerror or exc}"
    return f"record incomplete: internal error: {type(exc).__name__}: {exc}"


class ArmBook:
    """The bookkeeping of arm ``index`` (running ``session`` at step ``dt_s``)."""

    def __init__(self, index: int, session: Session, dt_s: float) -> None:
        self.index = index
        self.session = session
        self.dt_s = dt_s
        self.limits = limits_of(session)  # the device's, tightened by the session
        self.recorder: RunRecorder | None = None
        self.run_dir: pathlib.Path | None = None
        self.kept: list[np.ndarray] = []
        self.last_row: np.ndarray | None = None  # the latest row, recorded or not
        self.recorded = 0  # steps whose rows have been handed on
        self.chunk_start = 0  # this arm's step count when the last chunk began
        self.reason: str | None = None
        self.stop_reason = ""  # of the last Stop or emergency stop asked for
        self.stopped_at_s: float | None = None
        self.fault_seen = (fault_codes.NO_FAULT, -1.0)
        self.events: list[Event] = []
        self.warnings: list[tuple[float, str]] = []
        self.buzz_seen = [np.nan] * len(JOINT_NAMES)  # time of each joint's last buzz warning
        self.record_error: str | None = None
        self.result: SessionResult | None = None

    def open_record(self, runs_dir: pathlib.Path, flush_rows: int) -> None:
        """Create the arm's run folder in ``runs_dir`` and start its record."""
        self.run_dir = new_run_dir(runs_dir, self.session.name)
        self.recorder = RunRecorder(self.run_dir, session_to_json_data(self.session),
                                    flush_rows)

    def new_rows(self, block: np.ndarray, steps: int) -> np.ndarray | None:
        """The arm's rows in ``block`` (the last chunk's) not handed on yet, now that it
        has run ``steps`` steps; ``None`` if there are none."""
        if steps <= self.recorded:
            return None
        rows = block[self.recorded - self.chunk_start:steps - self.chunk_start, self.index]
        self.recorded = steps
        return rows

    def hand_on(self, rows: np.ndarray, keep: bool) -> str | None:
        """Write ``rows`` to the record and, if ``keep``, keep them for the result; the
        reason if the record failed just now (also kept as :attr:`record_error`), else
        ``None``."""
        failed: str | None = None
        if self.recorder is not None and self.record_error is None:
            try:
                self.recorder.write(rows)
            except Exception as exc:  # stop recording; the runner stops the arm safely
                failed = self.record_error = record_incomplete(exc)
        if keep:
            self.kept.append(rows.copy())
        if len(rows):
            self.last_row = rows[-1].copy()
        return failed

    def notice(self, fault: np.void, supervisor: np.void) -> None:
        """Note a fault or stop that started in the last chunk (``fault``: the arm's
        :data:`rehab_app.engine.kernels.safety.FAULT` record) and the buzz warnings the
        supervisor gave (``supervisor``: its ``SUPERVISOR_STATE``)."""
        for j, t_s in enumerate(supervisor["buzz_warning_t"]):
            if np.isfinite(t_s) and t_s != self.buzz_seen[j]:
                self.buzz_seen[j] = float(t_s)
                self.warn(float(t_s), buzz_warning(j, float(supervisor["buzz_warning_rms"][j]),
                                                   self.limits))
        key = (int(fault["code"]), float(fault["t_s"]))
        if key[0] == fault_codes.NO_FAULT or key == self.fault_seen:
            return
        self.fault_seen = key
        if key[0] in _ASKED_FOR:
            self.reason = self.stop_reason
            self.stopped_at_s = key[1]
        elif key[0] == fault_codes.DURATION_REACHED:
            self.reason = DURATION_REACHED
            self.stopped_at_s = key[1]
            self.events.append(Event(key[1], "stop", DURATION_REACHED))
        elif key[0] == fault_codes.PAUSE_TOO_LONG:  # a stop, not a fault
            self.reason = fault_message(fault, self.limits, self.dt_s)
            self.stopped_at_s = key[1]
            self.events.append(Event(key[1], "stop", self.reason))
        elif key[0] == fault_codes.PROTOCOL_ENDED_MOVING:  # completed once at rest
            self.events.append(Event(key[1], "stop", PROTOCOL_ENDED_MOVING))
        elif key[0] in _ENDING_A_STOP and self.reason is not None:
            # The stop under way could not finish: say both.
            message = fault_message(fault, self.limits, self.dt_s)
            self.events.append(Event(key[1], "fault", message))
            self.reason = f"{message} (safe stop after: {self.reason})"
        else:
            self.reason = fault_message(fault, self.limits, self.dt_s)
            self.stopped_at_s = key[1]
            self.events.append(Event(key[1], "fault", self.reason))

    def warn(self, t_s: float, message: str) -> None:
        """A warning at session time ``t_s``, for the live view and the record."""
        self.warnings.append((t_s, message))
        self.events.append(Event(t_s, "warning", message))

    def finish(self, status: Status, steps: int, wall_s: float, record: np.void,
               more: dict[str, Any], keep: bool) -> SessionResult:
        """End the arm with ``status`` after ``steps`` steps in ``wall_s`` of wall time:
        finish its record (``metrics.json`` from ``record``, the kernel's metrics, with the
        fields of ``more``) and make its result (with the kept rows if ``keep``)."""
        t_end = steps * self.dt_s
        if self.recorder is not None:
            try:
                self.recorder.close_samples()
            except Exception as exc:  # e.g. disk full at the last rows: metrics.json says so
                if self.record_error is None:
                    self.record_error = record_incomplete(exc)
                    self.events.append(Event(t_end, "record", self.record_error))
        self._reason_with_record(status)
        self.events.append(Event(t_end, "end", status.value))
        if self.record_error and self.recorder is not None:
            more = {**more, "samples_recorded": self.recorder.rows_on_disk,
                    "last_sample": self._last_sample()}
        metrics = self._metrics(status, steps, wall_s, record, more)
        if self.recorder is not None:
            try:  # into the space reserved when the run started
                self.recorder.finish(metrics)
            except Exception as exc:  # the result still says what happened
                self.record_error = self.record_error or record_incomplete(exc)
        self._reason_with_record(status)
        samples = None
        if keep:
            rows = np.vstack(self.kept) if self.kept else np.empty((0, LAYOUT.width))
            samples = {name: rows[:, c] for c, name in enumerate(LAYOUT.columns)}
            self.kept = []
        self.result = SessionResult(self.session, status, self.reason, metrics, self.run_dir,
                                    samples, tuple(self.events))
        return self.result

    def _last_sample(self) -> dict[str, float] | None:
        """The run's last row (what samples.csv could not hold: how the safe stop left the
        arm), by column, rounded as the file would hold it."""
        if self.last_row is None:
            return None
        return {name: float(f"{value:.9g}") for name, value in
                zip(LAYOUT.columns, self.last_row, strict=True) if np.isfinite(value)}

    def _reason_with_record(self, status: Status) -> None:
        """The reason, with the record's failure if it failed and does not say so yet."""
        if self.record_error and self.record_error not in (self.reason or ""):
            self.reason = f"{self.reason or status.value}; {self.record_error}"

    def _metrics(self, status: Status, steps: int, wall_s: float, record: np.void,
                 more: dict[str, Any]) -> Metrics:
        simulated = steps * self.dt_s
        session = self.session
        more = dict(more)
        metrics = Metrics(
            status=status.value,
            fault_reason=self.reason if status == Status.FAULT else None,
            stop_reason=self.reason if status == Status.STOPPED else None,
            stopped_at_s=self.stopped_at_s,
            duration_s=round(simulated, 6),
            protocol_duration_s=session.run_duration_s,
            steps=steps,
            wall_time_s=round(wall_s, 6),
            realtime_factor=round(simulated / wall_s, 3) if wall_s > 0 else None,
            joints=JOINT_NAMES,
            controller=session.controller.name,
            warnings=tuple({"t_s": round(t, 3), "message": m} for t, m in self.warnings),
            events=tuple(e.as_json() for e in self.events),
            lag=more.pop("lag", None),
            bus=more.pop("bus", None),
            extra=more,
        )
        return metrics.with_summary(metrics_summary(record, self.dt_s, first_cycle_s(session)))
