"""Controller benchmark: every controller × the shipped protocols × a subject population.

Each run (a *cell*) takes the protocol and the plant and safety options of one session
file, and replaces its subject and patient condition with one member of
:func:`rehab_app.population.members`, its controller with that controller's default
configuration (model-based controllers get a nominal model with a 20 % mass error,
whose signs come from the session seed), and its seed with a seed drawn for that
member, so that every controller meets the same patient and the same nominal-model
errors on the same protocol.

A cell is a small picklable :class:`Cell` and :func:`run_cell` is a top-level function,
so the sweep runs on any :class:`concurrent.futures.Executor`: processes by default
(Pinocchio holds the GIL), or a cluster's executor (e.g. Dask's
``Client.get_executor()``) passed to :func:`run_sweep`. Runs write no run folder; the
figures come from :attr:`rehab_app.session.SessionResult.metrics`.

Outputs in ``--out``: ``controllers.md`` (also printed), ``controllers.csv`` (one row per
run), ``controllers.json`` (machine, configuration, summaries and every row) and box
plots ``controllers-tracking.png`` and ``controllers-effort.png``.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import csv
import dataclasses
import io
import json
import multiprocessing
import pathlib
import re
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from rehab_app.bench.common import (
    fmt,
    jsonable,
    machine,
    machine_line,
    markdown_table,
    save_figure,
    usable_cores,
    write_outputs,
)
from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_text
from rehab_app.population import Member, members
from rehab_app.protocols import Session, list_sessions, session_from_data, session_to_json_data

EXIT_OK = 0
EXIT_FAILED = 1


@dataclasses.dataclass(frozen=True)
class Metric:
    """One per-joint metric of ``metrics.json`` and how the benchmark names and shows it."""

    key: str  # in SessionResult.metrics
    base: str  # column name stem
    unit: str  # column name suffix
    label: str
    symbol: str  # unit for people

    def column(self, joint: str) -> str:
        return f"{self.base}_{joint}_{self.unit}"


METRICS: tuple[Metric, ...] = (
    Metric("rmse_deg", "rmse", "deg", "RMSE", "°"),
    Metric("rmse_steady_deg", "rmse_steady", "deg", "steady-state RMSE", "°"),
    Metric("max_abs_error_deg", "max_error", "deg", "max error", "°"),
    Metric("peak_torque_nm", "peak_torque", "nm", "peak torque", "N·m"),
    Metric("rms_torque_nm", "rms_torque", "nm", "RMS torque", "N·m"),
    Metric("chattering_nm_per_s", "chattering", "nm_per_s", "chattering (TV of u)", "N·m/s"),
    Metric("energy_j", "energy", "j", "energy ∫|u·q̇|dt", "J"),
)
METRIC = {m.key: m for m in METRICS}

CSV_COLUMNS: tuple[str, ...] = (
    "controller", "protocol", "subject", "height_m", "mass_kg", "sex", "anthropometry",
    "condition", "seed", "status", "reason", "stopped_at_s", "duration_s",
    "planned_duration_s",
    *(m.column(j) for m in METRICS for j in JOINT_NAMES),
    "wall_time_s", "realtime_factor",
)  # fmt: skip
"""Columns of ``controllers.csv``, one row per run (angles in degrees, torques in N·m)."""

STATUSES = ("completed", "stopped", "fault", "error")
"""Outcomes of a cell; ``error`` is an exception in the engine (a bug), not a fault."""


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of the sweep, self-contained: the session travels as JSON text.

    Attributes:
        controller: Controller name (:data:`rehab_app.controllers.CONTROLLER_NAMES`).
        protocol: Name of the session file the protocol comes from.
        subject: Index of the population member.
        session_json: The complete session to run (``session_to_json_data``, as JSON).
    """

    controller: str
    protocol: str
    subject: int
    session_json: str

    @classmethod
    def make(cls, base: Session, controller: str, member: Member, seed: int,
             duration_s: float | None) -> Cell:
        changes: dict[str, Any] = {
            "controller": default_config(controller),
            "subject": member.subject,
            "condition": member.condition,
            "seed": seed,
        }
        if duration_s is not None:
            changes["duration_s"] = duration_s
        session = base.with_changes(**changes)
        return cls(controller, base.name, member.index,
                   json.dumps(session_to_json_data(session), separators=(",", ":")))

    def session(self) -> Session:
        return session_from_data(json.loads(self.session_json), source=f"cell {self.label()}")

    def label(self) -> str:
        return f"{self.controller} / {self.protocol} / subject {self.subject}"


