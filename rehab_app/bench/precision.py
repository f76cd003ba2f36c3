"""Precision benchmark: how closely each controller tracks, with which sensors, on whom.

Two parts, both on the paper's protocol (``paper-reproduction``: shoulder 0–60°, elbow
5–85°, 10 s cycles) with each controller's default gains:

1. **Table**: every controller × three sensors (ideal; the realistic encoder, 0.001°
   steps and 0.0005° noise; a coarse 0.01° encoder) × three subjects (1.50 m / 45 kg,
   1.69 m / 73 kg, 1.95 m / 110 kg), relaxed. Per run: steady-state RMSE per joint
   (from the second cycle on), peak torque, chattering (RMS of the torque's alternating
   part, :func:`rehab_app.engine.kernels.safety.alternating`) and the outcome.
   Then the velocity estimators compared: the default controller on the paper's subject
   with each estimator (:data:`ESTIMATORS`) and each real sensor.
2. **Population**: the default controller (``aitsmc``) with the realistic encoder on
   ``population`` generated subjects × the four patient conditions, the protocol
   repeated for ``population_duration_s``. Per run: the outcome, steady-state RMSE,
   chattering, and the growth of the adaptive gains ``Σθ̂`` over the second half of
   the cycles (half time to the final slow-down; a law that creeps shows a steady positive
   rate).

Targets: the default controller on the paper's subject within
0.05° / 0.02° with the realistic encoder and 0.03° / 0.01° with ideal sensors, no
fault with the coarse encoder; on the population 0 faults and every steady-state RMSE
within 0.1°.

Outputs in ``--out``: ``precision.md`` (also printed), ``precision.json`` (machine,
targets, every row) and ``precision.csv``. The runs themselves are made in
:mod:`rehab_app.bench.precision_runs`; this module reads them against the targets.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.bench.common import (
    Target,
    csv_text,
    fmt,
    jsonable,
    markdown_table,
    targets_table,
    write_outputs,
)
from rehab_app.bench.precision_runs import (
    PAPER_SUBJECT,
    REALISTIC,
    SENSORS,
    SUBJECTS,
    estimator_runs,
    population_runs,
    run_population,
    table_runs,
)
from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.engine.sweep import run_sweep
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_text
from rehab_app.human import CONDITION_KINDS
from rehab_app.machine import machine, machine_line, usable_cores
from rehab_app.metrics import row_ran_as_planned


@dataclasses.dataclass(frozen=True)
class Goal:
    """A bound on the default controller's steady-state RMSE (degrees, per joint)."""

    sensor: str
    rmse_deg: tuple[float, float]


GOALS = (Goal(REALISTIC, (0.05, 0.02)), Goal("ideal", (0.03, 0.01)))
POPULATION_RMSE_DEG = 0.1


# -- summaries -------------------------------------------------------------------------------


def _pair(row: dict[str, Any], key: str, digits: int = 3) -> str:
    return " / ".join(fmt(row.get(f"{key}_{j}"), digits) for j in JOINT_NAMES)


def _outcome(row: dict[str, Any]) -> str:
    if row_ran_as_planned(row):
        return "completed"
    return f"{row['status']}: {row['fault_reason']}"


def estimator_markdown(rows: Sequence[dict[str, Any]]) -> str:
    return markdown_table(
        ("sensor", "velocity estimator", "steady RMSE °", "peak τ N·m", "chattering N·m",
         "outcome"),
        [[r["sensor"], r["estimator"], _pair(r, "rmse_steady_deg", 2),
          _pair(r, "peak_torque_nm"), _pair(r, "chattering_rms_nm", 2), _outcome(r)]
         for r in rows])


TABLE_HEADER = ("controller", "sensor", "subject", "steady RMSE °", "peak τ N·m",
                "chattering N·m", "outcome")


def table_markdown(rows: Sequence[dict[str, Any]], controllers: Sequence[str]) -> str:
    return markdown_table(TABLE_HEADER, [
        [r["controller"], r["sensor"], r["subject"], _pair(r, "rmse_steady_deg", 2),
         _pair(r, "peak_torque_nm"), _pair(r, "chattering_rms_nm", 2), _outcome(r)]
        for r in rows if r["controller"] in controllers])


