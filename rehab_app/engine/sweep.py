"""Many sessions as batches: populations, conditions, controllers, in parallel.

A sweep is a list of :class:`SweepRun` — a complete session plus the values that were
swept to make it (its *labels*, the leading columns of each result row). Runs are grouped
into batches of the same length (the arms of a batch step together), each batch runs
through one :class:`rehab_app.engine.runner.Runner` on one core, and the batches are
spread over a pool of worker processes (any :class:`concurrent.futures.Executor` can
be given instead). Each run gives one flat row: its labels, its outcome and its metrics
per joint (``rmse_deg_shoulder``…), in the order of the runs, whatever the order the
batches finish in.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import math
import multiprocessing
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.machine import usable_cores
from rehab_app.metrics import Metrics
from rehab_app.protocols import Session
from rehab_app.session_files import session_from_data, session_to_json_data

METRIC_KEYS: tuple[str, ...] = (
    "rmse_deg", "rmse_steady_deg", "max_abs_error_deg", "first_cycle_max_error_deg",
    "peak_torque_nm", "rms_torque_nm",
    "chattering_nm_per_s", "chattering_rms_nm", "energy_j",
)
"""Per-joint metrics of ``metrics.json`` reported for each run, as ``<key>_<joint>``."""

OUTCOME_COLUMNS: tuple[str, ...] = (
    "status", "fault_reason", "warnings", "stopped_at_s", "duration_s",
    *(f"{key}_{joint}" for key in METRIC_KEYS for joint in JOINT_NAMES),
)
"""Columns of a result row after the labels."""

MAX_BATCH = 64
"""Arms per batch at most (one Pinocchio model of 128 joints)."""


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """One run of a sweep, self-contained and small to send to a worker.

    Attributes:
        index: Position in the sweep (rows come back in this order).
        labels: The swept values that made this run (leading columns of its row).
        session_json: The complete session, as compact JSON text.
    """

    index: int
    labels: tuple[tuple[str, Any], ...]
    session_json: str

    @classmethod
    def make(cls, index: int, session: Session, labels: dict[str, Any]) -> SweepRun:
        text = json.dumps(session_to_json_data(session), separators=(",", ":"))
        return cls(index, tuple(labels.items()), text)

    def session(self) -> Session:
        return session_from_data(json.loads(self.session_json), source=f"run {self.index}")

    @property
    def duration_s(self) -> float:
        return self.session().run_duration_s


def result_row(labels: dict[str, Any], status: str, reason: str | None,
               metrics: Metrics) -> dict[str, Any]:
    """One flat row: labels, outcome and per-joint metrics."""
    row: dict[str, Any] = dict(labels)
    warnings = sum(1 for e in metrics.events if e.get("kind") == "warning")
    row.update(status=status, fault_reason=reason, warnings=warnings,
               stopped_at_s=metrics.stopped_at_s, duration_s=metrics.duration_s)
    for key in METRIC_KEYS:
        values = getattr(metrics, key) or [None] * len(JOINT_NAMES)
        for joint, value in zip(JOINT_NAMES, values, strict=True):
            row[f"{key}_{joint}"] = value
    return row


def run_batch(runs: Sequence[SweepRun]) -> list[dict[str, Any]]:
    """Run ``runs`` as one batch (top-level, so a worker process can be handed it); one
    row per run, in order. An error in the engine is a row with status ``error`` (a
    bug to report), not an exception that ends the sweep."""
    from rehab_app.engine.runner import Runner

    sessions = [run.session() for run in runs]
    try:
        results = Runner(sessions).run()
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        return [result_row(dict(run.labels), "error", reason, Metrics()) for run in runs]
    return [result_row(dict(run.labels), r.status.value, r.reason, r.metrics)
            for run, r in zip(runs, results, strict=True)]


def batches(runs: Sequence[SweepRun], workers: int,
            max_batch: int = MAX_BATCH) -> list[list[SweepRun]]:
    """Runs grouped by length, cut into batches, the longest first: as few batches as
    keep every worker busy (the Python around each step is shared by more arms in a
    larger batch), at most ``max_batch`` arms each."""
    by_length: dict[float, list[SweepRun]] = {}
    for run in runs:
        by_length.setdefault(run.duration_s, []).append(run)
    out = []
    for length in sorted(by_length, reverse=True):
        group = by_length[length]
        count = max(min(max(workers, 1), len(group)), math.ceil(len(group) / max_batch))
        size = math.ceil(len(group) / count)
        out += [group[k:k + size] for k in range(0, len(group), size)]
    return out


def process_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """Worker processes for a sweep. They are forked where that is safe (Linux, no other
    thread running), so they start with the engine imported and its kernels loaded;
    otherwise started afresh (``spawn``), each loading the kernels from the disk cache."""
    methods = multiprocessing.get_all_start_methods()
    fork = "fork" in methods and threading.active_count() == 1
    context = multiprocessing.get_context("fork" if fork else "spawn")
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context)


def run_sweep(
    runs: Sequence[SweepRun],
    workers: int | None = None,
    executor: concurrent.futures.Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_rows: Callable[[list[dict[str, Any]]], None] | None = None,
    max_batch: int = MAX_BATCH,
) -> list[dict[str, Any]]:
    """Every run of ``runs``, one row each, in their order.

    Args:
        workers: Worker processes (default: every usable core); 1 runs in this process.
        executor: Run the batches on this executor instead (not shut down here).
        progress: ``progress(done, total)`` after each batch, in runs.
        on_rows: ``on_rows(rows)`` with each batch's rows as it finishes (to write them).
        max_batch: Arms per batch at most.
    """
    workers = workers or usable_cores()
    groups = batches(runs, workers, max_batch)
    rows: dict[int, dict[str, Any]] = {}
    done = 0

    def collect(group: Sequence[SweepRun], result: Iterable[dict[str, Any]]) -> None:
        nonlocal done
        result = list(result)
        for run, row in zip(group, result, strict=True):
            rows[run.index] = row
        if on_rows is not None:
            on_rows(result)
        done += len(group)
        if progress is not None:
            progress(done, len(runs))

    if executor is None and workers == 1:
        for group in groups:
            collect(group, run_batch(group))
    else:
        pool = executor if executor is not None else process_pool(workers)
        try:
            futures = {pool.submit(run_batch, group): group for group in groups}
            for future in concurrent.futures.as_completed(futures):
                collect(futures[future], future.result())
        finally:
            if executor is None:
                pool.shutdown(cancel_futures=True)
    return [rows[run.index] for run in runs]


def population_runs(
    base: Session,
    subjects: Sequence,
    seed: int,
    conditions: Sequence[str] | None = None,
    controllers: Sequence[str] | None = None,
    duration_s: float | None = None,
) -> list[SweepRun]:
    """``base`` for every subject × condition × controller.

    Each run keeps ``base``'s protocol, plant and safety options and takes the subject, the
    condition (its defaults, severity 1; ``None``: ``base``'s own condition) and the
    controller (its default gains; ``None``: ``base``'s). Its seed is the subject's
    (:func:`rehab_app.population.subject_seed`): every controller and condition meets the
    same sensor noise and nominal-model errors for the same subject.
    """
    from rehab_app.controllers import default_config
    from rehab_app.human import condition_from_kind
    from rehab_app.population import subject_seed

    condition_list = list(conditions) if conditions else [None]
    controller_list = list(controllers) if controllers else [None]
    runs: list[SweepRun] = []
    for s, subject in enumerate(subjects):
        for kind in condition_list:
            for name in controller_list:
                changes: dict[str, Any] = {"subject": subject, "seed": subject_seed(seed, s)}
                if kind is not None:
                    changes["condition"] = condition_from_kind(kind)
                if name is not None:
                    changes["controller"] = default_config(name)
                if duration_s is not None:
                    changes["duration_s"] = duration_s
                session = base.with_changes(**changes)
                labels = {
                    "run": len(runs), "subject": s, "height_m": subject.height_m,
                    "mass_kg": subject.mass_kg, "sex": subject.sex,
                    "anthropometry": subject.anthropometry,
                    "condition": session.condition.kind, "controller": session.controller.name,
                    "seed": session.seed,
                }
                runs.append(SweepRun.make(len(runs), session, labels))
    return runs
