"""The clinic database's schema: its forward migrations, applied in order to a database
older than this software (its version is ``PRAGMA user_version``; see :mod:`rehab_app.clinic`)."""

from __future__ import annotations

MIGRATIONS: tuple[str, ...] = (
    # 1: patients, their measured ranges of motion, the index of runs.
    """
    CREATE TABLE patients (
        code TEXT PRIMARY KEY,
        record TEXT NOT NULL,            -- the Patient as JSON (patients.py)
        display_name TEXT NOT NULL DEFAULT '',
        created_at TEXT NOT NULL,
        updated_at TEXT NOT NULL
    );
    CREATE TABLE rom_measurements (
        id INTEGER PRIMARY KEY,
        patient TEXT NOT NULL REFERENCES patients(code) ON DELETE CASCADE,
        joint TEXT NOT NULL,
        from_deg REAL NOT NULL,
        to_deg REAL NOT NULL,
        measured_on TEXT NOT NULL,
        UNIQUE (patient, joint, measured_on, from_deg, to_deg)
    );
    CREATE TABLE runs (
        folder TEXT PRIMARY KEY,         -- absolute path of the run folder
        patient TEXT REFERENCES patients(code) ON DELETE SET NULL,
        session_name TEXT NOT NULL,
        protocol TEXT NOT NULL,
        started_at TEXT NOT NULL,
        duration_s REAL,
        status TEXT NOT NULL,
        reason TEXT NOT NULL DEFAULT '',
        emergency_stops INTEGER NOT NULL DEFAULT 0,
        paused_s REAL,
        note TEXT NOT NULL DEFAULT ''
    );
    CREATE INDEX runs_by_patient ON runs (patient, started_at);
    CREATE TABLE run_joints (
        folder TEXT NOT NULL REFERENCES runs(folder) ON DELETE CASCADE,
        joint TEXT NOT NULL,
        repetitions INTEGER,
        repetitions_planned INTEGER,
        range_from_deg REAL,
        range_to_deg REAL,
        rmse_deg REAL,
        peak_torque_nm REAL,
        resistance_nm REAL,
        PRIMARY KEY (folder, joint)
    );
    """,
)
SCHEMA_VERSION = len(MIGRATIONS)


def statements(script: str) -> list[str]:
    """The SQL statements of a migration script, its comments removed."""
    lines = [line.split("--", 1)[0] for line in script.splitlines()]
    return [s.strip() for s in "\n".join(lines).split(";") if s.strip()]