def subject_seed(seed: int, index: int) -> int:
    """Seed of population member ``index`` (sensor noise, patient, nominal-model errors)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def make_cells(
    sessions: Sequence[Session],
    population: Sequence[Member],
    seed: int,
    duration_s: float | None = None,
    controllers: Sequence[str] = CONTROLLER_NAMES,
) -> list[Cell]:
    """Every controller × session × member, the longest protocols first (better packing)."""
    ordered = sorted(sessions, key=lambda s: -(duration_s or s.run_duration_s))
    return [
        Cell.make(base, name, member, subject_seed(seed, member.index), duration_s)
        for base in ordered
        for member in population
        for name in controllers
    ]


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell headless (no run folder, no samples kept); one flat row of results.

    Keys are :data:`CSV_COLUMNS`. An exception in the engine does not end the sweep: the
    row gets status ``error`` and the exception as its reason.
    """
    from rehab_app.session import SessionRunner

    session = cell.session()
    subject = session.subject
    row: dict[str, Any] = dict.fromkeys(CSV_COLUMNS)
    row.update(
        controller=cell.controller,
        protocol=cell.protocol,
        subject=cell.subject,
        height_m=subject.height_m,
        mass_kg=subject.mass_kg,
        sex=subject.sex,
        anthropometry=subject.anthropometry,
        condition=session.condition.summary(),
        seed=session.seed,
        planned_duration_s=session.run_duration_s,
    )
    t0 = time.perf_counter()
    try:
        result = SessionRunner(session, runs_dir=None, keep_samples=False).run()
    except Exception as exc:  # an engine bug; recorded, and the sweep goes on
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}",
                   wall_time_s=round(time.perf_counter() - t0, 4))
        return row
    m = result.metrics
    row.update(
        status=result.status.value,
        reason=result.reason,
        stopped_at_s=m.get("stopped_at_s"),
        duration_s=m.get("duration_s"),
        wall_time_s=m.get("wall_time_s"),
        realtime_factor=m.get("realtime_factor"),
    )
    for metric in METRICS:
        values = m.get(metric.key) or [None] * len(JOINT_NAMES)
        for joint, value in zip(JOINT_NAMES, values, strict=True):
            row[metric.column(joint)] = value
    return row


def default_executor(workers: int | None = None) -> concurrent.futures.Executor:
    """Processes on every usable core (``spawn``: no fork of a threaded parent)."""
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers or usable_cores(), mp_context=multiprocessing.get_context("spawn")
    )


def run_sweep(
    cells: Sequence[Cell],
    executor: concurrent.futures.Executor | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every cell on ``executor`` (default: :func:`default_executor`), rows in cell order.

    An executor passed in is used as it is and left open for its owner.
    """
    own = executor is None
    pool = default_executor(workers) if own else executor
    assert pool is not None
    rows: list[dict[str, Any]] = []
    try:
        for row in pool.map(run_cell, cells):
            rows.append(row)
            if progress is not None:
                progress(len(rows), len(cells))
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return rows


# -- summaries -------------------------------------------------------------------------------


def fault_kind(reason: str | None) -> str:
    """The kind of a fault reason, without its numbers and details ("tracking error",
    "torque chattering on elbow"…), to count faults by kind."""
    if not reason:
        return "unknown"
    return re.split(r"[\d(:]", reason, maxsplit=1)[0].strip(" ,;") or reason


def _values(rows: Iterable[dict[str, Any]], column: str) -> np.ndarray:
    out = [r[column] for r in rows if r.get(column) is not None]
    return np.asarray(out, dtype=float)


def _median(rows: Sequence[dict[str, Any]], column: str) -> float | None:
    v = _values(rows, column)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def _max(rows: Sequence[dict[str, Any]], column: str) -> float | None:
    v = _values(rows, column)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else None


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts by outcome over all runs; medians (and worst max error) over completed runs."""
    completed = [r for r in rows if r["status"] == "completed"]
    counts = collections.Counter(r["status"] for r in rows)
    kinds = collections.Counter(
        fault_kind(r["reason"]) for r in rows if r["status"] in ("fault", "error")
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


def _pair(summary: dict[str, Any], stat: str, key: str, digits: int = 3) -> str:
    metric = METRIC[key]
    return " / ".join(fmt(summary[f"{stat}_{metric.column(j)}"], digits) for j in JOINT_NAMES)


def _outcomes(s: dict[str, Any]) -> str:
    parts = [f"{s[k]} {k}" for k in ("fault", "stopped", "error") if s[k]]
    return ", ".join(parts) if parts else "–"


SUMMARY_HEADER = (
    "runs", "completed", "not completed", "RMSE °", "steady RMSE °", "max error ° (worst)",
    "peak τ N·m", "RMS τ N·m", "chattering N·m/s", "energy J",
)


def _summary_cells(s: dict[str, Any]) -> list[str]:
    return [
        str(s["runs"]), str(s["completed"]), _outcomes(s),
        _pair(s, "median", "rmse_deg"), _pair(s, "median", "rmse_steady_deg"),
        _pair(s, "max", "max_abs_error_deg"), _pair(s, "median", "peak_torque_nm"),
        _pair(s, "median", "rms_torque_nm"), _pair(s, "median", "chattering_nm_per_s"),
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
        "torque, chattering = total variation of u per second, energy = ∫|u·q̇|dt summed "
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
    failed = [r for r in rows if r["status"] != "completed"]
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
              fmt(r["stopped_at_s"], 4), r["reason"] or ""] for r in shown],
        ))
        if len(failed) > len(shown):
            lines.append(f"\n… and {len(failed) - len(shown)} more (see controllers.csv).")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def csv_text(rows: Sequence[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if r.get(k) is None else r[k]) for k in CSV_COLUMNS})
    return buffer.getvalue()


