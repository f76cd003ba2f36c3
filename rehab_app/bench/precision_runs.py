"""What the precision benchmark (:mod:`rehab_app.bench.precision`) runs: the table's
controllers × sensors × subjects, the velocity estimators, and the population with the
adaptive estimates read at half time and before the final slow-down.
"""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.engine.sweep import SweepRun, batches, process_pool, result_row
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import CONDITION_KINDS, condition_from_kind
from rehab_app.plant import Encoder
from rehab_app.population import subject_seed, subjects
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.subject import Subject

SENSORS: dict[str, Encoder] = {
    "ideal": Encoder(),
    "0.001° + 0.0005° noise": Encoder(resolution_deg=0.001, noise_std_deg=0.0005),
    "0.01°": Encoder(resolution_deg=0.01),
}
"""The sensors of the table: ideal, the realistic encoder, a coarse one (each with the
default velocity estimator)."""
REALISTIC = "0.001° + 0.0005° noise"

SUBJECTS: dict[str, Subject] = {
    "1.50 m / 45 kg": Subject(height_m=1.50, mass_kg=45.0, sex="female"),
    "1.69 m / 73 kg": Subject(height_m=1.69, mass_kg=73.0, sex="male"),
    "1.95 m / 110 kg": Subject(height_m=1.95, mass_kg=110.0, sex="male"),
}
PAPER_SUBJECT = "1.69 m / 73 kg"

PERIOD_S = 10.0
"""Cycle of the paper's protocol (both joints)."""




def _base(encoder: Encoder) -> Session:
    base = paper_reproduction()
    return base.with_changes(plant=base.plant.model_copy(update={"encoder": encoder}))


def table_runs(controllers: Sequence[str] = CONTROLLER_NAMES) -> list[SweepRun]:
    """Every controller × sensor × subject of the table (see the module docstring)."""
    runs: list[SweepRun] = []
    for name in controllers:
        for sensor, encoder in SENSORS.items():
            base = _base(encoder)
            for label, subject in SUBJECTS.items():
                session = base.with_changes(controller=default_config(name), subject=subject)
                runs.append(SweepRun.make(len(runs), session, {
                    "controller": name, "sensor": sensor, "subject": label}))
    return runs


ESTIMATORS: dict[str, dict[str, Any]] = {
    "Kalman (default)": {"velocity_estimator": "kalman"},
    "Kalman without the torque input": {"velocity_estimator": "kalman", "model_input": False},
    "drive low-pass 50 Hz": {"velocity_estimator": "low-pass"},
    "Levant, L = 1000 rad/s³ (default)": {"velocity_estimator": "levant"},
    "Levant, L = 100 rad/s³": {"velocity_estimator": "levant", "levant_lipschitz_rad_s3": 100.0},
}
"""The velocity estimators compared (the default controller, the paper's subject)."""


def estimator_runs() -> list[SweepRun]:
    """The default controller on the paper's subject with each estimator × the two real
    sensors of the table."""
    runs: list[SweepRun] = []
    for sensor in (REALISTIC, "0.01°"):
        for label, options in ESTIMATORS.items():
            session = _base(SENSORS[sensor].model_copy(update=options))
            runs.append(SweepRun.make(len(runs), session, {
                "controller": "aitsmc", "sensor": sensor, "subject": PAPER_SUBJECT,
                "estimator": label}))
    return runs


def repeated_protocol(duration_s: float) -> Session:
    """The paper's protocol with as many cycles as fill ``duration_s``, realistic encoder."""
    base = _base(SENSORS[REALISTIC])
    cycles = max(1, round((duration_s - base.protocol.duration_s) / PERIOD_S) + 3)
    protocol = base.protocol.model_copy(update={
        joint: getattr(base.protocol, joint).model_copy(update={"repetitions": cycles})
        for joint in JOINT_NAMES})
    return base.with_changes(protocol=protocol)


def population_runs(n: int, seed: int, duration_s: float) -> list[SweepRun]:
    base = repeated_protocol(duration_s)
    runs: list[SweepRun] = []
    for i, subject in enumerate(subjects(n, seed)):
        for kind in CONDITION_KINDS:
            session = base.with_changes(subject=subject, condition=condition_from_kind(kind),
                                        seed=subject_seed(seed, i))
            runs.append(SweepRun.make(len(runs), session, {
                "subject": i, "height_m": subject.height_m, "mass_kg": subject.mass_kg,
                "sex": subject.sex, "anthropometry": subject.anthropometry,
                "condition": kind}))
    return runs


def population_batch(runs: Sequence[SweepRun]) -> list[dict[str, Any]]:
    """One batch of the population (top-level, for a worker process): each run's row with
    ``Σθ̂`` and the largest norm of ``M̂, Ĉ, Ĥ`` at half time and at the end, and their
    growth rates from half time to the protocol's final slow-down."""
    from rehab_app.engine.runner import Runner

    sessions = [run.session() for run in runs]
    runner = Runner(sessions)
    # The cycles' second half: from half time to the final slow-down (whose transient is
    # the protocol's, once, not a drift).
    motion = next(m for m in sessions[0].protocol.motions() if m is not None)
    half_step = round(0.5 * runs[0].duration_s / runner.dt_s)
    last_step = round((motion.active_s - motion.ramp_s) / runner.dt_s)
    halfway: list[tuple[float, float]] = [(math.nan, math.nan)] * len(runs)
    before_end: list[tuple[float, float]] = [(math.nan, math.nan)] * len(runs)

    def estimates(i: int) -> tuple[float, float]:
        c = runner.arm_state(i)["controller"]
        return (float(c["theta_hat"].sum()),
                max(float(np.linalg.norm(c[k])) for k in ("M_hat", "C_hat", "H_hat")))

    def snapshot(into: list) -> None:
        for i in range(len(runs)):
            into[i] = estimates(i)

    runner.call_at(half_step, lambda: snapshot(halfway))
    runner.call_at(last_step, lambda: snapshot(before_end))
    results = runner.run()
    rows = []
    for i, (run, r) in enumerate(zip(runs, results, strict=True)):
        row = result_row(dict(run.labels), r.status.value, r.reason, r.metrics)
        final = estimates(i)
        span = (last_step - half_step) * runner.dt_s
        completed = r.ran_as_planned
        rate = [(b - a) / span if span > 0 and completed else None
                for a, b in zip(halfway[i], before_end[i], strict=True)]
        row.update(theta_sum_half=halfway[i][0], theta_sum_end=final[0],
                   theta_growth_per_s=rate[0], estimate_norm_half=halfway[i][1],
                   estimate_norm_end=final[1], estimate_growth_per_s=rate[1])
        rows.append(row)
    return rows


def run_population(runs: Sequence[SweepRun], workers: int, progress=None) -> list[dict]:
    groups = batches(runs, workers)
    rows: dict[int, dict[str, Any]] = {}
    done = 0
    with process_pool(workers) as pool:
        futures = {pool.submit(population_batch, group): group for group in groups}
        for future in concurrent.futures.as_completed(futures):
            group = futures[future]
            for run, row in zip(group, future.result(), strict=True):
                rows[run.index] = row
            done += len(group)
            if progress is not None:
                progress(done, len(runs))
    return [rows[run.index] for run in runs]


__all__ = [
    "ESTIMATORS",
    "PAPER_SUBJECT",
    "REALISTIC",
    "SENSORS",
    "SUBJECTS",
    "estimator_runs",
    "population_batch",
    "population_runs",
    "repeated_protocol",
    "run_population",
    "table_runs",
]
