"""What a run hands back: an arm's :class:`Status`, the :class:`Event` of its record, the
:class:`SessionResult` it ends with and the :class:`Snapshot` the live view reads while
it runs. Plain values: they know nothing of the loop that made them."""

from __future__ import annotations

import dataclasses
import enum
import pathlib
from typing import Any

import numpy as np

from rehab_app.engine.kernels import batch as codes
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import Metrics, ran_as_planned
from rehab_app.protocols import Session


class Status(enum.StrEnum):
    """An arm's status (the kernel's codes, in the same order)."""

    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPING = "stopping"  # safe stop under way
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAULT = "fault"

    @property
    def finished(self) -> bool:
        return self in (Status.COMPLETED, Status.STOPPED, Status.FAULT)

    @property
    def active(self) -> bool:
        return self in (Status.RUNNING, Status.PAUSED, Status.STOPPING)

    @classmethod
    def of(cls, code: int) -> Status:
        return _STATUSES[int(code)]


_STATUSES = tuple(Status)
assert [s.name for s in _STATUSES] == ["IDLE", "RUNNING", "PAUSED", "STOPPING", "COMPLETED",
                                       "STOPPED", "FAULT"]
assert tuple(range(7)) == (codes.IDLE, codes.RUNNING, codes.PAUSED, codes.STOPPING,
                           codes.COMPLETED, codes.STOPPED, codes.FAULT)


@dataclasses.dataclass(frozen=True)
class Event:
    """Something that happened during a session, for the record.

    Attributes:
        t_s: Session time, s.
        kind: ``pause``, ``resume``, ``stop``, ``emergency stop``, ``gains``, ``fault``,
            ``warning`` or ``end``.
        detail: What exactly (the reason, the new gains…).
        source: Who asked (a client of the dashboard, ``cli``…); empty if nobody.
    """

    t_s: float
    kind: str
    detail: str = ""
    source: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "kind": self.kind, "detail": self.detail,
                "source": self.source}


@dataclasses.dataclass
class SessionResult:
    """The outcome of one arm's run: status, metrics and (if kept) the sampled arrays.

    ``samples`` maps each column of :data:`rehab_app.engine.layout.LAYOUT` to an array.
    """

    session: Session
    status: Status
    reason: str | None
    metrics: Metrics
    run_dir: pathlib.Path | None
    samples: dict[str, np.ndarray] | None
    events: tuple[Event, ...] = ()

    @property
    def completed(self) -> bool:
        return self.status == Status.COMPLETED

    @property
    def ran_as_planned(self) -> bool:
        """Completed, or stopped safely once the duration it was given was reached
        (:func:`rehab_app.metrics.ran_as_planned`)."""
        return ran_as_planned(self.status.value, self.reason)

    def joint(self, quantity: str) -> np.ndarray:
        """Per-joint columns of ``quantity`` as an array of shape ``(steps, n_joints)``."""
        if self.samples is None:
            raise ValueError("this result kept no samples (keep_samples=False)")
        return np.column_stack([self.samples[f"{quantity}_{j}"] for j in JOINT_NAMES])

    @property
    def t(self) -> np.ndarray:
        if self.samples is None:
            raise ValueError("this result kept no samples (keep_samples=False)")
        return self.samples["t"]


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """What the live view needs of one arm, copied from the running loop."""

    status: Status
    reason: str | None
    t_s: float
    protocol_t_s: float
    duration_s: float
    repetition: tuple[int, int]
    samples: np.ndarray
    sample_count: int
    metrics: Metrics  # so far (status incomplete)
    lag_s: float  # largest simulated-time lag behind the wall clock over the last second
    steps_per_s: float
    warnings: tuple[tuple[float, str], ...]
    run_dir: pathlib.Path | None

    @property
    def progress(self) -> float:
        return min(self.protocol_t_s / self.duration_s, 1.0) if self.duration_s > 0 else 1.0
