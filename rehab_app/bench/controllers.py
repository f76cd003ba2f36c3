"""Controller benchmark: every controller × the shipped protocols × a subject population.

Each run takes the protocol and the plant and safety options of one session file, and
replaces its subject and patient condition with one member of
:func:`rehab_app.population.members`, its controller with that controller's default
configuration (model-based controllers get a nominal model with a 20 % mass error,
whose signs come from the seed), and its seed with the member's
(:func:`rehab_app.population.subject_seed`), so that every controller meets the same
patient and the same nominal-model errors on the same protocol.

The runs are a sweep (:mod:`rehab_app.engine.sweep`): batches of arms on a pool of
processes, or on any :class:`concurrent.futures.Executor` passed to
:func:`bench_controllers` (e.g. a cluster's). Runs write no run folder; the figures come
from each run's metrics.

Outputs in ``--out``: ``controllers.md`` (also printed), ``controllers.csv`` (one row per
run), ``controllers.json`` (machine, configuration, summaries and every row) and box
plots ``controllers-tracking.png`` and ``controllers-effort.png``. The summaries of the
rows are :mod:`rehab_app.bench.controller_summary`'s.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.bench.common import (
    csv_text,
    fmt,
    jsonable,
    markdown_table,
    save_figure,
    write_outputs,
)
from rehab_app.bench.controller_summary import METRIC, fault_kind, summaries, values
from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.engine.sweep import OUTCOME_COLUMNS, SweepRun, run_sweep
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_text
from rehab_app.machine import machine, machine_line, usable_cores
from rehab_app.metrics import row_ran_as_planned
from rehab_app.population import Member, members, subject_seed
from rehab_app.protocols import Session
from rehab_app.session_files import list_sessions

EXIT_OK = 0
EXIT_FAILED = 1

LABELS: tuple[str, ...] = (
    "controller", "protocol", "subject", "height_m", "mass_kg", "sex", "anthropometry",
    "condition", "seed", "planned_duration_s",
)
CSV_COLUMNS: tuple[str, ...] = (*LABELS, *OUTCOME_COLUMNS)
"""Columns of ``controllers.csv``, one row per run (angles in degrees, torques in N·m)."""


def make_runs(
    sessions: Sequence[Session],
    population: Sequence[Member],
    seed: int,
    duration_s: float | None = None,
    controllers: Sequence[str] = CONTROLLER_NAMES,
) -> list[SweepRun]:
    """Every controller × session × member (see the module docstring)."""
    runs: list[SweepRun] = []
    for base in sessions:
        for member in population:
            for name in controllers:
                changes: dict[str, Any] = {
                    "controller": default_config(name), "subject": member.subject,
                    "condition": member.condition, "seed": subject_seed(seed, member.index),
                }
                if duration_s is not None:
                    changes["duration_s"] = duration_s
                session = base.with_changes(**changes)
                subject = session.subject
                labels = {
                    "controller": name, "protocol": base.name, "subject": member.index,
                    "height_m": subject.height_m, "mass_kg": subject.mass_kg,
                    "sex": subject.sex, "anthropometry": subject.anthropometry,
                    "condition": session.condition.summary(), "seed": session.seed,
                    "planned_duration_s": session.run_duration_s,
                }
                runs.append(SweepRun.make(len(runs), session, labels))
    return runs


# -- Markdown --------------------------------------------------------------------------------


def _pair(summary: dict[str, Any], stat: str, key: str, digits: int = 3) -> str:
    metric = METRIC[key]
    return " / ".join(fmt(summary[f"{stat}_{metric.column(j)}"], digits) for j in JOINT_NAMES)


def _outcomes(s: dict[str, Any]) -> str:
    parts = [f"{s[k]} {k}" for k in ("fault", "stopped", "error") if s[k]]
    return ", ".join(parts) if parts else "–"


SUMMARY_HEADER = (
    "runs", "completed", "not completed", "RMSE °", "steady RMSE °",
    "first-cycle max error °", "max error ° (worst)",
    "peak τ N·m", "RMS τ N·m", "chattering N·m", "energy J",
)


def _summary_cells(s: dict[str, Any]) -> list[str]:
    return [
        str(s["runs"]), str(s["completed"]), _outcomes(s),
        _pair(s, "median", "rmse_deg"), _pair(s, "median", "rmse_steady_deg"),
        _pair(s, "median", "first_cycle_max_error_deg"),
        _pair(s, "max", "max_abs_error_deg"), _pair(s, "median", "peak_torque_nm"),
        _pair(s, "median", "rms_torque_nm"), _pair(s, "median", "chattering_rms_nm"),
        fmt(s["median_energy_total_j"]),
    ]


def markdown_report(
    rows: Sequence[dict[str, Any]], summary: dict[str, Any], info: dict[str, Any],
    figures: Sequence[str], max_fault_lines: int = 40,
) -> str:
    """The benchmark as Markdown: set-up, table per controller and per protocol, faults."""
    joints = " / ".join(JOINT_NAMES)
    lines = [
        "# Controller benchmark",
        "",
        f"{info['controllers']} controllers × {info['protocols']} protocols × "
        f"{info['subjects']} subjects (population seed {info['seed']}) = {len(rows)} runs, "
        f"{info['duration']}; {info['workers']} worker processes, "
        f"{info['wall_s']:.1f} s wall time ({info['simulated_s']:.0f} s simulated, "
        f"{info['throughput']:.1f} simulated s per wall s).",
        "",
        f"Machine: {machine_line(info['machine'])}.",
        "",
        f"Per-joint values are {joints}. Medians over completed runs (RMSE, peak and RMS "
        "torque, chattering = RMS of the alternating part (u_k − 2u_k−1 + u_k−2)/4 of u, "
        "energy = ∫|u·q̇|dt summed "
        "over both joints); max error is the worst over completed runs; "
        "\"not completed\" counts runs that ended in a fault or a stop, and engine errors.",
        "",
        "## By controller",
        "",
        markdown_table(["controller", *SUMMARY_HEADER],
                       [[name, *_summary_cells(s)]
                        for name, s in summary["by_controller"].items()]),
        "",
        "## By controller and protocol",
        "",
        markdown_table(["controller", "protocol", *SUMMARY_HEADER],
                       [[s["controller"], s["protocol"], *_summary_cells(s)]
                        for s in summary["by_controller_and_protocol"]]),
        "",
        "## Runs that did not complete",
        "",
    ]
    failed = [r for r in rows if not row_ran_as_planned(r)]
    if not failed:
        lines.append("None: every run completed.")
    else:
        kinds = markdown_table(
            ["controller", "kinds (count)"],
            [[name, "; ".join(f"{k} ({n})" for k, n in s["fault_kinds"].items()) or "–"]
             for name, s in summary["by_controller"].items() if s["fault_kinds"]],
        )
        lines += [kinds, ""]
        shown = failed[:max_fault_lines]
        lines.append(markdown_table(
            ["controller", "protocol", "subject", "status", "at s", "reason"],
            [[r["controller"], r["protocol"], r["subject"], r["status"],
              fmt(r["stopped_at_s"], 4), r["fault_reason"] or ""] for r in shown],
        ))
        if len(failed) > len(shown):
            lines.append(f"\n… and {len(failed) - len(shown)} more (see controllers.csv).")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


# -- figures ---------------------------------------------------------------------------------


def _box_axes(ax, rows: Sequence[dict[str, Any]], controllers: Sequence[str], column: str,
              title: str, log: bool) -> None:
    data, labels = [], []
    for name in controllers:
        group = [r for r in rows if r["controller"] == name]
        ok = [r for r in group if row_ran_as_planned(r)]
        v = values(ok, column)
        v = v[np.isfinite(v)]
        if log:
            v = v[v > 0]
        data.append(v)
        labels.append(f"{name}\n{len(ok)}/{len(group)}")
    ax.set_title(title, fontsize=9)
    positions = [i + 1 for i, v in enumerate(data) if v.size]
    if positions:
        ax.boxplot([v for v in data if v.size], positions=positions, showfliers=True,
                   widths=0.6)
        if log:
            ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no completed run has this metric", ha="center", va="center",
                transform=ax.transAxes, fontsize=8, color="#5f6368")
    ax.set_xlim(0.5, len(labels) + 0.5)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=30, ha="right")
    ax.grid(True, axis="y", alpha=0.3)


def box_plots(rows: Sequence[dict[str, Any]], out_dir: pathlib.Path) -> list[pathlib.Path]:
    """``controllers-tracking.png`` and ``controllers-effort.png`` (completed runs only; the
    tick labels say how many of each controller's runs completed)."""
    from matplotlib.figure import Figure

    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    paths = []
    specs = [
        ("controllers-tracking.png", ["rmse_deg", "rmse_steady_deg", "max_abs_error_deg"], True),
        ("controllers-effort.png",
         ["peak_torque_nm", "rms_torque_nm", "chattering_rms_nm", "energy_j"], False),
    ]
    for name, keys, log in specs:
        fig = Figure(figsize=(4.2 * len(keys), 7.0), layout="constrained")
        axes = fig.subplots(len(JOINT_NAMES), len(keys), squeeze=False)
        for col, key in enumerate(keys):
            metric = METRIC[key]
            for row, joint in enumerate(JOINT_NAMES):
                _box_axes(axes[row][col], rows, controllers, metric.column(joint),
                          f"{joint}: {metric.label} ({metric.symbol})",
                          log or key == "chattering_rms_nm")
        fig.suptitle("Controllers over protocols × subjects (completed runs; "
                     "label: completed/runs)", fontsize=10)
        paths.append(save_figure(fig, pathlib.Path(out_dir) / name))
    return paths


# -- command ---------------------------------------------------------------------------------


def load_protocol_sessions(folder: pathlib.Path) -> tuple[list[Session], list[str]]:
    """The valid sessions of ``folder`` and one line per invalid file (skipped)."""
    if not pathlib.Path(folder).is_dir():
        raise InvalidInputError.single("--sessions", str(folder),
                                       "must be a folder of session files")
    valid, skipped = [], []
    for entry in list_sessions(folder):
        if entry.session is not None:
            valid.append(entry.session)
        else:
            skipped.append(f"{entry.path}: {entry.error}")
    if not valid:
        raise InvalidInputError.single(
            "--sessions", str(folder), "must contain at least one valid session file (*.json)"
        )
    return valid, skipped


@dataclasses.dataclass(frozen=True)
class ControllersParams:
    """What ``rehab-app bench controllers`` runs.

    Attributes:
        subjects: Members of the generated population.
        seed: Seed of the population (and of each member's run).
        duration_s: Simulated length of every run; ``None``: each protocol's own.
        sessions_dir: Folder of the session files whose protocols are run.
        workers: Worker processes; ``None``: every usable core.
        out: Folder that receives the Markdown, CSV, JSON and figures.
    """

    subjects: int = 20
    seed: int = 0
    duration_s: float | None = None
    sessions_dir: pathlib.Path = pathlib.Path("sessions")
    workers: int | None = None
    out: pathlib.Path = pathlib.Path("bench-out")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ControllersParams:
        """From the options of ``rehab-app bench controllers``."""
        return cls(subjects=args.subjects, seed=args.seed, duration_s=args.duration,
                   sessions_dir=args.sessions, workers=args.workers, out=args.out)


def bench_controllers(
    params: ControllersParams | None = None,
    executor: concurrent.futures.Executor | None = None,
    **fields: Any,
) -> int:
    """``rehab-app bench controllers``: run the sweep, print and write the outputs.

    Args:
        params: What to run; or its fields as keywords (``bench_controllers(subjects=2)``).
        executor: Where the sweep's batches run (default: a pool of ``params.workers``
            processes).
    """
    from rehab_app.progress import progress_bar

    p = params if params is not None else ControllersParams(**fields)
    seed, duration_s = p.seed, p.duration_s
    sessions, skipped = load_protocol_sessions(p.sessions_dir)
    for line in skipped:
        print(f"warning: skipped invalid session {line}", file=sys.stderr)
    population = members(p.subjects, seed)
    runs = make_runs(sessions, population, seed, duration_s)
    workers = p.workers or usable_cores()
    print(f"controller benchmark: {len(CONTROLLER_NAMES)} controllers × {len(sessions)} "
          f"protocols × {len(population)} subjects = {len(runs)} runs on "
          f"{workers if executor is None else 'the given'} worker processes", file=sys.stderr)
    t0 = time.perf_counter()
    with progress_bar(len(runs), "runs") as update:
        rows = run_sweep(runs, workers=workers, executor=executor, progress=update)
    wall_s = time.perf_counter() - t0
    simulated_s = float(sum(r["duration_s"] or 0.0 for r in rows))

    out = pathlib.Path(p.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summaries(rows)
    figures = [p.name for p in box_plots(rows, out)]
    info = {
        "controllers": len(CONTROLLER_NAMES),
        "protocols": len(sessions),
        "subjects": len(population),
        "seed": seed,
        "duration": (f"{duration_s:g} s per run" if duration_s else "each protocol's own length"),
        "workers": workers,
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "throughput": simulated_s / wall_s if wall_s > 0 else 0.0,
        "machine": machine(),
    }
    markdown = markdown_report(rows, summary, info, figures)
    atomic_write_text(out / "controllers.csv", csv_text(rows, CSV_COLUMNS))
    data = {
        "benchmark": "controllers",
        **{k: v for k, v in info.items() if k != "machine"},
        "machine": info["machine"],
        "controller_names": list(CONTROLLER_NAMES),
        "protocol_names": [s.name for s in sessions],
        "skipped_sessions": skipped,
        "population": [{"subject": m.index, "label": m.label(),
                        "seed": subject_seed(seed, m.index)} for m in population],
        "summary": summary,
        "rows": rows,
    }
    paths = write_outputs(out, "controllers", markdown, jsonable(data))
    print(markdown)
    for path in [*paths, out / "controllers.csv", *(out / f for f in figures)]:
        print(f"wrote {path}", file=sys.stderr)
    return EXIT_FAILED if any(r["status"] == "error" for r in rows) else EXIT_OK


__all__ = [
    "CSV_COLUMNS",
    "ControllersParams",
    "bench_controllers",
    "box_plots",
    "fault_kind",  # the summaries' (rehab_app.bench.controller_summary), for the fault counts
    "load_protocol_sessions",
    "make_runs",
    "markdown_report",
]
