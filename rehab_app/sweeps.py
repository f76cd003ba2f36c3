"""Sweeps as a researcher runs them: every combination of the swept dimensions, on this
machine's cores or on a Dask cluster, written row by row so that nothing is lost.

Dimensions (each run is one combination, in this order): protocols (one session file
each), subjects (a generated population, or patients of the clinic), patient conditions,
controllers, and grids of controller gains (``alpha=1:5:5``: five values from 1 to 5;
``gamma_theta=1,10,100``: these three). Each run's row holds every swept value as a
column, then its outcome and metrics (:data:`rehab_app.engine.sweep.OUTCOME_COLUMNS`).

Where the runs go: :func:`rehab_app.executors.executor` (local processes or Dask).

The output folder: :class:`rehab_app.sweep_folder.SweepFolder`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pathlib
import re
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from rehab_app.errors import InvalidInputError
from rehab_app.metrics import row_ran_as_planned
from rehab_app.number_text import read_integer, read_number
from rehab_app.protocols import Session
from rehab_app.sweep_folder import SweepFolder

if TYPE_CHECKING:
    from rehab_app.engine.sweep import SweepRun

GRID_RANGE = re.compile(r"^\s*([^:,]+):([^:,]+):(\d+)\s*$")
MAX_GRID_VALUES = 1000
MAX_RUNS = 1_000_000


@dataclasses.dataclass(frozen=True)
class GridAxis:
    """One swept gain: its name in the controller's gains and its values."""

    name: str
    values: tuple[float, ...]


def parse_grid(text: str) -> GridAxis:
    """``NAME=FROM:TO:COUNT`` (evenly spaced, both ends included) or ``NAME=V1,V2,…``."""
    field = "--grid"
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not re.fullmatch(r"[a-z_][a-z0-9_]*", name):
        raise InvalidInputError.single(field, text, "NAME=FROM:TO:COUNT or NAME=V1,V2,… "
                                       "with NAME a gain (alpha, beta, gamma_theta…)")
    try:
        if match := GRID_RANGE.match(spec):
            low, high, count = read_number(match[1]), read_number(match[2]), \
                read_integer(match[3])
            if not 1 <= count <= MAX_GRID_VALUES:
                raise InvalidInputError.single(f"{field} {name}", count,
                                               f"a count from 1 to {MAX_GRID_VALUES}")
            values = tuple(float(v) for v in np.linspace(low, high, count))
        else:
            values = tuple(read_number(v) for v in spec.split(","))
    except ValueError:
        raise InvalidInputError.single(f"{field} {name}", spec,
                                       "numbers: FROM:TO:COUNT or V1,V2,…") from None
    if not values or len(values) > MAX_GRID_VALUES or not all(map(math.isfinite, values)):
        raise InvalidInputError.single(f"{field} {name}", spec,
                                       f"1 to {MAX_GRID_VALUES} finite numbers")
    return GridAxis(name, tuple(round(v, 12) for v in values))


@dataclasses.dataclass(frozen=True)
class SweepSubject:
    """A subject of the sweep: a generated person or a patient of the clinic."""

    label: str
    session_changes: Callable[[Session], Session]
    columns: dict[str, Any]


def generated_subjects(n: int, seed: int) -> list[SweepSubject]:
    from rehab_app.population import subject_seed, subjects

    out = []
    for i, subject in enumerate(subjects(n, seed)):
        def change(base: Session, subject=subject, i=i) -> Session:
            return base.with_changes(subject=subject, seed=subject_seed(seed, i))

        out.append(SweepSubject(str(i), change, {
            "subject": i, "height_m": subject.height_m, "mass_kg": subject.mass_kg,
            "sex": subject.sex, "anthropometry": subject.anthropometry}))
    return out


def clinic_subjects(data_dir: pathlib.Path, codes: Sequence[str] | None) -> list[SweepSubject]:
    """Patients of the clinic at ``data_dir`` (``codes``; ``None``: every patient): each
    run gets the patient's body and start posture and is refused beyond their measured
    range of motion (:func:`rehab_app.patients.prepare`)."""
    from rehab_app.clinic import Clinic
    from rehab_app.patients import prepare

    clinic = Clinic(data_dir)
    patients = [clinic.patient(code) for code in codes] if codes else clinic.patients()
    if not patients:
        raise InvalidInputError.single("--patients", "all", f"patients in {data_dir}: none")
    out = []
    for patient in patients:
        def change(base: Session, patient=patient) -> Session:
            return prepare(base, patient)

        subject = patient.subject()
        out.append(SweepSubject(patient.code, change, {
            "subject": patient.code, "height_m": subject.height_m,
            "mass_kg": subject.mass_kg, "sex": subject.sex,
            "anthropometry": subject.anthropometry}))
    return out


def _with_gains(session: Session, controller: str | None, grid: dict[str, float],
                where: str) -> Session:
    from rehab_app.controllers import default_config

    config = default_config(controller) if controller else session.controller
    if not grid:
        return session.with_changes(controller=config)
    data = config.model_dump(mode="json")
    data["gains"] = {**data["gains"], **grid}
    try:
        return session.with_changes(controller=data)
    except InvalidInputError as exc:
        raise InvalidInputError([p.at(f"--grid ({where})")
                                 for p in exc.problems]) from None


