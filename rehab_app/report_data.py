"""A run folder as the session report reads it: the session, the final metrics (or, for
an interrupted run, metrics recomputed from the samples that reached the disk), the
samples, and the therapist's note.

:func:`read_run_record` refuses, as :class:`rehab_app.errors.InvalidInputError` naming the
folder, anything that is not a readable run folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
from typing import Any

import numpy as np

from rehab_app.clinic import NOTE_FILE
from rehab_app.engine.jit import records
from rehab_app.engine.kernels.metrics import METRICS, add_rows
from rehab_app.engine.layout import LAYOUT, MODE_SAFE_STOP
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import read_json_file
from rehab_app.metrics import Metrics
from rehab_app.recording import load_samples, metrics_summary
from rehab_app.run_folders import run_state

REQUIRED_COLUMNS: tuple[str, ...] = (
    "t",
    *(f"{p}_{j}" for p in ("q_d", "q", "dq_d", "dq", "u") for j in JOINT_NAMES),
)


@dataclasses.dataclass
class RunRecord:
    """A run folder as read for the report.

    Attributes:
        path: The run folder.
        record: Content of ``session.json`` (``session``, ``software``, ``started_at``…).
        metrics: Final metrics, or for an interrupted run metrics recomputed from
            ``samples`` (with ``status`` ``incomplete``).
        samples: Columns of ``samples.csv`` (SI units), complete lines only.
    """

    path: pathlib.Path
    record: dict[str, Any]
    metrics: Metrics
    samples: dict[str, np.ndarray]

    @property
    def session(self) -> dict[str, Any]:
        return self.record.get("session", {})

    @property
    def status(self) -> str:
        return self.metrics.status

    @property
    def n_samples(self) -> int:
        return len(self.samples["t"])

    @property
    def stop_time_s(self) -> float | None:
        return self.metrics.stopped_at_s

    @property
    def reason(self) -> str | None:
        return self.metrics.reason

    def joint(self, prefix: str) -> np.ndarray:
        """Per-joint columns ``<prefix>_<joint>``, shape ``(samples, n_joints)``."""
        return np.column_stack([self.samples[f"{prefix}_{j}"] for j in JOINT_NAMES])

    def safe_stop_mask(self) -> np.ndarray:
        mode = self.samples.get("mode")
        if mode is None:
            return np.zeros(self.n_samples, dtype=bool)
        return mode == MODE_SAFE_STOP


def _not_a_run(path: pathlib.Path, why: str) -> InvalidInputError:
    return InvalidInputError.single(
        "RUN_DIR", path.name, f"is not a run folder ({why}); run folders are made by "
        "'rehab-app run' and hold session.json, samples.csv and metrics.json",
        source=str(path),
    )


def read_run_record(run_dir: pathlib.Path | str) -> RunRecord:
    """Read a run folder for the report; :class:`InvalidInputError` if it is not one."""
    path = pathlib.Path(run_dir)
    if not path.exists():
        raise InvalidInputError.single("RUN_DIR", path.name, "does not exist", source=str(path))
    if not path.is_dir():
        raise _not_a_run(path, "not a folder")
    missing = [n for n in ("session.json", "samples.csv") if not (path / n).exists()]
    if missing:
        raise _not_a_run(path, "no " + " or ".join(missing))
    record = read_json_file(path / "session.json")
    if not isinstance(record, dict) or not isinstance(record.get("session"), dict):
        raise _not_a_run(path, "session.json holds no session")
    samples_path = str(path / "samples.csv")
    try:
        samples = load_samples(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidInputError.single(
            "(file)", "samples.csv", f"must hold the run's numeric samples ({exc})",
            source=samples_path,
        ) from None
    absent = [c for c in REQUIRED_COLUMNS if c not in samples]
    if absent:
        raise InvalidInputError.single(
            "(file)", "samples.csv",
            "must have the columns of a run; missing " + ", ".join(absent), source=samples_path,
        )
    run = run_state(path)  # as the lists show it: its files present and agreeing
    if run.damaged:
        raise _not_a_run(path, f"damaged: {run.problem}")
    metrics = run.metrics
    if metrics.status == "incomplete":
        metrics = _metrics_from_samples(samples, record)
    return RunRecord(path, record, metrics, samples)


def _first_cycle_s(session: dict[str, Any]) -> float:
    """Length of the longest joint's cycle (steady state starts after it), s."""
    cycles = []
    protocol = session.get("protocol", {})
    for joint in JOINT_NAMES:
        motion = protocol.get(joint)
        if isinstance(motion, dict):
            try:
                cycles.append(float(motion["period_s"]) + 2.0 * float(motion.get("hold_s", 0.0)))
            except (KeyError, TypeError, ValueError):
                continue
    return max(cycles, default=0.0)


def _metrics_from_samples(samples: dict[str, np.ndarray], record: dict[str, Any]) -> Metrics:
    """Metrics of an interrupted run, from the samples on disk (``status`` ``incomplete``)."""
    session = record.get("session", {})
    n = len(samples["t"])
    try:
        dt = float(session.get("plant", {}).get("dt_s", 0.001))
    except (TypeError, ValueError):
        dt = 0.001
    controller = session.get("controller", {}).get("name")
    metrics = Metrics(status="incomplete",
                      duration_s=round(float(samples["t"][-1]) + dt, 6) if n else 0.0, steps=n,
                      controller=controller if isinstance(controller, str) else None)
    if n:
        rows = np.column_stack([samples.get(c, np.zeros(n)) for c in LAYOUT.columns])
        sums = records(np.zeros(1, METRICS))
        steady_after = _first_cycle_s(session)
        add_rows(sums[0], rows, dt, steady_after)
        metrics = metrics.with_summary(metrics_summary(sums[0], dt, steady_after))
    return metrics


def therapist_note(run_dir: pathlib.Path | str) -> str:
    """The therapist's note kept in the run folder (``""`` if none)."""
    with contextlib.suppress(InvalidInputError, KeyError, TypeError, OSError):
        note = read_json_file(pathlib.Path(run_dir) / NOTE_FILE)["note"]
        if isinstance(note, str):
            return note.strip()
    return ""


__all__ = ["REQUIRED_COLUMNS", "RunRecord", "read_run_record", "therapist_note"]
