"""The dashboard's patient desk: which patient the next session is for, and their history.

The patient is the first choice on the page: a session is run for the selected patient
(its arm model from the record, its protocol checked against the measured range of
motion, :func:`rehab_app.patients.prepare`), or, chosen explicitly, as a **demo** with no
patient. Until one or the other is chosen nothing can be started. Every run that ends is
indexed in the clinic's database (:mod:`rehab_app.clinic`), so the history table and the
progress plots of the patient show it at once.

Plain logic: :class:`rehab_app.dashboard.state.DashboardState` calls it under its lock
(and checks who may), the views show what it holds.
"""

from __future__ import annotations

import pathlib
from typing import Any

from rehab_app.clinic import Clinic, RunRecord
from rehab_app.errors import InvalidInputError, Problem, UnknownNameError
from rehab_app.patients import Patient, prepare, rom_problems
from rehab_app.protocols import Session

NO_PATIENT = "— choose a patient —"
DEMO = "Demo (no patient)"


class Desk:
    """The selected patient, the patients offered and the selected one's history."""

    def __init__(self, clinic: Clinic) -> None:
        self.clinic = clinic
        self.choice = NO_PATIENT
        """:data:`NO_PATIENT`, :data:`DEMO` or a patient's code."""
        self.patient: Patient | None = None
        self.revision = 0
        """Bumped when the patients, the selection or a history changes."""
        self._history: list[RunRecord] = []
        self._patients: list[Patient] = []
        self.refresh()

    # -- choosing -----------------------------------------------------------------------------

    @property
    def chosen(self) -> bool:
        """A patient, or the demo, was chosen: a session may be started."""
        return self.choice != NO_PATIENT

    @property
    def demo(self) -> bool:
        return self.choice == DEMO

    def options(self) -> tuple[str, ...]:
        """The picker's entries: nobody, the demo, then every patient (each screen
        filters them with its own search box)."""
        return (NO_PATIENT, DEMO, *(p.label for p in self._patients))

    def selected_option(self) -> str:
        return self.patient.label if self.patient is not None else self.choice

    def select(self, option: str) -> None:
        """Select by the picker's entry (a patient's label or code, the demo, nobody)."""
        if option in (NO_PATIENT, DEMO):
            self.choice, self.patient = option, None
        else:
            code = option.split(" · ", 1)[0].strip()
            try:
                self.patient = self.clinic.patient(code)
            except UnknownNameError:
                raise UnknownNameError("patient", option, self.options()) from None
            self.choice = self.patient.code
        self._load_history()

    def add(self, data: dict[str, Any]) -> Patient:
        """A new patient record (validated; every problem named), selected."""
        patient = self.clinic.add_patient(data)
        self.refresh()
        self.select(patient.code)
        return patient

    def refresh(self) -> None:
        """Read the patients (and the selected one's record and history) again."""
        self._patients = self.clinic.patients()
        if self.patient is not None:
            try:
                self.patient = self.clinic.patient(self.patient.code)
            except UnknownNameError:  # removed from the database meanwhile
                self.choice, self.patient = NO_PATIENT, None
        self._load_history()

    def _load_history(self) -> None:
        self._history = [] if self.patient is None else self.clinic.history(self.patient.code)
        self.revision += 1

    # -- sessions -----------------------------------------------------------------------------

    def history(self) -> tuple[RunRecord, ...]:
        return tuple(self._history)

    def problems(self, session: Session | None) -> list[Problem]:
        """Why ``session`` cannot be run for the selected patient (its range of motion)."""
        if session is None or self.patient is None:
            return []
        return rom_problems(session, self.patient)

    def prepare(self, session: Session) -> Session:
        """The session as run: for the selected patient, or as a demo. Raises
        :class:`InvalidInputError` if nobody was chosen or the protocol leaves the
        patient's range."""
        if not self.chosen:
            raise InvalidInputError.single(
                "patient", "none", f"choose a patient first (or {DEMO!r} to run without one)")
        return prepare(session, self.patient)

    def index(self, run_dir: pathlib.Path) -> RunRecord | None:
        """A run that ended joins the history (the selected patient's, if it is theirs)."""
        record = self.clinic.index_run(run_dir)
        self._load_history()
        return record

    def set_note(self, run_dir: pathlib.Path, note: str) -> RunRecord:
        record = self.clinic.set_note(run_dir, note)
        self._load_history()
        return record


__all__ = ["DEMO", "NO_PATIENT", "Desk"]