def plan(
    bases: Sequence[Session],
    subjects: Sequence[SweepSubject] | None,
    conditions: Sequence[str] | None = None,
    controllers: Sequence[str] | None = None,
    grids: Sequence[GridAxis] = (),
    duration_s: float | None = None,
) -> list[SweepRun]:
    """Every protocol × subject × condition × controller × grid point, as
    :class:`rehab_app.engine.sweep.SweepRun` (labels: every swept value)."""
    from rehab_app.controllers import gains_type
    from rehab_app.engine.sweep import SweepRun
    from rehab_app.human import condition_from_kind

    names = [g.name for g in grids]
    if len(set(names)) != len(names):
        raise InvalidInputError.single("--grid", ", ".join(names), "each gain once")
    subject_list: list[SweepSubject | None] = list(subjects) if subjects else [None]
    condition_list: list[str | None] = list(conditions) if conditions else [None]
    controller_list: list[str | None] = list(controllers) if controllers else [None]
    for name in names:
        owners = [c or bases[0].controller.name for c in controller_list]
        if not any(name in gains_type(c).model_fields for c in owners):
            allowed = sorted(set().union(*(gains_type(c).model_fields for c in owners)))
            raise InvalidInputError.single("--grid", name,
                                           "a gain of the swept controllers: " + ", ".join(allowed))
    points = [dict(zip(names, values, strict=True))
              for values in (np.array(np.meshgrid(*[g.values for g in grids], indexing="ij"))
                             .reshape(len(grids), -1).T.tolist() if grids else [[]])]
    total = (len(bases) * len(subject_list) * len(condition_list) * len(controller_list)
             * len(points))
    if total > MAX_RUNS:
        raise InvalidInputError.single("sweep", total, f"at most {MAX_RUNS} runs")
    runs: list[SweepRun] = []
    for base in bases:
        for subject in subject_list:
            with_subject = subject.session_changes(base) if subject else base
            for kind in condition_list:
                with_condition = (with_subject.with_changes(condition=condition_from_kind(kind))
                                  if kind else with_subject)
                for controller in controller_list:
                    name = controller or with_condition.controller.name
                    for point in points:
                        grid = {k: v for k, v in point.items()
                                if k in gains_type(name).model_fields}
                        session = _with_gains(with_condition, controller, grid,
                                              f"{name}, {point}")
                        if duration_s is not None:
                            session = session.with_changes(duration_s=duration_s)
                        labels = {"run": len(runs), "protocol": base.name,
                                  **(subject.columns if subject else {}),
                                  "condition": session.condition.kind,
                                  "controller": name, "seed": session.seed,
                                  **{n: point[n] if n in grid else None for n in names}}
                        runs.append(SweepRun.make(len(runs), session, labels))
    return runs


def plan_digest(runs: Sequence) -> str:
    """A digest of every run's labels and complete session: the same plan, the same
    digest (``resume`` refuses another plan's folder)."""
    h = hashlib.sha256()
    for run in runs:
        h.update(json.dumps([run.labels, run.session_json], default=str).encode())
    return h.hexdigest()[:32]


# -- the summary figure ----------------------------------------------------------------------


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def summary_figure(rows: Sequence[dict[str, Any]], grids: Sequence[GridAxis],
                   path: pathlib.Path) -> pathlib.Path:
    """``sweep.png``: the steady-state RMSE per joint of every run against the first
    swept gain (or by controller × condition without a grid), faults marked."""
    from matplotlib.figure import Figure

    from rehab_app.bench.common import save_figure
    from rehab_app.exoskeleton import JOINT_NAMES

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axes = fig.subplots(1, len(JOINT_NAMES), squeeze=False)[0]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(f"{r['controller']} · {r['condition']}", []).append(r)
    for ax, joint in zip(axes, JOINT_NAMES, strict=True):
        key = f"rmse_steady_deg_{joint}"
        if grids:
            gain = grids[0].name
            for label, group in groups.items():
                x = np.array([_number(r.get(gain)) for r in group])
                y = np.array([_number(r.get(key)) for r in group])
                ok = np.array([row_ran_as_planned(r) for r in group])
                line = ax.plot(x[ok], y[ok], "o", ms=4, alpha=0.7, label=label)[0]
                ax.plot(x[~ok], np.full((~ok).sum(), np.nanmax(y) if np.isfinite(y).any()
                                        else 1.0), "x", color=line.get_color(), ms=6)
            ax.set_xlabel(gain)
            if len(set(grids[0].values)) > 2 and min(grids[0].values) > 0 and (
                    max(grids[0].values) / min(grids[0].values) > 50):
                ax.set_xscale("log")
        else:
            labels = list(groups)
            data = [[v for v in (_number(r.get(key)) for r in groups[lab]
                                 if row_ran_as_planned(r)) if math.isfinite(v)]
                    for lab in labels]
            ax.boxplot([d or [math.nan] for d in data], tick_labels=[
                f"{lab}\n{sum(row_ran_as_planned(r) for r in groups[lab])}"
                f"/{len(groups[lab])}" for lab in labels])
            ax.tick_params(axis="x", labelrotation=30, labelsize=7)
        ax.set_yscale("log")
        ax.set_ylabel(f"{joint} steady-state RMSE (°)")
        ax.grid(True, alpha=0.3)
    if grids:
        axes[0].legend(fontsize=7)
    done = sum(row_ran_as_planned(r) for r in rows)
    fig.suptitle(f"Sweep: {len(rows)} runs, {done} completed (× a run that did not)",
                 fontsize=10)
    return save_figure(fig, path)


__all__ = ["GridAxis", "SweepFolder", "SweepSubject", "clinic_subjects", "generated_subjects",
           "parse_grid", "plan", "plan_digest", "summary_figure"]
