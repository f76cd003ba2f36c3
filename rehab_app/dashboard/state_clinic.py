"""The dashboard state's clinic side: whom the next session is for (the patient picker,
New patient; :mod:`rehab_app.dashboard.desk`), why a session cannot be run for them, and
the recorded runs (:mod:`rehab_app.dashboard.results`): their files, reports and notes.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from rehab_app.dashboard.control import Control
from rehab_app.dashboard.desk import Desk
from rehab_app.dashboard.form import Form, Validation
from rehab_app.dashboard.results import RunShelf
from rehab_app.recording import RunInfo

if TYPE_CHECKING:
    from rehab_app.dashboard.live import LiveRun


class ClinicState:
    """The patient chosen and the runs recorded.

    Part of :class:`~rehab_app.dashboard.state.DashboardState`, which holds what these
    methods use (its lock, form, components) and the checks of who may act (``_check``).
    """

    _lock: threading.RLock
    _form: Form
    control: Control
    live: LiveRun
    desk: Desk
    shelf: RunShelf

    if TYPE_CHECKING:
        def _check(self, by: int | None, what: str) -> None: ...

        def validate(self) -> Validation: ...

    # -- patients ------------------------------------------------------------------------------

    def select_patient(self, option: str, by: int | None = None) -> None:
        """Choose whom the next session is for: a patient's entry, the demo or nobody."""
        with self._lock:
            self._check(by, "choose the patient")
            self.desk.select(option)
            patient = self.desk.patient
            if patient is not None:  # the form shows the patient's body
                self._form.show_subject(patient.subject())

    def add_patient(self, data: dict[str, Any], by: int | None = None):
        """Add a patient record (the New patient dialog) and select it."""
        with self._lock:
            self._check(by, "add a patient")
            patient = self.desk.add(data)
            self._form.show_subject(patient.subject())
            return patient

    def patient_problems(self):
        """Why the form's session cannot be run for the selected patient."""
        with self._lock:
            return self.desk.problems(self.validate().session)

    def set_run_note(self, title: str, note: str, by: int | None = None):
        """The therapist's note on a listed run (kept in its folder)."""
        with self._lock:
            self.control.check(by, "write a note")
        run = self._listed_run(title)
        with self._lock:
            return self.desk.set_note(run.path, note)

    # -- results ------------------------------------------------------------------------------

    def recent_runs(self, limit: int | None = 20) -> list[RunInfo]:
        """Run folders in ``runs_dir``, newest first."""
        return self.shelf.recent(limit)

    def run_file(self, run_name: str, filename: str) -> bytes:
        """Content of ``filename`` (one of
        :data:`~rehab_app.dashboard.results.RUN_FILES`) of the listed run."""
        return self.shelf.file(run_name, filename)

    def _listed_run(self, name: str) -> RunInfo:
        return self.shelf.listed(name)

    def run_report(self, run_name: str) -> tuple[str, bytes]:
        """The report of a listed run, as one self-contained page (``(file name, HTML
        bytes)``); the running session's run is refused until it ends."""
        return self.shelf.report(run_name, self.live.running_dir, self.desk.clinic)


__all__ = ["ClinicState"]
