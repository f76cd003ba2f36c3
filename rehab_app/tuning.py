"""Gains for one patient: a search over a controller's gains on the patient's own model
and condition, with the batched engine.

Every candidate is a complete session (the patient's, with other gains) and runs as an arm
of one batch (:mod:`rehab_app.engine.sweep`), so a search of 64 candidates costs about
as much as a few runs. The score is the steady-state tracking error (the RMS over the
joints of each joint's steady-state RMSE, degrees); a candidate is **feasible** only if
it completed with no fault, stop or warning, its peak torque stays within
:data:`TORQUE_SHARE` of the torque limit, its chattering within :data:`CHATTERING_SHARE`
of the chattering limit, its largest error within :data:`ERROR_SHARE` of the
tracking-error limit; for the AITSMC the sampled loop gain κ stays at most
:data:`SAMPLING_MARGIN_MAX` (10 % below the sampling limit) by the search box itself.

The search (:func:`tune`): the current gains, then scrambled Sobol points over the box
of :data:`SPACES` (log-uniform where a gain spans decades), then a second Sobol batch in
a box a quarter as wide around the best feasible point — quasi-random sampling from SciPy
plus a local refinement. It is chosen over a sequential optimizer because each batch runs
all its candidates in one pass of the batched engine (two passes in all), because it
needs no tuning of its own, and because with a fixed seed it is exactly reproducible.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import pathlib
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from rehab_app.controllers import CONFIGS, SAMPLING_MARGIN_MAX, Dimension
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.metrics import row_ran_as_planned
from rehab_app.protocols import Session

TORQUE_SHARE = 0.8
CHATTERING_SHARE = 0.5
ERROR_SHARE = 0.5
REFINE_SHARE = 0.25
"""Share of the budget spent on the local refinement."""


SPACES: dict[str, tuple[Dimension, ...]] = {
    name: config.tuning for name, config in CONFIGS.items() if config.tuning}
"""The gains searched per controller and their ranges, as each controller declares them
(the paper's own law, ``aitsmc-paper``, is for reproduction and is not tuned)."""


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One evaluated set of gains."""

    index: int
    origin: str  # "current", "sobol" or "refine"
    gains: dict[str, float]
    status: str
    reason: str | None
    score_deg: float  # RMS over the joints of the RMSE the result scores by (inf: none)
    peak_torque_nm: tuple[float, ...]
    chattering_nm: tuple[float, ...]
    max_error_deg: tuple[float, ...]
    problems: tuple[str, ...]  # why it is not feasible (empty: feasible)

    @property
    def feasible(self) -> bool:
        return not self.problems

    def as_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "feasible": self.feasible,
                "score_deg": self.score_deg if math.isfinite(self.score_deg) else None}


@dataclasses.dataclass(frozen=True)
class TuneResult:
    session: Session
    controller: str
    candidates: tuple[Candidate, ...]
    seed: int
    duration_s: float
    metric: str  # "rmse_steady_deg", or "rmse_deg" when the runs end before a cycle

    @property
    def score_label(self) -> str:
        return ("steady-state RMSE" if self.metric == "rmse_steady_deg"
                else "RMSE (the runs end within the first cycle)")

    @property
    def current(self) -> Candidate:
        return self.candidates[0]

    @property
    def best(self) -> Candidate | None:
        feasible = [c for c in self.candidates if c.feasible]
        return min(feasible, key=lambda c: c.score_deg) if feasible else None

    def ranked(self) -> list[Candidate]:
        return sorted(self.candidates, key=lambda c: (not c.feasible, c.score_deg))

    def best_gains(self):
        """The best candidate's complete gains model (the controller's)."""
        best = self.best
        if best is None:
            return None
        return _gains_with(self.session, best.gains)


def space_for(session: Session) -> tuple[Dimension, ...]:
    name = session.controller.name
    if name not in SPACES:
        raise InvalidInputError.single(
            "controller.name", name,
            "a tunable controller: " + ", ".join(SPACES) + " (aitsmc-paper is the paper's "
            "own law and gains, kept for reproduction)")
    return SPACES[name]


def _gains_with(session: Session, values: dict[str, float]):
    data = session.controller.model_dump(mode="json")
    data["gains"] = {**data["gains"], **values}
    return session.with_changes(controller=data).controller.gains


def _current_values(session: Session, space: Sequence[Dimension]) -> dict[str, float]:
    gains = session.controller.gains
    out = {}
    for d in space:
        value = getattr(gains, d.name)
        value = float(np.mean(value)) if isinstance(value, tuple) else float(value)
        out[d.name] = min(max(value, d.low), d.high)
    return out


def _problems(session: Session, row: dict[str, Any]) -> tuple[str, ...]:
    from rehab_app.device import limits_of
    from rehab_app.exoskeleton import DEFAULT_EXOSKELETON
    from rehab_app.safety import required, torque_limits

    limits = limits_of(session)
    torque = torque_limits(limits, np.array([j.effort_limit_nm
                                             for j in DEFAULT_EXOSKELETON.joints]))
    chattering_nm = required(limits.chattering_nm, "chattering_nm")
    error_deg = required(limits.tracking_error_deg, "tracking_error_deg")
    out = []
    if not row_ran_as_planned(row):
        out.append(f"{row['status']}: {row['fault_reason'] or ''}".strip(": "))
        return tuple(out)
    if row["warnings"]:
        out.append(f"{row['warnings']} supervisor warning(s)")
    for j, joint in enumerate(JOINT_NAMES):
        peak = row.get(f"peak_torque_nm_{joint}") or 0.0
        if peak > TORQUE_SHARE * torque[j]:
            out.append(f"{joint} peak torque {peak:.1f} N·m > {TORQUE_SHARE:.0%} of the limit")
        buzz = row.get(f"chattering_rms_nm_{joint}") or 0.0
        if buzz > CHATTERING_SHARE * chattering_nm[j]:
            out.append(f"{joint} chattering {buzz:.2f} N·m > {CHATTERING_SHARE:.0%} of the limit")
        error = row.get(f"max_abs_error_deg_{joint}") or 0.0
        if error > ERROR_SHARE * error_deg:
            out.append(f"{joint} error {error:.1f}° > {ERROR_SHARE:.0%} of the limit")
    return tuple(out)


def _evaluate(session: Session, points: Sequence[tuple[str, dict[str, float]]],
              start: int, metric: str, run: Callable[[list], list[dict[str, Any]]]
              ) -> list[Candidate]:
    """Run the candidates ``points`` (as a sweep, by ``run``) and judge each."""
    from rehab_app.engine.sweep import SweepRun

    runs = [SweepRun.make(k, session.with_changes(controller={
        **session.controller.model_dump(mode="json"),
        "gains": _gains_with(session, values).model_dump(mode="json")}), {})
        for k, (_, values) in enumerate(points)]
    out = []
    for k, ((origin, values), row) in enumerate(zip(points, run(runs), strict=True)):
        rmse = [v for j in JOINT_NAMES if (v := row.get(f"{metric}_{j}")) is not None]
        score = (math.sqrt(sum(v * v for v in rmse) / len(rmse))
                 if len(rmse) == len(JOINT_NAMES) else math.inf)
        out.append(Candidate(
            start + k, origin, dict(values), row["status"], row["fault_reason"], score,
            tuple(row.get(f"peak_torque_nm_{j}") or 0.0 for j in JOINT_NAMES),
            tuple(row.get(f"chattering_rms_nm_{j}") or 0.0 for j in JOINT_NAMES),
            tuple(row.get(f"max_abs_error_deg_{j}") or 0.0 for j in JOINT_NAMES),
            _problems(session, row)))
    return out


@contextlib.contextmanager
def _sweeper(workers: int | None, total: int,
             progress: Callable[[int, int], None] | None) -> Iterator[Callable]:
    """``run(runs) -> rows``: the engine's sweep on one pool of processes kept for every
    call (two per worker batches each, so that progress moves), progress counted over
    all calls."""
    from rehab_app.engine.sweep import process_pool, run_sweep
    from rehab_app.machine import usable_cores

    workers = workers or usable_cores()
    pool = process_pool(workers) if workers > 1 else None
    done = 0

    def run(runs: list) -> list[dict[str, Any]]:
        nonlocal done
        base = done

        def advance(n: int, _total: int) -> None:
            nonlocal done
            done = base + n
            if progress is not None:
                progress(done, total)

        return run_sweep(runs, workers=workers, executor=pool, progress=advance,
                         max_batch=max(1, math.ceil(len(runs) / (2 * workers))))

    try:
        yield run
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)


def tune(
    session: Session,
    budget: int = 64,
    duration_s: float | None = 20.0,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TuneResult:
    """Search the gains of ``session``'s controller for its subject and condition (see the
    module docstring); ``duration_s``: seconds of the protocol per candidate (``None``:
    all of it); ``budget``: candidates in all, the current gains included."""
    from scipy.stats import qmc

    from rehab_app.engine.model import first_cycle_s

    space = space_for(session)
    if not 4 <= budget <= 4096:
        raise InvalidInputError.single("--budget", budget, "4 to 4096 candidates")
    if duration_s is not None:
        session = session.with_changes(duration_s=min(duration_s, session.run_duration_s))
    metric = ("rmse_steady_deg" if session.run_duration_s > first_cycle_s(session) + 1.0
              else "rmse_deg")
    current = _current_values(session, space)
    refine = max(1, round(REFINE_SHARE * budget))
    explore = budget - 1 - refine
    with warnings.catch_warnings():  # any count of points: the budget is the user's
        warnings.simplefilter("ignore", UserWarning)
        units = qmc.Sobol(d=len(space), scramble=True, seed=seed).random(explore)
        local = qmc.Sobol(d=len(space), scramble=True, seed=seed + 1).random(refine)
    points = [("current", current)] + [
        ("sobol", {d.name: d.value(float(u)) for d, u in zip(space, row, strict=True)})
        for row in units]
    with _sweeper(workers, budget, progress) as run:
        candidates = _evaluate(session, points, 0, metric, run)
        feasible = [c for c in candidates if c.feasible]
        centre = min(feasible, key=lambda c: c.score_deg).gains if feasible else current
        refined = []
        for row in local:
            values = {}
            for d, u in zip(space, row, strict=True):
                c = d.unit(centre[d.name])
                lo, hi = max(0.0, c - REFINE_SHARE / 2), min(1.0, c + REFINE_SHARE / 2)
                values[d.name] = d.value(lo + float(u) * (hi - lo))
            refined.append(("refine", values))
        candidates += _evaluate(session, refined, len(candidates), metric, run)
    return TuneResult(session, session.controller.name, tuple(candidates), seed,
                      session.run_duration_s, metric)


# -- what it shows ---------------------------------------------------------------------------


def pareto(candidates: Sequence[Candidate]) -> list[Candidate]:
    """The feasible candidates no other feasible one beats on both the error and the
    peak torque (the largest of the joints'), by increasing peak torque."""
    feasible = sorted((c for c in candidates if c.feasible),
                      key=lambda c: (max(c.peak_torque_nm), c.score_deg))
    front, best = [], math.inf
    for c in feasible:
        if c.score_deg < best:
            front.append(c)
            best = c.score_deg
    return front


def trade_off_figure(result: TuneResult, path: pathlib.Path) -> pathlib.Path:
    """``tune.png``: every candidate's error against its peak torque; infeasible ones
    crossed, the Pareto front drawn, the current and the best gains marked."""
    from rehab_app.bench.common import save_figure

    return save_figure(_trade_off(result), path)


def trade_off_pixels(result: TuneResult):
    """The same plot as an RGB array (for a page)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(_trade_off(result))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _trade_off(result: TuneResult):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.subplots()
    ok = [c for c in result.candidates if c.feasible]
    bad = [c for c in result.candidates if not c.feasible and math.isfinite(c.score_deg)]
    ax.scatter([max(c.peak_torque_nm) for c in ok], [c.score_deg for c in ok], s=18,
               color="#3b7dd8", alpha=0.7, label=f"feasible ({len(ok)})")
    if bad:
        ax.scatter([max(c.peak_torque_nm) for c in bad], [c.score_deg for c in bad], s=24,
                   marker="x", color="#c0392b", label=f"not feasible ({len(bad)} measured)")
    front = pareto(result.candidates)
    if front:
        ax.plot([max(c.peak_torque_nm) for c in front], [c.score_deg for c in front], "-",
                color="#1a1a1a", lw=1.2, label="Pareto front")
    for c, label, marker in ((result.current, "current", "s"), (result.best, "best", "*")):
        if c is not None and math.isfinite(c.score_deg):
            ax.scatter([max(c.peak_torque_nm)], [c.score_deg], s=140, marker=marker,
                       facecolor="none", edgecolor="#1a1a1a", lw=1.5, label=label)
    ax.set_xlabel("peak torque, largest joint (N·m)")
    ax.set_ylabel(f"{result.score_label.split(' (')[0]}, RMS over joints (°)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{result.controller}: {len(result.candidates)} candidates, "
                 f"{result.duration_s:g} s each", fontsize=10)
    return fig


def describe(values: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in values.items())


def table(result: TuneResult, top: int = 10) -> list[list[str]]:
    rows = []
    for c in result.ranked()[:top]:
        rows.append([str(c.index), c.origin, describe(c.gains),
                     f"{c.score_deg:.3g}" if math.isfinite(c.score_deg) else "–",
                     " / ".join(f"{v:.3g}" for v in c.peak_torque_nm),
                     " / ".join(f"{v:.2g}" for v in c.chattering_nm),
                     "yes" if c.feasible else "; ".join(c.problems)])
    return rows


TABLE_HEADER = ("#", "from", "gains", "score °", "peak τ N·m", "chattering N·m", "feasible")
