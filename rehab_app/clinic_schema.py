"""The clinic database's schema: its forward migrations, applied in order to a database
older than this software (its version is ``PRAGMA user_version``; see :mod:`rehab_app.clinic`),
and how a connection to it is opened (write-ahead logging, foreign keys, waiting for
another writer)."""

from __future__ import annotations

import pathlib
import sqlite3
import time

BUSY_TIMEOUT_S = 30.0
"""How long opening a new clinic waits for another program that is creating it."""
WRITE_WAIT_S = 5.0
"""How long a change waits for another program's change to the database (a write takes
milliseconds: a longer wait means that program is stuck, or holds the database open)."""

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


def connect(path: pathlib.Path) -> sqlite3.Connection:
    """A connection to the clinic database at ``path``, its pragmas set."""
    db = sqlite3.connect(path, timeout=BUSY_TIMEOUT_S, isolation_level=None,
                         check_same_thread=False)
    _write_ahead_logging(db)
    db.execute("PRAGMA foreign_keys = ON")
    db.execute("PRAGMA synchronous = NORMAL")
    return db


def _write_ahead_logging(db: sqlite3.Connection) -> None:
    """Switch a new database to WAL, once. SQLite answers "database is locked" at once, without
    waiting out the busy timeout, when two connections make that switch together (two
    workstations opening a new clinic): the switch is retried until the timeout instead.
    Where WAL is not available SQLite keeps its rollback journal, as before."""
    if db.execute("PRAGMA journal_mode").fetchone()[0] == "wal":
        return
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            db.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def is_busy(exc: sqlite3.OperationalError) -> bool:
    """SQLite's "database is locked" (another connection holds the write lock)."""
    return "locked" in str(exc) or "busy" in str(exc)
