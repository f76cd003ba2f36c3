"""The clinic's database: patients, and the index of their runs.

One SQLite file, ``<data>/clinic.sqlite3`` (``--data``, default ``./clinic``, created on
first use), opened with write-ahead logging and foreign keys on; every write is one
transaction (``BEGIN IMMEDIATE``: two dashboards and a command-line run may write at
once; each waits for the other, up to :data:`WRITE_WAIT_S`, then gives up with
:class:`~rehab_app.errors.ClinicBusyError`, nothing written). The schema has a version
(``PRAGMA user_version``) and forward migrations (:data:`MIGRATIONS`), applied in order
when a database older than this software is opened; a newer one is refused.

**The database never holds the only copy.** Each patient record is also written, atomically,
to ``<data>/patients/<code>.json``; a run's samples, session and metrics stay in its run
folder, whose ``session.json`` names its patient. The ``runs`` tables are an index of
those folders (:meth:`Clinic.index_run`), and :meth:`Clinic.reindex` rebuilds patients and
history from the files (``rehab-app clinic reindex``).

For a clinic that outgrows one workstation: the SQL here is plain (no SQLite-only syntax
beyond the pragmas of :func:`rehab_app.clinic_schema.connect` and ``INSERT OR IGNORE``,
``ON CONFLICT DO NOTHING`` in PostgreSQL); pointing it at PostgreSQL needs a driver
(psycopg), ``%s`` placeholders instead of ``?``, ``SERIAL`` for the integer keys, and the
run folders on storage every workstation mounts at the same path.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import pathlib
import sqlite3
from collections.abc import Iterable, Iterator
from typing import Any

from rehab_app.clinic_files import Reindexed, Skipped, read_patient_file
from rehab_app.clinic_schema import (
    MIGRATIONS,
    SCHEMA_VERSION,
    WRITE_WAIT_S,
    connect,
    is_busy,
    statements,
)
from rehab_app.errors import ClinicBusyError, InvalidInputError, UnknownPatientError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import write_json
from rehab_app.patients import (
    CODE_PREFIX,
    CODE_RE,
    Patient,
    patient_from_data,
    patient_to_json_data,
)
from rehab_app.run_folders import run_state
from rehab_app.run_records import (
    NOTE_FILE,
    JointResult,
    RunRecord,
    note_text,
    read_note,
    run_from_folder,
)

DEFAULT_DATA_DIR = pathlib.Path("clinic")
DATABASE_NAME = "clinic.sqlite3"
PRIVATE_FOLDER = 0o700
"""The mode of a clinic folder this software creates."""


class Clinic:
    """The database in ``data_dir`` (see the module docstring)."""

    def __init__(self, data_dir: pathlib.Path | str = DEFAULT_DATA_DIR) -> None:
        self.data_dir = pathlib.Path(data_dir)
        if self.data_dir.exists() and not self.data_dir.is_dir():
            raise InvalidInputError.single("--data", str(self.data_dir),
                                           "must be a folder (the clinic's data)")
        try:
            # A new clinic folder is the user's alone (0700): the patients' records and
            # the database follow the user's umask like every other file, but nobody
            # else can reach them.
            self.data_dir.parent.mkdir(parents=True, exist_ok=True)
            self.data_dir.mkdir(mode=PRIVATE_FOLDER, exist_ok=True)
            self.patients_dir.mkdir(mode=PRIVATE_FOLDER, exist_ok=True)
        except OSError as exc:
            raise InvalidInputError.single("--data", str(self.data_dir),
                                           f"cannot be created ({exc.strerror})") from None
        with self._connection() as db:
            self._migrate(db)

    @property
    def path(self) -> pathlib.Path:
        return self.data_dir / DATABASE_NAME

    @property
    def patients_dir(self) -> pathlib.Path:
        return self.data_dir / "patients"

    # -- connections --------------------------------------------------------------------------

    @contextlib.contextmanager
    def _connection(self) -> Iterator[sqlite3.Connection]:
        db = connect(self.path)
        try:
            yield db
        finally:
            db.close()

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One transaction: committed if the block ends, rolled back if it raises; refused
        (:class:`ClinicBusyError`) if another program holds the database's write lock for
        longer than :data:`WRITE_WAIT_S`."""
        with self._connection() as db:
            db.execute(f"PRAGMA busy_timeout = {round(WRITE_WAIT_S * 1000)}")
            try:
                db.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as exc:
                if not is_busy(exc):
                    raise
                raise ClinicBusyError(
                    f"another program is writing to the clinic database {self.path}; "
                    "try again (nothing was changed)") from None
            try:
                yield db
            except BaseException:
                db.rollback()
                raise
            db.commit()

    def _migrate(self, db: sqlite3.Connection) -> None:
        version = db.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise InvalidInputError.single(
                "--data", str(self.path),
                f"holds a clinic database of schema {version}, newer than this software "
                f"reads ({SCHEMA_VERSION}): upgrade rehab_app")
        if version == SCHEMA_VERSION:
            return
        db.execute("BEGIN IMMEDIATE")
        try:
            version = db.execute("PRAGMA user_version").fetchone()[0]  # another may have
            for number in range(version, SCHEMA_VERSION):
                for statement in statements(MIGRATIONS[number]):
                    db.execute(statement)
                db.execute(f"PRAGMA user_version = {number + 1}")
        except BaseException:
            db.rollback()
            raise
        db.commit()

    def schema_version(self) -> int:
        with self._connection() as db:
            return db.execute("PRAGMA user_version").fetchone()[0]

    # -- patients -----------------------------------------------------------------------------

    def next_code(self) -> str:
        """The next free code ``P-0001``, ``P-0002``…"""
        with self._connection() as db:
            return _next_code(db)

    def add_patient(self, data: dict[str, Any]) -> Patient:
        """Validate and add a patient; a missing ``code`` gets the next free one. Refused
        (:class:`InvalidInputError`) if the code exists."""
        with self._write() as db:
            data = dict(data)
            if not data.get("code"):
                data["code"] = _next_code(db)
            patient = patient_from_data(data)
            if db.execute("SELECT 1 FROM patients WHERE code = ?", (patient.code,)).fetchone():
                raise InvalidInputError.single("code", patient.code,
                                               "is already a patient's code: choose another")
            now = _now()
            db.execute("INSERT INTO patients (code, record, display_name, created_at, "
                       "updated_at) VALUES (?, ?, ?, ?, ?)",
                       (patient.code, _record_json(patient), patient.display_name, now, now))
            _add_rom(db, patient)
            self._write_patient_file(db, patient)  # inside the transaction: both or neither
        return patient

    def update_patient(self, code: str, changes: dict[str, Any]) -> Patient:
        """Change some fields of a patient's record (the code stays)."""
        with self._write() as db:
            current = _patient_row(db, code)
            data = {**patient_to_json_data(current), **changes, "code": current.code}
            patient = patient_from_data(data)
            db.execute("UPDATE patients SET record = ?, display_name = ?, updated_at = ? "
                       "WHERE code = ?",
                       (_record_json(patient), patient.display_name, _now(), patient.code))
            _add_rom(db, patient)
            self._write_patient_file(db, patient)
        return patient

    def patient(self, code: str) -> Patient:
        with self._connection() as db:
            return _patient_row(db, code)

    def patients(self, search: str = "") -> list[Patient]:
        """Every patient, by code; ``search`` keeps those whose code, name or diagnosis
        contains it (case-insensitive)."""
        with self._connection() as db:
            rows = db.execute("SELECT record FROM patients ORDER BY code").fetchall()
        patients = [patient_from_data(json.loads(row[0])) for row in rows]
        needle = search.strip().casefold()
        if needle:
            patients = [p for p in patients if needle in
                        f"{p.code} {p.display_name} {p.diagnosis}".casefold()]
        return patients

    def rom_history(self, code: str) -> list[tuple[str, str, float, float]]:
        """Every range of motion measured for ``code``: (date, joint, from, to), by date."""
        with self._connection() as db:
            _patient_row(db, code)
            return [tuple(row) for row in db.execute(
                "SELECT measured_on, joint, from_deg, to_deg FROM rom_measurements "
                "WHERE patient = ? ORDER BY measured_on, joint", (code,))]

    def _write_patient_file(self, db: sqlite3.Connection, patient: Patient) -> None:
        """The record and every range of motion measured, as the database has them in
        this transaction (what :meth:`reindex` restores)."""
        measured = [
            {"joint": joint, "from_deg": lo, "to_deg": hi, "measured_on": day}
            for day, joint, lo, hi in db.execute(
                "SELECT measured_on, joint, from_deg, to_deg FROM rom_measurements "
                "WHERE patient = ? ORDER BY measured_on, joint", (patient.code,))]
        write_json(self.patients_dir / f"{patient.code}.json",
                   {"patient": patient_to_json_data(patient), "rom_measurements": measured})

    # -- runs ---------------------------------------------------------------------------------

    def index_run(self, folder: pathlib.Path | str) -> RunRecord | None:
        """Index (or index again) one run folder; ``None`` if it is not a run whose
        session can be read. A run for a patient the clinic does not know is indexed
        without one."""
        record = run_from_folder(pathlib.Path(folder).resolve())
        if record is None:
            return None
        with self._write() as db:
            known = record.patient is not None and db.execute(
                "SELECT 1 FROM patients WHERE code = ?", (record.patient,)).fetchone()
            patient = record.patient if known else None
            db.execute("DELETE FROM runs WHERE folder = ?", (str(record.folder),))
            db.execute(
                "INSERT INTO runs (folder, patient, session_name, protocol, started_at, "
                "duration_s, status, reason, emergency_stops, paused_s, note) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (str(record.folder), patient, record.session_name, record.protocol,
                 record.started_at, record.duration_s, record.status, record.reason,
                 record.emergency_stops, record.paused_s, record.note))
            db.executemany(
                "INSERT INTO run_joints VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(str(record.folder), j.joint, j.repetitions, j.repetitions_planned,
                  j.range_deg[0], j.range_deg[1], j.rmse_deg, j.peak_torque_nm,
                  j.resistance_nm) for j in record.joints])
        return record

    def history(self, code: str) -> list[RunRecord]:
        """The indexed runs of ``code``, oldest first."""
        with self._connection() as db:
            _patient_row(db, code)
            return _runs(db, "WHERE patient = ? ORDER BY started_at, folder", (code,))

    def runs(self, limit: int | None = None) -> list[RunRecord]:
        """Every indexed run, newest first."""
        with self._connection() as db:
            tail = "" if limit is None else f" LIMIT {int(limit)}"
            return _runs(db, "ORDER BY started_at DESC, folder DESC" + tail, ())

    def set_note(self, folder: pathlib.Path | str, note: str) -> RunRecord:
        """The therapist's note on a run: written to its folder, then indexed."""
        folder = pathlib.Path(folder).resolve()
        text = note_text(note)
        if not (folder / "session.json").is_file():
            raise InvalidInputError.single("run", str(folder), "is not a run folder")
        write_json(folder / NOTE_FILE, {"note": text, "written_at": _now()})
        record = self.index_run(folder)
        assert record is not None
        return record

    # -- rebuilding ---------------------------------------------------------------------------

    def reindex(self, runs_dirs: Iterable[pathlib.Path | str]) -> Reindexed:
        """Rebuild the database from the files: patients from ``<data>/patients`` (each
        file checked as ``patient add`` checks its input: :mod:`rehab_app.clinic_files`),
        runs from the folders in ``runs_dirs``. A file that fails a check, or whose record
        differs from the one the database holds for that code, is skipped and said, never
        written over a record."""
        files, skipped = [], []
        for path in sorted(self.patients_dir.glob("*.json")):
            try:
                files.append(read_patient_file(path))
            except InvalidInputError as exc:
                skipped.append(Skipped(path, "; ".join(str(p) for p in exc.problems)))
        indexed = 0
        with self._write() as db:
            for file in files:
                patient = file.patient
                row = db.execute("SELECT record FROM patients WHERE code = ?",
                                 (patient.code,)).fetchone()
                if row is not None and patient_from_data(json.loads(row[0])) != patient:
                    skipped.append(Skipped(file.path, (
                        f"differs from the record the database holds for {patient.code}, "
                        "which is kept (rebuild from an empty database to take the file's)")))
                    continue
                if row is None:
                    now = _now()
                    db.execute("INSERT INTO patients (code, record, display_name, "
                               "created_at, updated_at) VALUES (?, ?, ?, ?, ?)",
                               (patient.code, _record_json(patient), patient.display_name,
                                now, now))
                _add_rom(db, patient)
                for joint, rom in file.measured:  # the earlier ones, as the file keeps them
                    db.execute("INSERT OR IGNORE INTO rom_measurements (patient, joint, "
                               "from_deg, to_deg, measured_on) VALUES (?, ?, ?, ?, ?)",
                               (patient.code, joint, rom.from_deg, rom.to_deg,
                                rom.measured_on))
                indexed += 1
        count = 0
        for runs_dir in runs_dirs:
            runs_dir = pathlib.Path(runs_dir)
            if not runs_dir.is_dir():
                continue
            for folder in sorted(runs_dir.iterdir()):
                if not folder.is_dir() or folder.name.startswith("."):
                    continue
                if self.index_run(folder) is not None:
                    count += 1
                else:
                    skipped.append(Skipped(folder, run_state(folder).problem
                                           or "not a run folder"))
        skipped.sort(key=lambda s: str(s.path))
        return Reindexed(indexed, count, tuple(skipped))


