"""The clinic's patient files, read back to rebuild the database (``rehab-app clinic
reindex``, :meth:`rehab_app.clinic.Clinic.reindex`).

``<data>/patients/<code>.json`` holds ``{"patient": <record>, "rom_measurements": [...]}``
as :class:`rehab_app.clinic.Clinic` writes it. A file is trusted only once checked as
``patient add`` checks its input: the record by :func:`rehab_app.patients.patient_from_data`,
each earlier measurement as that record with this measurement would be (joint, range
within the device's limits and at least 1° wide, date from 1900 to today). A file whose
name is not its record's code (``P-0002.json`` holding P-0001) is refused: it is not known
whose it is. A refused file is skipped and said (:class:`Skipped`), never guessed at.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import display_name, read_json_file
from rehab_app.patients import Patient, RangeOfMotion, patient_from_data, patient_to_json_data


@dataclasses.dataclass(frozen=True)
class PatientFile:
    """A patient file that passed every check: the record and the measurements kept."""

    path: pathlib.Path
    patient: Patient
    measured: tuple[tuple[str, RangeOfMotion], ...]


@dataclasses.dataclass(frozen=True)
class Skipped:
    """A file or folder that rebuilding the database left out, and why."""

    path: pathlib.Path
    why: str

    def __str__(self) -> str:
        return f"{display_name(str(self.path))}: skipped: {self.why}"


@dataclasses.dataclass(frozen=True)
class Reindexed:
    """What :meth:`rehab_app.clinic.Clinic.reindex` did: how many patients and runs it
    indexed, and every file or folder it skipped (one line each when printed)."""

    patients: int
    runs: int
    skipped: tuple[Skipped, ...] = ()


def read_patient_file(path: pathlib.Path) -> PatientFile:
    """The checked content of one patient file (see the module docstring); refused:
    :class:`InvalidInputError` naming the field (``source``: the file's name)."""
    path = pathlib.Path(path)
    source = display_name(path.name)
    data = read_json_file(path)
    if not isinstance(data, dict) or "patient" not in data:
        raise InvalidInputError.single("(file)", type(data).__name__, "must be a JSON object "
                                       "with the patient's record under \"patient\"",
                                       source=source)
    extra = sorted(set(data) - {"patient", "rom_measurements"})
    if extra:
        raise InvalidInputError.single(extra[0], data[extra[0]], "is not a field of a patient "
                                       "file (patient, rom_measurements)", source=source)
    patient = patient_from_data(data["patient"], source=source, prefix="patient")
    if patient.code != path.stem:
        raise InvalidInputError.single(
            "patient.code", patient.code, f"must be {path.stem!r}, the file's name: a file "
            "named for one patient holding another's record is not trusted", source=source)
    measurements = data.get("rom_measurements", [])
    if not isinstance(measurements, list):
        raise InvalidInputError.single("rom_measurements", type(measurements).__name__,
                                       "must be a list of measurements", source=source)
    record = patient_to_json_data(patient)
    measured = tuple(_measurement(record, k, m, source) for k, m in enumerate(measurements))
    return PatientFile(path, patient, measured)


def _measurement(record: dict[str, Any], k: int, item: Any,
                 source: str) -> tuple[str, RangeOfMotion]:
    """One earlier measurement, checked as the record holding it would be."""
    field = f"rom_measurements[{k}]"
    if not isinstance(item, dict) or set(item) != {"joint", "from_deg", "to_deg",
                                                    "measured_on"}:
        raise InvalidInputError.single(field, item, "must be an object of joint, from_deg, "
                                       "to_deg and measured_on", source=source)
    joint = item["joint"]
    if joint not in JOINT_NAMES:
        raise InvalidInputError.single(f"{field}.joint", joint,
                                       "must be one of: " + ", ".join(JOINT_NAMES),
                                       source=source)
    rom = {key: item[key] for key in ("from_deg", "to_deg", "measured_on")}
    try:
        patient = patient_from_data({**record, f"rom_{joint}": rom})
    except InvalidInputError as exc:
        raise InvalidInputError(
            [p.at(p.field.replace(f"rom_{joint}", field, 1))
             for p in exc.problems], source=source) from None
    checked = patient.rom(joint)
    assert checked is not None  # it was just given
    return joint, checked


__all__ = ["PatientFile", "Reindexed", "Skipped", "read_patient_file"]
