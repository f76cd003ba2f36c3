"""A run's metrics as one typed value: what ``metrics.json`` holds, what a
:class:`~rehab_app.engine.results.SessionResult` carries, what the run listing and the
reports read.

Per-joint values are tuples in :data:`rehab_app.exoskeleton.JOINT_NAMES` order (angles in
degrees, torques in N·m); a value that could not be computed (no steady-state rows yet, a
non-finite number) is ``None``. :meth:`Metrics.from_json` reads a file written by any
version: what it lacks is ``None``, what this version does not know is kept in
:attr:`Metrics.extra` and written back by :meth:`Metrics.to_json`, in the same order.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from rehab_app.exoskeleton import JOINT_NAMES

RUN_STATUSES = ("completed", "stopped", "fault", "incomplete")
PER_JOINT_METRICS = ("rmse_deg", "rmse_steady_deg", "max_abs_error_deg",
                     "first_cycle_max_error_deg", "peak_torque_nm",
                     "rms_torque_nm", "chattering_nm_per_s", "chattering_rms_nm", "energy_j",
                     "resistance_nm")
NUMBERS = ("duration_s", "protocol_duration_s", "steps", "wall_time_s", "realtime_factor",
           "stopped_at_s", "steady_after_s", "paused_s", "pauses", "protocol_t_s")
TEXTS = ("fault_reason", "stop_reason", "controller")

PerJoint = tuple[float | None, ...]

DURATION_REACHED = "duration reached"
"""The reason of a run stopped (safely, at rest) because the duration it was given ended
before its protocol did."""


def ran_as_planned(status: str, reason: str | None) -> bool:
    """Whether a run ended the way it was asked to: its protocol completed, or the
    shorter duration it was given was reached (and it was then stopped safely, with
    nothing else to report). Tuning, benchmarks and sweeps count these runs; a fault, a
    Stop, or a record that could not be finished are not."""
    return status == "completed" and not reason or (
        status == "stopped" and reason == DURATION_REACHED)


def row_ran_as_planned(row: Mapping[str, Any]) -> bool:
    """:func:`ran_as_planned` for a sweep's result row (its ``status`` and
    ``fault_reason`` columns, :func:`rehab_app.engine.sweep.result_row`)."""
    return ran_as_planned(str(row.get("status")), row.get("fault_reason"))


class MetricsError(ValueError):
    """Parsed ``metrics.json`` that is not a run's metrics (the message says why)."""


