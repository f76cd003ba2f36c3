"""What every screen shows at one UI tick: the :class:`Frame`, made once for every tab.

:class:`Frames` computes it from the dashboard's state and the live session's snapshot
(:meth:`Frames.make`), and keeps what is costly to compute until it changes: the metrics
table is re-rendered at most every :data:`METRICS_EVERY_S`, the run folders are read
again only when a run ended or :meth:`Frames.runs_changed` says so, the history table
and progress plots only when the patient's history changed.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from rehab_app.dashboard import history, text
from rehab_app.dashboard.control import Latch, Takeover
from rehab_app.dashboard.form import Validation
from rehab_app.dashboard.plots import WINDOW_S, PlotFrame, plot_frame
from rehab_app.dashboard.state import DashboardState
from rehab_app.engine.results import SessionResult, Snapshot, Status
from rehab_app.recording import RunInfo

METRICS_EVERY_S = 0.25
"""The metrics table is re-rendered at most this often, s."""


@dataclasses.dataclass(frozen=True)
class Frame:
    """What every screen shows at one UI tick (computed once, for every tab)."""

    snapshot: Snapshot | None
    validation: Validation
    locked: bool
    live_gain_keys: frozenset[str]  # editable while running: the controller's gains
    values: dict[str, Any]
    form_revision: int
    edit_revision: int
    edited_by: int | None
    shown_revision: int
    status: str
    watchdog: str
    progress: float
    progress_text: str
    start_allowed: bool
    pause_allowed: bool
    stop_allowed: bool
    pausing: bool
    plots: PlotFrame | None
    metrics: str
    loop: str
    operator: int | None
    takeover: Takeover | None
    latch: Latch | None
    choices: tuple[str, ...]
    source: str
    loaded_note: str
    session_name: str
    field_problems: dict[str, tuple[str, str]]
    section_problems: dict[str, str]
    protocol_summary: str
    runs: tuple[RunInfo, ...] | None
    patient_options: tuple[str, ...]
    patient_option: str
    patient_profile: str
    patient_selected: bool
    history_revision: int
    history_table: str
    progress_data: dict | None
    tuning_revision: tuple[int, int] = (0, 0)  # (search, its revision)
    tuning_running: bool = False
    tuning_percent: float = 0.0
    tuning_summary: str = ""
    tuning_figure: Any = None
    tuning_can_apply: bool = False


class Frames:
    """Makes the frames of ``state`` (see the module docstring); called under the
    dashboard's tick lock, one at a time."""

    def __init__(self, state: DashboardState) -> None:
        self.state = state
        self._metrics_t = 0.0
        self._metrics_text = "No session yet."
        self._finished_revision = -1
        self._runs_dirty = True
        self._history_cache: dict[str, Any] = {}

    def runs_changed(self) -> None:
        """The next frame lists the run folders again (a note was saved, Refresh)."""
        self._runs_dirty = True

    def make(self, runs: bool = False) -> Frame:
        """The frame of the state as it is now; ``runs``: with the list of runs (a new
        screen needs it), else with it only if it changed (``None``: unchanged)."""
        state = self.state
        runner = state.runner if state.shows_run else None
        snapshot = runner.snapshot(WINDOW_S) if runner is not None else None
        validation = state.validate()
        locked = state.locked
        latch = state.latch
        desk = state.desk
        for_patient = state.patient_problems()
        by_field, sections = text.field_problems((*validation.problems, *for_patient),
                                                 state.value("controller.name"))
        status = snapshot.status if snapshot is not None else None
        active = status is not None and status.active
        result = (runner.result if runner is not None and status is not None and status.finished
                  else None)
        finished = result is not None
        metrics, loop = self._metrics(snapshot, result)
        without = state.without_operator_s()
        runs_list = self._read_runs(finished) if not runs else tuple(state.recent_runs())
        return Frame(
            snapshot=snapshot,
            validation=validation,
            locked=locked,
            live_gain_keys=state.live_gain_keys,
            values=state.values(),
            form_revision=state.form_revision,
            edit_revision=state.edit_revision,
            edited_by=state.edited_by,
            shown_revision=state.shown_revision,
            status=(text.status_text(snapshot, validation.valid and not for_patient,
                                     state.pause_requested, latch,
                                     state.live.pause_left_s(snapshot))
                    if desk.chosen or snapshot is not None or latch is not None
                    else "**Choose a patient** (or the demo) to start"),
            watchdog=text.watchdog_text(without, state.operator_timeout_s(),
                                        state.operator_silent_s()),
            progress=0.0 if snapshot is None else round(100.0 * snapshot.progress, 1),
            progress_text=("" if runner is None or snapshot is None
                           else text.progress_text(snapshot, runner.session)),
            start_allowed=(not locked and validation.valid and latch is None and desk.chosen
                           and not for_patient),
            pause_allowed=active and status != Status.STOPPING,
            stop_allowed=active and status != Status.STOPPING,
            pausing=state.pause_requested,
            plots=None if snapshot is None else plot_frame(snapshot.samples,
                                                           snapshot.sample_count,
                                                           state.torque_limit),
            metrics=metrics,
            loop=loop,
            operator=state.operator,
            takeover=state.takeover,
            latch=latch,
            choices=state.session_choices(),
            source=state.source,
            loaded_note=text.loaded_note(state.source, state.unsaved, state.invalid_files),
            session_name=state.session_name,
            field_problems=by_field,
            section_problems=sections,
            protocol_summary=text.protocol_summary(validation.session),
            runs=runs_list,
            patient_options=desk.options(),
            patient_option=desk.selected_option(),
            patient_profile=history.profile_text(desk.choice, desk.patient),
            patient_selected=desk.patient is not None,
            **self._history(),
            **self._tuning(),
        )

    def _tuning(self) -> dict[str, Any]:
        job = self.state.tuning
        if job is None:
            return {"tuning_revision": (0, 0)}
        return {"tuning_revision": (job.serial, job.revision),
                "tuning_running": job.running and not job.finished,
                "tuning_percent": job.percent, "tuning_summary": job.summary(),
                "tuning_figure": job.figure, "tuning_can_apply": job.proposed_gains is not None}

    def _history(self) -> dict[str, Any]:
        """The history table and progress data, computed again only when they change."""
        desk = self.state.desk
        if self._history_cache.get("history_revision") != desk.revision:
            records = desk.history()
            self._history_cache = {
                "history_revision": desk.revision,
                "history_table": history.history_table(records) if desk.patient else "",
                "progress_data": history.progress_data(records, desk.patient),
            }
        return self._history_cache

    def _metrics(self, snapshot: Snapshot | None,
                 result: SessionResult | None) -> tuple[str, str]:
        """The metrics table and the loop's timing: ``result``'s once the session ended."""
        if snapshot is None:
            return "No session yet.", text.loop_text(None)
        if result is not None:
            return text.final_metrics(result.metrics), text.loop_text(snapshot, result.metrics)
        now = time.perf_counter()
        if now - self._metrics_t >= METRICS_EVERY_S:
            self._metrics_t = now
            self._metrics_text = text.live_metrics(snapshot)
        return self._metrics_text, text.loop_text(snapshot)

    def _read_runs(self, finished: bool) -> tuple | None:
        finished_now = finished and self._finished_revision != self.state.run_revision
        if finished_now:
            self._finished_revision = self.state.run_revision
        if not (self._runs_dirty or finished_now):
            return None
        self._runs_dirty = False
        return tuple(self.state.recent_runs())


__all__ = ["METRICS_EVERY_S", "Frame", "Frames"]
