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
from rehab_app.dashboard.fields import Field, Kind
from rehab_app.dashboard.messages import plain_problem
from rehab_app.errors import InvalidInputError, Problem, UnknownNameError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.patients import Patient, prepare, rom_problems
from rehab_app.protocols import Session

NO_PATIENT = "— choose a patient —"
REFRESH_S = 2.0
"""How often the records and history are read again (changes made elsewhere)."""
DEMO = "Demo (no patient)"


PATIENT_LABELS = {
    "code": "Code", "display_name": "Display name (optional)",
    "birth_year": "Birth year (optional)", "sex": "Sex", "height_m": "Height (m)",
    "mass_kg": "Mass (kg)", "affected_side": "Affected side",
    "diagnosis": "Diagnosis (optional)", "notes": "Notes (optional)",
    "rom_margin_deg": "Margin inside the range (°)",
    **{f"rom_{joint}": f"{joint.capitalize()} passive range" for joint in JOINT_NAMES},
    **{f"rom_{joint}.{end}_deg": f"{joint.capitalize()} passive range {end} (°)"
       for joint in JOINT_NAMES for end in ("from", "to")},
}
"""The New patient dialog's labels, by the record's field."""
_NUMBERS = ("height_m", "mass_kg", "birth_year", "rom_margin_deg")

_DIALOG_FIELDS = {path: Field(f"patient.{path}", label.replace(" (optional)", ""), path,
                              Kind.NUMBER)
                  for path, label in PATIENT_LABELS.items()}


def patient_problem_text(problem: Problem) -> str:
    """A problem of a patient record in the dialog's words: its label, what was typed,
    what is allowed."""
    field = _DIALOG_FIELDS.get(problem.field)
    if field is not None and (problem.field in _NUMBERS or problem.field.endswith("_deg")):
        return plain_problem(problem, field)
    root = problem.field.split(".")[0]
    allowed = str(problem.allowed)
    for name, word in (("from_deg", "'from'"), ("to_deg", "'to'"),
                       *((f"rom_{j}", f"the {j} range") for j in JOINT_NAMES)):
        allowed = allowed.replace(name, word)
    value = problem.value
    typed = (f" is {value!r}" if isinstance(value, int | float | str)
             and not isinstance(value, bool) else "")
    return f"{PATIENT_LABELS.get(root, root)}{typed}: {allowed}"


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

    def refresh(self) -> bool:
        """Read the patients, the selected one's record and history again: another
        dashboard or the command line may have changed them (the UI tick calls this
        every :data:`REFRESH_S`). Returns whether the selected patient's record changed."""
        patients = self.clinic.patients()
        changed = patients != self._patients
        self._patients = patients
        record_changed = False
        if self.patient is not None:
            try:
                patient = self.clinic.patient(self.patient.code)
            except UnknownNameError:  # removed from the database meanwhile
                patient = None
                self.choice = NO_PATIENT
            record_changed = patient != self.patient
            self.patient = patient
        self._load_history(changed or record_changed)
        return record_changed

    def _load_history(self, changed: bool = True) -> None:
        history = [] if self.patient is None else self.clinic.history(self.patient.code)
        if changed or history != self._history:
            self._history = history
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
        if self.patient is not None:  # the record as it is now, not as it was selected
            code = self.patient.code
            self.refresh()
            if self.patient is None:
                raise InvalidInputError.single("patient", code,
                                               "is no longer in the clinic's records")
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


__all__ = ["DEMO", "NO_PATIENT", "PATIENT_LABELS", "REFRESH_S", "Desk", "patient_problem_text"]
