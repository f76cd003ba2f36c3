"""The dashboard state's tuning for this patient: a search of gains in the background
(:mod:`rehab_app.dashboard.tune`), and its proposal accepted into the form or
discarded; a session started with accepted gains records that they came from tuning.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from rehab_app.dashboard.desk import Desk
from rehab_app.dashboard.form import Form
from rehab_app.dashboard.tune import BUDGET, DURATION_S, TuningJob
from rehab_app.device import current
from rehab_app.errors import SessionStateError
from rehab_app.protocols import Session


class TuningState:
    """Tuning the gains for the form's session and patient.

    Part of :class:`~rehab_app.dashboard.state.DashboardState`, which holds what these
    methods use (its lock, form, components) and the checks of who may act (``_check``).
    """

    _lock: threading.RLock
    _form: Form
    desk: Desk
    tuning: TuningJob | None
    _tuned: tuple[str, dict[str, Any], str] | None

    if TYPE_CHECKING:
        @property
        def locked(self) -> bool: ...

        def _check(self, by: int | None, what: str) -> None: ...

        def valid_session(self) -> Session: ...

    # -- tuning -------------------------------------------------------------------------------

    def start_tuning(self, by: int | None = None, budget: int | None = None,
                     duration_s: float | None = None) -> TuningJob:
        """Search gains for the form's session and patient in the background (see
        :mod:`rehab_app.dashboard.tune`). Refused while a session runs (the live loop
        must have the machine), a search is already running, or the device profile's
        plant is not the simulation (a device has one arm)."""
        from rehab_app.tuning import space_for

        with self._lock:
            self._check(by, "tune the gains")
            if self.locked:
                raise SessionStateError("a session is running: tune the gains before or "
                                        "after it, not during it")
            kind = current().plant.kind
            if kind != "simulated":  # as rehab-app tune refuses it
                raise SessionStateError(f"tuning runs batches of many simulated arms: not "
                                        f"with this device profile, whose plant is {kind}")
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is already running")
            session = self.desk.prepare(self.valid_session())
            space_for(session)
            self.tuning = TuningJob(session, by, budget or BUDGET,
                                    duration_s or DURATION_S).start()
            return self.tuning

    def apply_tuning(self, by: int | None = None) -> dict[str, Any]:
        """Put the proposed gains into the form (the user accepted them); a session
        started with them records that they came from tuning."""
        with self._lock:
            self._check(by, "apply the tuned gains")
            job = self.tuning
            gains = None if job is None else job.proposed_gains
            if job is None or gains is None:
                raise SessionStateError("no tuned gains to apply")
            controller = job.session.controller.name
            self._form.set_value("controller.name", controller)
            self._form.set_gains(controller, gains)
            self._tuned = (controller, gains, job.note())
            self.tuning = None
            return gains

    def discard_tuning(self, by: int | None = None) -> None:
        with self._lock:
            self._check(by, "discard the tuning")
            if self.tuning is not None and self.tuning.running:
                raise SessionStateError("tuning is still running")
            self.tuning = None

    def _tuned_note(self, session: Session) -> str | None:
        """What a run of ``session`` records of its gains' origin (if it uses the gains
        accepted from tuning, unchanged)."""
        if self._tuned is None:
            return None
        controller, gains, note = self._tuned
        if (session.controller.name == controller
                and session.controller.gains.model_dump(mode="json") == gains):
            return note
        return None


__all__ = ["TuningState"]