@dataclasses.dataclass(frozen=True)
class Metrics:
    """The metrics of one run (see the module docstring).

    Attributes:
        status: ``completed``, ``stopped``, ``fault`` or ``incomplete`` (still running,
            or interrupted before the metrics were written).
        fault_reason, stop_reason: Why it ended, for a fault or a stop.
        stopped_at_s: Simulated time of the fault or stop.
        duration_s: Simulated time run; ``protocol_duration_s`` the time planned.
        steps, wall_time_s, realtime_factor: How it ran.
        joints, controller: What ran.
        warnings, events: The supervisor's warnings and the run's events, as recorded.
        rmse_deg, rmse_steady_deg, max_abs_error_deg: Tracking error (steady state:
            after the first cycle, ``steady_after_s``).
        first_cycle_max_error_deg: The largest tracking error before ``steady_after_s``,
            while the law is still learning.
        peak_torque_nm, rms_torque_nm, chattering_nm_per_s, chattering_rms_nm, energy_j:
            The command.
        paused_s, pauses: Time held paused and how many pauses.
        range_reached_deg: ``(lowest, highest)`` angle reached per joint.
        resistance_nm: Mean |human torque| per joint.
        protocol_t_s: How far into the protocol it got.
        lag: The paced loop's lag behind the wall clock (live runs).
        bus: The drives' bus, for a run over a device's servo drives: its cycles, late
            cycles and the SYNC → TPDOs → RPDO round trip, s (median, 95th percentile,
            largest).
        extra: Other fields (how it was run, fields of other versions).
    """

    status: str = "incomplete"
    fault_reason: str | None = None
    stop_reason: str | None = None
    stopped_at_s: float | None = None
    duration_s: float | None = None
    protocol_duration_s: float | None = None
    steps: int | None = None
    wall_time_s: float | None = None
    realtime_factor: float | None = None
    joints: tuple[str, ...] = JOINT_NAMES
    controller: str | None = None
    warnings: tuple[dict[str, Any], ...] = ()
    events: tuple[dict[str, Any], ...] = ()
    rmse_deg: PerJoint | None = None
    rmse_steady_deg: PerJoint | None = None
    steady_after_s: float | None = None
    max_abs_error_deg: PerJoint | None = None
    first_cycle_max_error_deg: PerJoint | None = None
    peak_torque_nm: PerJoint | None = None
    rms_torque_nm: PerJoint | None = None
    chattering_nm_per_s: PerJoint | None = None
    chattering_rms_nm: PerJoint | None = None
    energy_j: PerJoint | None = None
    paused_s: float | None = None
    pauses: int | None = None
    range_reached_deg: tuple[tuple[float | None, float | None], ...] | None = None
    resistance_nm: PerJoint | None = None
    protocol_t_s: float | None = None
    lag: Mapping[str, Any] | None = None
    bus: Mapping[str, Any] | None = None
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def reason(self) -> str | None:
        """Why the run ended early (a fault's or a stop's reason), if it did."""
        return self.fault_reason or self.stop_reason

    @property
    def ran_as_planned(self) -> bool:
        """See :func:`ran_as_planned`."""
        return ran_as_planned(self.status, self.reason)

    def with_summary(self, summary: Mapping[str, Any]) -> Metrics:
        """A copy with the values of ``summary`` (:func:`rehab_app.recording.metrics_summary`)."""
        return dataclasses.replace(self, **_typed(summary))

    def to_json(self) -> dict[str, Any]:
        """The ``metrics.json`` data (fields that are ``None`` and were never set by
        this version are written as ``null``, as before)."""
        data: dict[str, Any] = {}
        for field in dataclasses.fields(self):
            if field.name in ("lag", "bus", "extra"):
                continue
            data[field.name] = _json(getattr(self, field.name))
        for name in ("lag", "bus"):
            value = getattr(self, name)
            if value is not None:
                data[name] = dict(value)
        data.update(self.extra)
        return data

    @classmethod
    def from_json(cls, data: Any) -> Metrics:
        """The metrics of parsed ``metrics.json``; :class:`MetricsError` (saying which
        field) if it is not a run's metrics."""
        if not isinstance(data, dict):
            raise MetricsError(f"metrics.json holds {type(data).__name__}, not an object")
        status = data.get("status", "incomplete")
        if status not in RUN_STATUSES:
            raise MetricsError(f"metrics.json: status {str(repr(status))[:40]} is not one of "
                               + ", ".join(RUN_STATUSES))
        for key in PER_JOINT_METRICS:
            value = data.get(key)
            if value is not None and not (
                    isinstance(value, list) and len(value) == len(JOINT_NAMES)
                    and all(v is None or _is_number(v) for v in value)):
                raise MetricsError(f"metrics.json: {key} is not one number (or null) per joint")
        for key in TEXTS:
            if data.get(key) is not None and not isinstance(data[key], str):
                raise MetricsError(f"metrics.json: {key} is not text")
        for key in NUMBERS:
            if data.get(key) is not None and not _is_number(data[key]):
                raise MetricsError(f"metrics.json: {key} is not a number")
        reached = data.get("range_reached_deg")
        if reached is not None and not (
                isinstance(reached, list) and len(reached) == len(JOINT_NAMES)
                and all(isinstance(p, list) and len(p) == 2
                        and all(v is None or _is_number(v) for v in p) for p in reached)):
            raise MetricsError("metrics.json: range_reached_deg is not a pair of numbers "
                               "(or nulls) per joint")
        for key in ("warnings", "events"):
            if not isinstance(data.get(key, []), list) or not all(
                    isinstance(e, dict) for e in data.get(key, [])):
                raise MetricsError(f"metrics.json: {key} is not a list of objects")
        joints = data.get("joints", list(JOINT_NAMES))
        if not (isinstance(joints, list) and all(isinstance(j, str) for j in joints)):
            raise MetricsError("metrics.json: joints is not a list of names")
        for key in ("lag", "bus"):
            if data.get(key) is not None and not isinstance(data[key], dict):
                raise MetricsError(f"metrics.json: {key} is not an object")
        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        values = _typed({k: v for k, v in data.items() if k in known})
        extra = {k: v for k, v in data.items() if k not in known}
        return cls(**values, extra=extra)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _typed(values: Mapping[str, Any]) -> dict[str, Any]:
    """JSON lists as the tuples the fields hold."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key == "range_reached_deg" and value is not None:
            value = tuple(tuple(pair) for pair in value)
        elif key in ("warnings", "events", "joints") or key in PER_JOINT_METRICS:
            value = None if value is None else tuple(value)
        out[key] = value
    return out


def _json(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json(v) for v in value]
    return value


__all__ = ["DURATION_REACHED", "PER_JOINT_METRICS", "RUN_STATUSES", "Metrics", "MetricsError",
           "ran_as_planned", "row_ran_as_planned"]