def _row(rows: Sequence[dict[str, Any]], sensor: str) -> dict[str, Any] | None:
    for r in rows:
        if (r["controller"] == "aitsmc" and r["sensor"] == sensor
                and r["subject"] == PAPER_SUBJECT):
            return r
    return None


def table_targets(rows: Sequence[dict[str, Any]]) -> list[Target]:
    targets = []
    for goal in GOALS:
        r = _row(rows, goal.sensor)
        if r is None:
            continue
        values = [r.get(f"rmse_steady_deg_{j}") for j in JOINT_NAMES]
        ok = row_ran_as_planned(r) and all(
            v is not None and v <= g for v, g in zip(values, goal.rmse_deg, strict=True))
        targets.append(Target(
            f"aitsmc, {PAPER_SUBJECT}, {goal.sensor}: steady-state RMSE",
            f"{_pair(r, 'rmse_steady_deg', 3)}° ({r['status']})",
            "≤ " + " / ".join(f"{g:g}" for g in goal.rmse_deg) + "°", ok))
    coarse = _row(rows, "0.01°")
    if coarse is not None:
        targets.append(Target(f"aitsmc, {PAPER_SUBJECT}, 0.01° encoder: no fault",
                              f"{coarse['status']}, {_pair(coarse, 'rmse_steady_deg', 3)}°",
                              "completed", row_ran_as_planned(coarse)))
    return targets


def population_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    def worst(key: str) -> float | None:
        v = [x for r in rows if (x := r.get(key)) is not None]
        return max(v) if v else None

    faults = [r for r in rows if not row_ran_as_planned(r)]
    growth = [r["theta_growth_per_s"] for r in rows if r.get("theta_growth_per_s") is not None]
    return {
        "runs": len(rows),
        "not_completed": len(faults),
        "reasons": sorted({_outcome(r) for r in faults}),
        **{f"worst_rmse_steady_deg_{j}": worst(f"rmse_steady_deg_{j}") for j in JOINT_NAMES},
        **{f"worst_chattering_rms_nm_{j}": worst(f"chattering_rms_nm_{j}") for j in JOINT_NAMES},
        **{f"worst_peak_torque_nm_{j}": worst(f"peak_torque_nm_{j}") for j in JOINT_NAMES},
        "max_theta_growth_per_s": max(growth) if growth else None,
        "median_theta_growth_per_s": float(np.median(growth)) if growth else None,
        "runs_without_theta_growth": sum(1 for g in growth if g == 0.0),
        "max_theta_sum_end": worst("theta_sum_end"),
        "max_estimate_growth_per_s": worst("estimate_growth_per_s"),
        "max_estimate_norm_end": worst("estimate_norm_end"),
    }


def population_targets(summary: dict[str, Any]) -> list[Target]:
    worst = [summary[f"worst_rmse_steady_deg_{j}"] for j in JOINT_NAMES]
    return [
        Target("population: runs not completed", str(summary["not_completed"]), "0",
               summary["not_completed"] == 0),
        Target("population: worst steady-state RMSE",
               " / ".join(fmt(v) for v in worst) + "°", f"≤ {POPULATION_RMSE_DEG:g}°",
               all(v is not None and v <= POPULATION_RMSE_DEG for v in worst)),
        Target("population: growth of Σθ̂ over the second half of the cycles (largest)",
               f"{fmt(summary['max_theta_growth_per_s'])} /s", "no steady growth", None,
               "reported: θ̂ changes only while ‖s‖ is outside the layer"),
    ]


@dataclasses.dataclass(frozen=True)
class PrecisionParams:
    """What ``rehab-app bench precision`` runs.

    Attributes:
        population: Generated subjects of the population part (× the four conditions);
            0 skips it.
        population_duration_s: Simulated length of each population run.
        seed: Seed of the population.
        workers: Worker processes; ``None``: every usable core.
        out: Folder that receives ``precision.md``, ``.json`` and ``.csv``.
        controllers: The controllers of the table.
    """

    population: int = 50
    population_duration_s: float = 600.0
    seed: int = 0
    workers: int | None = None
    out: pathlib.Path = pathlib.Path("bench-out")
    controllers: tuple[str, ...] = CONTROLLER_NAMES

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> PrecisionParams:
        """From the options of ``rehab-app bench precision``."""
        return cls(population=args.population, population_duration_s=args.population_duration,
                   seed=args.seed, workers=args.workers, out=args.out)


