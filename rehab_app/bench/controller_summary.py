"""What the controller benchmark (:mod:`rehab_app.bench.controllers`) reads from its
rows: the per-joint metrics it shows, the kinds of fault, and summaries per controller and
per controller × protocol (counts by outcome; medians and worst values over completed
runs).
"""

from __future__ import annotations

import collections
import dataclasses
import re
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import row_ran_as_planned


@dataclasses.dataclass(frozen=True)
class Metric:
    """One per-joint metric of ``metrics.json`` and how the benchmark shows it."""

    key: str  # in the run's metrics; the row column is <key>_<joint>
    label: str
    symbol: str  # unit for people

    def column(self, joint: str) -> str:
        return f"{self.key}_{joint}"


METRICS: tuple[Metric, ...] = (
    Metric("rmse_deg", "RMSE", "°"),
    Metric("rmse_steady_deg", "steady-state RMSE", "°"),
    Metric("max_abs_error_deg", "max error", "°"),
    Metric("first_cycle_max_error_deg", "first cycle's max error", "°"),
    Metric("peak_torque_nm", "peak torque", "N·m"),
    Metric("rms_torque_nm", "RMS torque", "N·m"),
    Metric("chattering_rms_nm", "chattering (RMS of u's alternating part)", "N·m"),
    Metric("chattering_nm_per_s", "total variation of u", "N·m/s"),
    Metric("energy_j", "energy ∫|u·q̇|dt", "J"),
)
METRIC = {m.key: m for m in METRICS}

STATUSES = ("completed", "stopped", "fault", "error")
"""Outcomes of a run; ``error`` is an exception in the engine (a bug), not a fault."""


def fault_kind(reason: str | None) -> str:
    """The kind of a fault reason, without its numbers and details ("tracking error",
    "torque chattering on elbow"…), to count faults by kind."""
    if not reason:
        return "unknown"
    return re.split(r"[\d(:]", reason, maxsplit=1)[0].strip(" ,;") or reason


def values(rows: Iterable[dict[str, Any]], column: str) -> np.ndarray:
    """The values of ``column`` in ``rows`` that are there (not ``None``)."""
    out = [r[column] for r in rows if r.get(column) is not None]
    return np.asarray(out, dtype=float)


def _median(rows: Sequence[dict[str, Any]], column: str) -> float | None:
    v = values(rows, column)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def _max(rows: Sequence[dict[str, Any]], column: str) -> float | None:
    v = values(rows, column)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else None


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts by outcome over all runs; medians (and worst max error) over completed runs."""
    completed = [r for r in rows if row_ran_as_planned(r)]
    counts = collections.Counter("completed" if row_ran_as_planned(r) else r["status"]
                                 for r in rows)
    kinds = collections.Counter(
        fault_kind(r["fault_reason"]) for r in rows if r["status"] in ("fault", "error")
    )
    summary: dict[str, Any] = {
        "runs": len(rows),
        **{status: counts.get(status, 0) for status in STATUSES},
        "fault_kinds": dict(kinds.most_common()),
    }
    for metric in METRICS:
        for joint in JOINT_NAMES:
            col = metric.column(joint)
            summary[f"median_{col}"] = _median(completed, col)
            summary[f"max_{col}"] = _max(completed, col)
    energy = [sum(r[METRIC["energy_j"].column(j)] or 0.0 for j in JOINT_NAMES) for r in completed]
    summary["median_energy_total_j"] = float(np.median(energy)) if energy else None
    return summary


def summaries(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Summaries per controller and per controller × protocol (names in first-seen order)."""
    by_controller: dict[str, list] = collections.defaultdict(list)
    by_pair: dict[tuple[str, str], list] = collections.defaultdict(list)
    for r in rows:
        by_controller[r["controller"]].append(r)
        by_pair[(r["controller"], r["protocol"])].append(r)
    return {
        "by_controller": {name: summarise(group) for name, group in by_controller.items()},
        "by_controller_and_protocol": [
            {"controller": c, "protocol": p, **summarise(group)}
            for (c, p), group in sorted(
                by_pair.items(), key=lambda item: (list(by_controller).index(item[0][0]),
                                                   item[0][1]))
        ],
    }


__all__ = ["METRIC", "METRICS", "STATUSES", "Metric", "fault_kind", "summaries", "summarise",
           "values"]