# -- helpers ---------------------------------------------------------------------------------


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def _record_json(patient: Patient) -> str:
    return json.dumps(patient_to_json_data(patient), ensure_ascii=False, sort_keys=True)


def _next_code(db: sqlite3.Connection) -> str:
    """One more than the largest ``P-<number>`` whose successor is still a valid code (a
    code given by hand that cannot be continued, ``P-99999999999999``, is passed over)."""
    numbers = [int(digits) for (code,) in db.execute(
        "SELECT code FROM patients WHERE code LIKE ?", (CODE_PREFIX + "%",))
        if (digits := code[len(CODE_PREFIX):]).isascii() and digits.isdigit()
        and CODE_RE.fullmatch(_numbered(int(digits) + 1))]
    return _numbered(max(numbers, default=0) + 1)


def _numbered(number: int) -> str:
    return f"{CODE_PREFIX}{number:04d}"


def _patient_row(db: sqlite3.Connection, code: str) -> Patient:
    row = db.execute("SELECT record FROM patients WHERE code = ?", (code,)).fetchone()
    if row is None:
        raise UnknownPatientError("patient", code)
    return patient_from_data(json.loads(row[0]))


def _add_rom(db: sqlite3.Connection, patient: Patient) -> None:
    for joint in JOINT_NAMES:
        rom = patient.rom(joint)
        if rom is not None:
            db.execute("INSERT OR IGNORE INTO rom_measurements (patient, joint, from_deg, "
                       "to_deg, measured_on) VALUES (?, ?, ?, ?, ?)",
                       (patient.code, joint, rom.from_deg, rom.to_deg, rom.measured_on))


