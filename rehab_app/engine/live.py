"""What a live run adds to the loop: the ring of samples the live view reads
(:func:`feed_ring`), the :class:`~rehab_app.engine.results.Snapshot` it is shown
(:func:`snapshot`), and the watch on the loop's lag behind the wall clock
(:class:`LagWatch`)."""

from __future__ import annotations

import numpy as np

from rehab_app.engine.arms import ArmBook
from rehab_app.engine.layout import LAYOUT, T
from rehab_app.engine.model import first_cycle_s
from rehab_app.engine.results import Snapshot, Status
from rehab_app.engine.ring import SampleRing
from rehab_app.metrics import Metrics
from rehab_app.recording import metrics_summary
from rehab_app.safety import SafetyConfig, required
from rehab_app.trajectory import repetition

RING_DECIMATION = 10
"""Every 10th step (100 Hz at 1 kHz) goes to the live ring."""

RING_SECONDS = 30.0
"""History the live ring keeps."""


def ring_capacity(dt_s: float) -> int:
    """Rows of the live ring at step ``dt_s``: twice :data:`RING_SECONDS` of every
    :data:`RING_DECIMATION`-th step (a reader copies at most half of it)."""
    return int(RING_SECONDS / (dt_s * RING_DECIMATION)) * 2


def feed_ring(ring: SampleRing, rows: np.ndarray, dt_s: float) -> None:
    """Append the rows of every :data:`RING_DECIMATION`-th step of ``rows`` to ``ring``."""
    ticks = np.rint(rows[:, T] / dt_s).astype(np.int64) % RING_DECIMATION == 0
    if ticks.any():
        ring.extend(rows[ticks])


def snapshot(book: ArmBook, state: np.void, ring: SampleRing | None, window_s: float,
             elapsed_s: float, lag_s: float) -> Snapshot:
    """The snapshot of the arm of ``book`` whose state record is ``state``, with the
    newest ``window_s`` of ``ring``'s samples, after ``elapsed_s`` of wall time;
    ``lag_s``: the loop's recent lag behind the wall clock."""
    dt = book.dt_s
    session = book.session
    k = int(state["k"])
    duration = session.run_duration_s
    tau = min(float(state["tau_steps"]) * dt, duration)
    n = int(window_s / (dt * RING_DECIMATION))
    samples = ring.latest(n) if ring is not None else np.empty((0, LAYOUT.width))
    record = state["metrics"]
    metrics = (Metrics().with_summary(metrics_summary(record, dt, first_cycle_s(session)))
               if int(record["steps"]) else Metrics())
    return Snapshot(
        status=Status.of(state["status"]),
        reason=book.reason,
        t_s=k * dt,
        protocol_t_s=tau,
        duration_s=duration,
        repetition=repetition(session.protocol, tau),
        samples=samples,
        sample_count=ring.count if ring is not None else 0,
        metrics=metrics,
        lag_s=lag_s,
        steps_per_s=k / elapsed_s if elapsed_s > 0 else 0.0,
        warnings=tuple(book.warnings),
        run_dir=book.run_dir,
    )


class LagWatch:
    """The loop's lag behind the wall clock, against the limits of ``limits``.

    A plant that is ``realtime_critical`` (real hardware) faults once the lag passes the
    fault limit; otherwise a lag past the warning limit is a warning, given again only
    after the lag has fallen below half that limit.
    """

    def __init__(self, limits: SafetyConfig, realtime_critical: bool) -> None:
        self.fault_s = required(limits.lag_fault_s, "lag_fault_s")
        self.warning_s = required(limits.lag_warning_s, "lag_warning_s")
        self.realtime_critical = realtime_critical
        self._warned = False
        self._faulted = False

    def check(self, lag_s: float) -> tuple[str, str] | None:
        """``("fault", reason)``, ``("warning", message)`` or ``None`` for ``lag_s``."""
        if self.realtime_critical and lag_s > self.fault_s:
            if self._faulted:
                return None
            self._faulted = True
            return "fault", (f"loop overrun: simulated time {lag_s:.2f} s behind the wall "
                             f"clock (limit {self.fault_s:g} s)")
        if lag_s > self.warning_s and not self._warned:
            self._warned = True
            return "warning", f"loop is {lag_s * 1000:.0f} ms behind the wall clock"
        if lag_s < 0.5 * self.warning_s:
            self._warned = False
        return None