# -- figures ---------------------------------------------------------------------------------


def _box_axes(ax, rows: Sequence[dict[str, Any]], controllers: Sequence[str], column: str,
              title: str, log: bool) -> None:
    data, labels = [], []
    for name in controllers:
        group = [r for r in rows if r["controller"] == name]
        ok = [r for r in group if r["status"] == "completed"]
        v = _values(ok, column)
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
         ["peak_torque_nm", "rms_torque_nm", "chattering_nm_per_s", "energy_j"], False),
    ]
    for name, keys, log in specs:
        fig = Figure(figsize=(4.2 * len(keys), 7.0), layout="constrained")
        axes = fig.subplots(len(JOINT_NAMES), len(keys), squeeze=False)
        for col, key in enumerate(keys):
            metric = METRIC[key]
            for row, joint in enumerate(JOINT_NAMES):
                _box_axes(axes[row][col], rows, controllers, metric.column(joint),
                          f"{joint}: {metric.label} ({metric.symbol})",
                          log or key == "chattering_nm_per_s")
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


class _Progress:
    """A line on stderr every 10 % of the runs."""

    def __init__(self, stream=sys.stderr) -> None:
        self.stream = stream
        self.t0 = time.perf_counter()
        self.last = -1

    def __call__(self, done: int, total: int) -> None:
        decile = done * 10 // total
        if decile != self.last:
            self.last = decile
            print(f"  {done}/{total} runs ({done / total:.0%}), "
                  f"{time.perf_counter() - self.t0:.0f} s", file=self.stream, flush=True)


def bench_controllers(
    args: argparse.Namespace, executor: concurrent.futures.Executor | None = None
) -> int:
    """``rehab-app bench controllers``: run the sweep, print and write the outputs."""
    sessions, skipped = load_protocol_sessions(args.sessions)
    for line in skipped:
        print(f"warning: skipped invalid session {line}", file=sys.stderr)
    population = members(args.subjects, args.seed)
    cells = make_cells(sessions, population, args.seed, args.duration)
    workers = args.workers or usable_cores()
    print(f"controller benchmark: {len(CONTROLLER_NAMES)} controllers × {len(sessions)} "
          f"protocols × {len(population)} subjects = {len(cells)} runs on "
          f"{workers if executor is None else 'the given'} worker processes", file=sys.stderr)
    t0 = time.perf_counter()
    rows = run_sweep(cells, executor=executor, workers=workers, progress=_Progress())
    wall_s = time.perf_counter() - t0
    simulated_s = float(sum(r["duration_s"] or 0.0 for r in rows))

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summaries(rows)
    figures = [p.name for p in box_plots(rows, out)]
    info = {
        "controllers": len(CONTROLLER_NAMES),
        "protocols": len(sessions),
        "subjects": len(population),
        "seed": args.seed,
        "duration": (f"{args.duration:g} s per run" if args.duration
                     else "each protocol's own length"),
        "workers": workers,
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "throughput": simulated_s / wall_s if wall_s > 0 else 0.0,
        "machine": machine(),
    }
    markdown = markdown_report(rows, summary, info, figures)
    atomic_write_text(out / "controllers.csv", csv_text(rows))
    data = {
        "benchmark": "controllers",
        **{k: v for k, v in info.items() if k != "machine"},
        "machine": info["machine"],
        "controller_names": list(CONTROLLER_NAMES),
        "protocol_names": [s.name for s in sessions],
        "skipped_sessions": skipped,
        "population": [{"subject": m.index, "label": m.label(),
                        "seed": subject_seed(args.seed, m.index)} for m in population],
        "summary": summary,
        "rows": rows,
    }
    paths = write_outputs(out, "controllers", markdown, jsonable(data))
    print(markdown)
    for path in [*paths, out / "controllers.csv", *(out / f for f in figures)]:
        print(f"wrote {path}", file=sys.stderr)
    return EXIT_FAILED if any(r["status"] == "error" for r in rows) else EXIT_OK