def _runs(db: sqlite3.Connection, where: str, args: tuple) -> list[RunRecord]:
    rows = db.execute(
        "SELECT folder, patient, session_name, protocol, started_at, duration_s, status, "
        f"reason, emergency_stops, paused_s, note FROM runs {where}", args).fetchall()
    out = []
    for row in rows:
        joints = tuple(
            JointResult(j[0], j[1], j[2], (j[3], j[4]), j[5], j[6], j[7])
            for j in db.execute(
                "SELECT joint, repetitions, repetitions_planned, range_from_deg, "
                "range_to_deg, rmse_deg, peak_torque_nm, resistance_nm FROM run_joints "
                "WHERE folder = ?", (row[0],)))
        order = {name: i for i, name in enumerate(JOINT_NAMES)}
        joints = tuple(sorted(joints, key=lambda j: order.get(j.joint, 99)))
        (folder, patient, session_name, protocol, started_at, duration_s, status, reason,
         emergency_stops, paused_s, note) = row
        out.append(RunRecord(pathlib.Path(folder), patient, session_name, protocol, started_at,
                             duration_s, status, reason, emergency_stops, paused_s, note,
                             joints))
    return out


__all__ = ["DEFAULT_DATA_DIR", "NOTE_FILE", "SCHEMA_VERSION", "Clinic", "JointResult",
           "RunRecord", "read_note"]
