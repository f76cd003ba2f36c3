"""The clinic's database (rehab_app.clinic): schema, pragmas, transactions, concurrency,
rebuilding from the files."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest

from rehab_app.clinic import SCHEMA_VERSION, Clinic
from rehab_app.clinic_schema import connect
from rehab_app.clinic_files import Reindexed
from rehab_app.engine.runner import run_session
from rehab_app.errors import ClinicBusyError, InvalidInputError, UnknownNameError
from tests.conftest import short_session

BODY = {"sex": "female", "height_m": 1.70, "mass_kg": 65.0}


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """One recorded 2 s run for patient P-0001."""
    runs = tmp_path_factory.mktemp("runs")
    result = run_session(short_session(2.0, patient="P-0001"), runs_dir=runs,
                         keep_samples=False)
    assert result.run_dir is not None
    return result.run_dir


def _files(clinic: Clinic) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in clinic.patients_dir.glob("*")}


def test_schema_version_and_pragmas(tmp_path):
    clinic = Clinic(tmp_path / "data")
    assert SCHEMA_VERSION == 1 and clinic.schema_version() == 1
    assert clinic.path.is_file() and clinic.patients_dir.is_dir()
    with sqlite3.connect(clinic.path) as raw:  # WAL is kept in the file
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert raw.execute("PRAGMA user_version").fetchone()[0] == 1
    db = connect(clinic.path)
    try:
        assert db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        with pytest.raises(sqlite3.IntegrityError):
            db.execute("INSERT INTO run_joints (folder, joint) VALUES ('/nowhere', 'elbow')")
    finally:
        db.close()
    Clinic(tmp_path / "data")  # opening again changes nothing
    assert clinic.schema_version() == 1


def test_a_newer_schema_is_refused(tmp_path):
    clinic = Clinic(tmp_path)
    with sqlite3.connect(clinic.path) as raw:
        raw.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(InvalidInputError, match="newer than this software"):
        Clinic(tmp_path)


def test_data_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "data").write_text("x")
    with pytest.raises(InvalidInputError, match="--data"):
        Clinic(tmp_path / "data")


def test_workstations_opening_a_new_clinic_at_once_all_succeed(tmp_path):
    # SQLite refuses a second connection's switch to write-ahead logging at once ("database
    # is locked") instead of waiting: seen when several opened a new folder together.
    def opener(data, start: threading.Barrier, errors: list[BaseException]) -> None:
        try:
            start.wait()
            Clinic(data)
        except BaseException as exc:
            errors.append(exc)

    for trial in range(30):
        data = tmp_path / f"data{trial}"
        errors: list[BaseException] = []
        start = threading.Barrier(4, timeout=60)
        threads = [threading.Thread(target=opener, args=(data, start, errors), daemon=True)
                   for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
        assert not errors, errors
        assert Clinic(data).schema_version() == SCHEMA_VERSION


def test_concurrent_writers_lose_nothing(tmp_path, run_folder):
    data = tmp_path / "data"
    errors: list[BaseException] = []
    codes: list[str] = []
    lock = threading.Lock()
    start = threading.Barrier(3, timeout=60)  # one that fails to open breaks it, not hangs

    def adder(tag: str) -> None:
        try:
            clinic = Clinic(data)  # each its own, like two processes
            start.wait()
            for i in range(20):
                code = clinic.add_patient({**BODY, "display_name": f"{tag} {i}"}).code
                with lock:
                    codes.append(code)
        except BaseException as exc:
            errors.append(exc)

    def indexer() -> None:
        try:
            clinic = Clinic(data)
            start.wait()
            for _ in range(20):
                assert clinic.index_run(run_folder) is not None
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=adder, args=(t,), daemon=True) for t in ("a", "b")]
    threads.append(threading.Thread(target=indexer, daemon=True))
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert len(codes) == 40 and len(set(codes)) == 40
    clinic = Clinic(data)
    assert sorted(codes) == [f"P-{n:04d}" for n in range(1, 41)]
    assert [p.code for p in clinic.patients()] == sorted(codes)
    names = {p.display_name for p in clinic.patients()}
    assert names == {f"{t} {i}" for t in "ab" for i in range(20)}
    assert sorted(p.stem for p in clinic.patients_dir.glob("*.json")) == sorted(codes)
    assert len(clinic.runs()) == 1
    clinic.index_run(run_folder)  # P-0001 exists now: the run is theirs
    assert [r.folder for r in clinic.history("P-0001")] == [run_folder.resolve()]


def test_a_failing_write_leaves_nothing(tmp_path, monkeypatch):
    clinic = Clinic(tmp_path)
    clinic.add_patient({**BODY, "code": "P-0001", "display_name": "First",
                        "rom_elbow": {"from_deg": 0, "to_deg": 120,
                                      "measured_on": "2024-01-01"}})
    files, rom = _files(clinic), clinic.rom_history("P-0001")
    with pytest.raises(InvalidInputError, match="already"):
        clinic.add_patient({**BODY, "code": "P-0001", "display_name": "Second",
                            "rom_elbow": {"from_deg": 10, "to_deg": 100,
                                          "measured_on": "2024-02-01"}})
    with pytest.raises(InvalidInputError, match="height_m"):
        clinic.update_patient("P-0001", {"height_m": 3.0,
                                         "rom_elbow": {"from_deg": 10, "to_deg": 100,
                                                       "measured_on": "2024-02-01"}})
    with pytest.raises(UnknownNameError):
        clinic.update_patient("P-0009", {"mass_kg": 60.0})
    assert _files(clinic) == files and clinic.rom_history("P-0001") == rom
    assert [p.display_name for p in clinic.patients()] == ["First"]

    def broken(self, db, patient):
        raise OSError("disk full")

    monkeypatch.setattr(Clinic, "_write_patient_file", broken)
    with pytest.raises(OSError):
        clinic.add_patient({**BODY, "code": "P-0002"})
    with pytest.raises(OSError):
        clinic.update_patient("P-0001", {"mass_kg": 80.0})
    monkeypatch.undo()
    assert [p.code for p in clinic.patients()] == ["P-0001"]
    assert clinic.patient("P-0001").mass_kg == 65.0
    assert _files(clinic) == files


def test_unicode_is_kept_as_typed(tmp_path):
    clinic = Clinic(tmp_path)
    name = "Zoë Ærø-Łukasz 王小明 Ἀθηνᾶ"
    notes = "Schulter: Außenrotation ↓\n\tmüde — 疲れた ✓"
    clinic.add_patient({**BODY, "code": "P-0001", "display_name": name, "notes": notes,
                        "diagnosis": "Schlaganfall (ü)"})
    assert clinic.patient("P-0001").display_name == name
    assert clinic.patient("P-0001").notes == notes
    assert clinic.patients("王小明")[0].code == "P-0001"
    assert name in (clinic.patients_dir / "P-0001.json").read_text(encoding="utf-8")
    for path in clinic.data_dir.glob("clinic.sqlite3*"):
        path.unlink()
    again = Clinic(tmp_path)
    assert again.reindex([]) == Reindexed(1, 0)
    assert again.patient("P-0001").display_name == name
    assert again.patient("P-0001").notes == notes


def test_reindex_restores_patients_and_history(tmp_path, run_folder):
    clinic = Clinic(tmp_path / "data")
    clinic.add_patient({**BODY, "code": "P-0001", "display_name": "One"})
    clinic.add_patient({**BODY, "sex": "male"})
    record = clinic.index_run(run_folder)
    assert record is not None and record.patient == "P-0001"
    clinic.set_note(run_folder, "calm, no pain")
    before = clinic.history("P-0001")
    assert len(before) == 1 and before[0].note == "calm, no pain"
    for path in clinic.data_dir.glob("clinic.sqlite3*"):
        path.unlink()
    fresh = Clinic(tmp_path / "data")
    assert fresh.patients() == [] and fresh.runs() == []
    assert fresh.reindex([run_folder.parent, tmp_path / "absent"]) == Reindexed(2, 1)
    assert [p.code for p in fresh.patients()] == ["P-0001", "P-0002"]
    assert fresh.history("P-0001") == before
    assert fresh.reindex([run_folder.parent]) == Reindexed(2, 1)  # again: the same, no duplicates
    assert fresh.history("P-0001") == before and len(fresh.runs()) == 1


@pytest.mark.slow
def test_a_write_while_another_program_holds_the_database_gives_up_saying_so(tmp_path):
    clinic = Clinic(tmp_path)
    other = sqlite3.connect(clinic.path, isolation_level=None)  # another program, writing
    other.execute("BEGIN IMMEDIATE")
    try:
        t0 = time.monotonic()
        with pytest.raises(ClinicBusyError, match="another program is writing to the clinic "
                           "database .*; try again"):
            clinic.add_patient({**BODY, "code": "P-0001"})
        assert time.monotonic() - t0 < 15.0  # it waited 30 s, then "database is locked"
    finally:
        other.rollback()
        other.close()
    assert clinic.patients() == [] and list(clinic.patients_dir.iterdir()) == []
    assert clinic.add_patient({**BODY}).code == "P-0001"  # free again: written at once


def test_a_code_the_numbering_cannot_continue_does_not_stop_it(tmp_path):
    clinic = Clinic(tmp_path)
    clinic.add_patient({**BODY, "code": "P-99999999999999"})  # valid, the longest code
    assert clinic.next_code() == "P-0001"
    assert clinic.add_patient({**BODY}).code == "P-0001"
    clinic.add_patient({**BODY, "code": "P-0041"})
    assert clinic.add_patient({**BODY}).code == "P-0042"


def test_a_new_clinic_folder_is_the_users_alone(tmp_path):
    """Patient records follow the user's umask like every file (one policy), inside a
    clinic folder nobody else can enter."""
    clinic = Clinic(tmp_path / "new" / "clinic")
    clinic.add_patient({**BODY, "display_name": "Private"})
    for folder in (clinic.data_dir, clinic.patients_dir):
        assert folder.stat().st_mode & 0o777 == 0o700, folder
    existing = tmp_path / "shared"
    existing.mkdir(mode=0o750)
    existing.chmod(0o750)
    Clinic(existing)
    assert existing.stat().st_mode & 0o777 == 0o750, "a folder the user made is left as it is"