def bench_precision(params: PrecisionParams | None = None, **fields: Any) -> int:
    """``rehab-app bench precision``: run both parts, print and write the outputs.

    Args:
        params: What to run; or its fields as keywords (``bench_precision(population=0)``).
    """
    from rehab_app.progress import progress_bar

    p = params if params is not None else PrecisionParams(**fields)
    population, controllers = p.population, p.controllers
    workers = p.workers or usable_cores()
    runs = table_runs(controllers)
    print(f"precision table: {len(controllers)} controllers × {len(SENSORS)} sensors × "
          f"{len(SUBJECTS)} subjects = {len(runs)} runs", file=sys.stderr)
    t0 = time.perf_counter()
    with progress_bar(len(runs), "runs") as update:
        rows = run_sweep(runs, workers=workers, progress=update)
    estimator_rows = run_sweep(estimator_runs(), workers=workers)
    table_s = time.perf_counter() - t0
    targets = table_targets(rows)

    population_rows: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}
    population_s = 0.0
    if population:
        pruns = population_runs(population, p.seed, p.population_duration_s)
        print(f"population: {population} subjects × {len(CONDITION_KINDS)} conditions × "
              f"{pruns[0].duration_s:g} s = {len(pruns)} runs", file=sys.stderr)
        t0 = time.perf_counter()
        with progress_bar(len(pruns), "runs") as update:
            population_rows = run_population(pruns, workers, update)
        population_s = time.perf_counter() - t0
        summary = population_summary(population_rows)
        targets += population_targets(summary)

    info = machine()
    lines = [
        "# Precision benchmark", "",
        f"Machine: {machine_line(info)}. Table {table_s:.1f} s"
        + (f", population {population_s:.1f} s" if population else "") + ".", "",
        targets_table(targets), "",
        "Steady-state RMSE from the second cycle on; chattering = RMS of the torque's "
        "alternating part (u_k − 2u_k−1 + u_k−2)/4; shoulder / elbow.", "",
        table_markdown(rows, controllers), "",
        f"Velocity estimators: aitsmc, {PAPER_SUBJECT}.", "",
        estimator_markdown(estimator_rows), "",
    ]
    if population:
        lines += [
            f"Population: {population} subjects × {len(CONDITION_KINDS)} conditions, "
            f"{population_rows[0]['duration_s']:g} s each, aitsmc, realistic encoder: "
            f"{summary['not_completed']} not completed; worst steady-state RMSE "
            + " / ".join(fmt(summary[f"worst_rmse_steady_deg_{j}"]) for j in JOINT_NAMES)
            + "°; worst chattering "
            + " / ".join(fmt(summary[f"worst_chattering_rms_nm_{j}"]) for j in JOINT_NAMES)
            + " N·m; Σθ̂ growth over the second half of the cycles: median "
            f"{fmt(summary['median_theta_growth_per_s'])} /s, largest "
            f"{fmt(summary['max_theta_growth_per_s'])} /s, none in "
            f"{summary['runs_without_theta_growth']} of {summary['runs']} runs (largest Σθ̂ "
            "at the end "
            f"{fmt(summary['max_theta_sum_end'])}); largest norm of M̂, Ĉ, Ĥ at the end "
            f"{fmt(summary['max_estimate_norm_end'])}, growing at most "
            f"{fmt(summary['max_estimate_growth_per_s'])} /s.", ""]
    markdown = "\n".join(lines)
    out = pathlib.Path(p.out)
    out.mkdir(parents=True, exist_ok=True)
    data = {"benchmark": "precision", "machine": info, "table_s": table_s,
            "population_s": population_s, "targets": [t.as_json() for t in targets],
            "rows": rows, "estimators": estimator_rows,
            "population": {"summary": summary, "rows": population_rows}}
    paths = write_outputs(out, "precision", markdown, jsonable(data))
    atomic_write_text(out / "precision.csv",
                      csv_text(rows + estimator_rows + population_rows))
    print(markdown)
    for path in [*paths, out / "precision.csv"]:
        print(f"wrote {path}", file=sys.stderr)
    return 0 if all(t.passed is not False for t in targets) else 1
