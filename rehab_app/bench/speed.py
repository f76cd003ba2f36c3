"""Engine speed benchmark: cost per step of the headless loop, where it goes, and the
live loop's lag, against reference implementations run in the same process.

**Headless.** One session (the paper's protocol, section 4, repeated to fill
``--duration``; default AITSMC, the paper's subject, relaxed, 1 kHz, recorded to a
temporary run folder as ``rehab-app run`` does) runs through the same
:class:`rehab_app.session.SessionRunner` loop with three plants:

- ``pinocchio``: :class:`rehab_app.plant.PinocchioPlant`, the engine's plant;
- ``mujoco``: :class:`rehab_app.bench.mujoco_plant.MujocoPlant`, reference (a);
- ``closed-form``: :class:`rehab_app.bench.closed_form_plant.ClosedFormPlant`, reference (b).

Each is timed ``--repeats`` times (plants interleaved, so slow phases of a shared machine
hit all of them) after an untimed warm-up run each; the figures are medians (with the
range), and ratios are reference/ours (above 1: the engine is faster). One further
instrumented run per plant splits the step into plant, controller, supervisor,
recording (CSV + metrics, replayed on the same samples) and the rest of the loop
(reference, sample rows, ring buffer); its timers make that run a few per cent slower.
A cProfile run of the engine gives the top functions.

**Population.** 100 subjects (:func:`rehab_app.population.members`, seed 0), one
``--duration`` session each, through :func:`rehab_app.bench.controllers.run_sweep` on
2 processes (the target's 2 cores); wall time includes starting the worker processes.

**Live.** See :mod:`rehab_app.bench.live`.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import io
import math
import pathlib
import pstats
import statistics
import sys
import tempfile
import time
from typing import Any

import numpy as np

from rehab_app.arm import Arm
from rehab_app.bench.common import (
    Target,
    fmt,
    machine,
    machine_line,
    markdown_table,
    targets_table,
    usable_cores,
    write_outputs,
)
from rehab_app.controllers import Controller, build_controller
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.plant import PinocchioPlant, Plant
from rehab_app.population import members
from rehab_app.protocols import Session, paper_reproduction, session_from_data, session_to_json_data
from rehab_app.recording import (
    FLUSH_EVERY_S,
    SAMPLE_COLUMNS,
    MetricsAccumulator,
    RunRecorder,
)
from rehab_app.session import SessionResult, SessionRunner

PLANT_KINDS: tuple[str, ...] = ("pinocchio", "mujoco", "closed-form")
PLANT_LABELS = {
    "pinocchio": "Pinocchio (engine)",
    "mujoco": "MuJoCo (reference a)",
    "closed-form": "closed-form (reference b)",
}
POPULATION_SUBJECTS = 100
POPULATION_WORKERS = 2
"""The population target is stated for 2 cores: that many processes (fewer if fewer cores)."""

HEADLESS_SPEEDUP_TARGET = 1.2
"""The engine's headless loop should be at least this much faster than the MuJoCo one."""
POPULATION_TARGET_S_PER_SESSION_S = 1.0
"""100 subjects × D s of session should take at most D s of wall time on 2 cores."""
PROFILE_TOP = 15
WARMUP_S = 5.0
"""Each plant first runs this long untimed: the first runs in a process are slower."""


def speed_session(duration_s: float) -> Session:
    """The paper's experiment with its cycles repeated to last ``duration_s`` (s)."""
    data = session_to_json_data(paper_reproduction())
    motions = [data["protocol"][j] for j in JOINT_NAMES if data["protocol"].get(j)]
    cycle_s = max(m["period_s"] + 2.0 * m.get("hold_s", 0.0) for m in motions)
    repetitions = max(1, math.ceil(duration_s / cycle_s))
    for motion in motions:
        motion["repetitions"] = repetitions
    data.update(name="speed-benchmark", duration_s=duration_s,
                description="The paper's protocol repeated (speed benchmark).")
    return session_from_data(data)


def build_plant(kind: str, arm: Arm, session: Session) -> Plant:
    """The plant ``kind`` (:data:`PLANT_KINDS`) of ``arm``, configured as the runner would."""
    human = session.condition.build()
    if kind == "pinocchio":
        return PinocchioPlant(arm, human, session.plant, seed=session.seed)
    if kind == "mujoco":
        from rehab_app.bench.mujoco_plant import MujocoPlant

        return MujocoPlant(arm, human, session.plant, seed=session.seed)
    if kind == "closed-form":
        from rehab_app.bench.closed_form_plant import ClosedFormPlant

        return ClosedFormPlant(arm, human, session.plant, seed=session.seed)
    raise ValueError(f"unknown plant {kind!r}; one of {', '.join(PLANT_KINDS)}")


def make_runner(kind: str, session: Session, runs_dir: pathlib.Path | None,
                keep_samples: bool = False) -> SessionRunner:
    arm = Arm(session.subject)
    return SessionRunner(session, runs_dir=runs_dir, keep_samples=keep_samples,
                         plant=build_plant(kind, arm, session), arm=arm)


# -- headless timing -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class HeadlessRun:
    """One timed headless run: wall time of ``runner.run()`` (s) and its outcome."""

    plant: str
    wall_s: float
    steps: int
    status: str
    rmse_deg: tuple[float, ...]

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.wall_s / max(self.steps, 1)


def time_headless(kind: str, session: Session, runs_dir: pathlib.Path) -> HeadlessRun:
    runner = make_runner(kind, session, runs_dir)
    t0 = time.perf_counter()
    result = runner.run()
    wall = time.perf_counter() - t0
    return HeadlessRun(kind, wall, int(result.metrics["steps"]), result.status.value,
                       tuple(result.metrics["rmse_deg"]))


# -- instrumented run ------------------------------------------------------------------------


class _Stopwatch:
    __slots__ = ("calls", "seconds")

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0


class TimedPlant:
    """A :class:`rehab_app.plant.Plant` that adds the time spent in ``plant`` to a stopwatch."""

    def __init__(self, plant: Plant) -> None:
        self.inner = plant
        self.watch = _Stopwatch()
        self.joint_names = plant.joint_names
        self.dt_s = plant.dt_s
        self.limits = plant.limits

    @property
    def t_s(self) -> float:
        return self.inner.t_s

    @property
    def last_tau_hum(self):
        return getattr(self.inner, "last_tau_hum", 0.0)

    @property
    def last_tau_ext(self):
        return getattr(self.inner, "last_tau_ext", 0.0)

    def _timed(self, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.watch.seconds += time.perf_counter() - t0
        self.watch.calls += 1
        return out

    def reset(self, q0: np.ndarray) -> None:
        self._timed(self.inner.reset, q0)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self._timed(self.inner.read)

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._timed(getattr(self.inner, "true_state", self.inner.read))

    def step(self, u: np.ndarray) -> np.ndarray:
        return self._timed(self.inner.step, u)


class _TimedMethod:
    """Wraps an object; one method is timed, every other attribute is the wrapped one's."""

    def __init__(self, inner: Any, method: str) -> None:
        self.inner = inner
        self.watch = _Stopwatch()
        fn = getattr(inner, method)
        watch = self.watch

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            watch.seconds += time.perf_counter() - t0
            watch.calls += 1
            return out

        self.__dict__[method] = timed

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class TimedController(_TimedMethod):
    """A :class:`rehab_app.controllers.Controller` whose ``compute`` is timed."""

    def __init__(self, controller: Controller) -> None:
        super().__init__(controller, "compute")

    @property
    def telemetry(self):  # read every step: skip __getattr__
        return self.inner.telemetry


@dataclasses.dataclass(frozen=True)
class Breakdown:
    """Where one step's time goes, µs per step."""

    plant: str
    steps: int
    total_us: float
    plant_us: float
    controller_us: float
    supervisor_us: float
    recording_us: float

    @property
    def loop_us(self) -> float:
        """The rest: reference, sample rows, ring buffer, commands (and the timers)."""
        return self.total_us - self.plant_us - self.controller_us - self.supervisor_us \
            - self.recording_us

    def parts(self) -> dict[str, float]:
        return {"plant": self.plant_us, "controller": self.controller_us,
                "supervisor": self.supervisor_us, "recording": self.recording_us,
                "loop": self.loop_us}


def replay_recording(result: SessionResult, session: Session, folder: pathlib.Path) -> float:
    """Seconds to record ``result``'s samples again as the runner does: CSV blocks of
    :data:`FLUSH_EVERY_S` into a run folder, plus the metrics accumulator."""
    assert result.samples is not None
    data = np.column_stack([result.samples[c] for c in SAMPLE_COLUMNS])
    dt = session.plant.dt_s
    rows = max(1, round(FLUSH_EVERY_S / dt))
    recorder = RunRecorder(folder, session_to_json_data(session))
    metrics = MetricsAccumulator(len(JOINT_NAMES), dt, steady_after_s=0.0)
    t0 = time.perf_counter()
    for start in range(0, len(data), rows):
        block = data[start:start + rows]
        metrics.add(block)
        recorder.write(block)
    recorder.finish(metrics.summary())
    return time.perf_counter() - t0


def instrumented_run(kind: str, session: Session, tmp: pathlib.Path) -> Breakdown:
    """One run with the plant, controller and supervisor timed (see the module docstring)."""
    arm = Arm(session.subject)
    dt = session.plant.dt_s
    plant = TimedPlant(build_plant(kind, arm, session))
    controller = TimedController(build_controller(session.controller, arm, dt, seed=session.seed))
    runner = SessionRunner(session, runs_dir=tmp / f"instrumented-{kind}", keep_samples=True,
                           plant=plant, controller=controller, arm=arm)
    supervisor = _TimedMethod(runner.supervisor, "check")
    runner.supervisor = supervisor  # type: ignore[assignment]
    t0 = time.perf_counter()
    result = runner.run()
    total = time.perf_counter() - t0
    steps = int(result.metrics["steps"])
    recording = replay_recording(result, session, tmp / f"replay-{kind}")
    us = 1e6 / max(steps, 1)
    return Breakdown(kind, steps, total * us, plant.watch.seconds * us,
                     controller.watch.seconds * us, supervisor.watch.seconds * us,
                     recording * us)


def profile_engine(session: Session, tmp: pathlib.Path, top: int = PROFILE_TOP) -> str:
    """cProfile of one engine run: the ``top`` functions by own time, as text."""
    runner = make_runner("pinocchio", session, tmp / "profile")
    profiler = cProfile.Profile()
    profiler.enable()
    runner.run()
    profiler.disable()
    stream = io.StringIO()
    stats = pstats.Stats(profiler, stream=stream)
    stats.strip_dirs().sort_stats("tottime").print_stats(top)
    text = stream.getvalue()
    start = text.find("ncalls")
    return text[start:].rstrip() if start >= 0 else text.strip()


# -- population ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PopulationRun:
    subjects: int
    session_s: float
    workers: int
    wall_s: float
    completed: int
    statuses: dict[str, int]

    @property
    def target_s(self) -> float:
        return POPULATION_TARGET_S_PER_SESSION_S * self.session_s

    @property
    def throughput(self) -> float:
        """Simulated seconds per wall second, all workers together."""
        return self.subjects * self.session_s / self.wall_s if self.wall_s > 0 else 0.0


def time_population(duration_s: float, subjects: int = POPULATION_SUBJECTS,
                    workers: int | None = None) -> PopulationRun:
    from rehab_app.bench.controllers import Cell, run_sweep, subject_seed

    base = speed_session(duration_s)
    cells = [Cell.make(base, "aitsmc", m, subject_seed(0, m.index), None)
             for m in members(subjects, 0)]
    workers = workers or min(POPULATION_WORKERS, usable_cores())
    t0 = time.perf_counter()
    rows = run_sweep(cells, workers=workers)
    wall = time.perf_counter() - t0
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return PopulationRun(subjects, duration_s, workers, wall, statuses.get("completed", 0),
                         statuses)


# -- the command -----------------------------------------------------------------------------


def parse_clients(text: str) -> list[int]:
    """``"0,1,3"`` → ``[0, 1, 3]`` (each 0–32)."""
    from rehab_app.errors import InvalidInputError

    try:
        counts = [int(part) for part in text.split(",") if part.strip() != ""]
    except ValueError:
        counts = []
    if not counts or any(not 0 <= c <= 32 for c in counts):
        raise InvalidInputError.single(
            "--clients", text, "must be comma-separated client counts in [0, 32], e.g. 0,1,3"
        )
    return counts


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else math.nan


def say(text: str) -> None:
    """Progress on stderr (stdout is the report)."""
    print(text, file=sys.stderr, flush=True)


def bench_speed(args: argparse.Namespace) -> int:
    """``rehab-app bench speed``: measure, print and write ``speed.md`` and ``speed.json``."""
    from rehab_app.bench import live
    from rehab_app.bench.mujoco_plant import MujocoMissingError, import_mujoco

    clients = parse_clients(args.clients)
    session = speed_session(args.duration)
    kinds = list(PLANT_KINDS)
    notes: list[str] = []
    try:
        import_mujoco()
    except MujocoMissingError as exc:
        kinds.remove("mujoco")
        notes.append(str(exc))
        print(f"warning: {exc}", file=sys.stderr)

    runs: dict[str, list[HeadlessRun]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory(prefix="rehab-bench-") as tmp_name:
        tmp = pathlib.Path(tmp_name)
        warmup = speed_session(min(args.duration, WARMUP_S))
        for kind in kinds:  # first runs in a process are slower: not counted
            time_headless(kind, warmup, tmp / "warm-up")
        for r in range(args.repeats):
            order = kinds[r % len(kinds):] + kinds[:r % len(kinds)]
            for kind in order:
                run = time_headless(kind, session, tmp / f"timed-{kind}")
                runs[kind].append(run)
                say(f"  headless {kind}: {run.us_per_step:.1f} µs/step "
                    f"(repeat {r + 1}/{args.repeats})")
        breakdowns = {}
        for kind in kinds:
            breakdowns[kind] = instrumented_run(kind, session, tmp)
            say(f"  breakdown {kind}: {breakdowns[kind].parts()}")
        profile = profile_engine(session, tmp)
    say(f"  population: {POPULATION_SUBJECTS} subjects × {args.duration:g} s …")
    population = time_population(args.duration)
    say(f"  population: {population.wall_s:.1f} s")
    live_results = live.measure(clients, args.live_seconds, progress=say)

    headless = {
        kind: {
            "us_per_step_median": _median([r.us_per_step for r in rs]),
            "us_per_step_min": min(r.us_per_step for r in rs),
            "us_per_step_max": max(r.us_per_step for r in rs),
            "realtime_factor_median": _median([1e6 * session.plant.dt_s / r.us_per_step
                                               for r in rs]),
            "us_per_step_all": [round(r.us_per_step, 3) for r in rs],
            "status": [r.status for r in rs],
            "rmse_deg": list(rs[-1].rmse_deg),
            "steps": rs[-1].steps,
        }
        for kind, rs in runs.items()
    }
    ours = headless["pinocchio"]["us_per_step_median"]
    for h in headless.values():
        h["ratio_reference_over_ours"] = h["us_per_step_median"] / ours
    targets = make_targets(headless, population, live_results, args.live_seconds)
    data = {
        "benchmark": "speed",
        "machine": machine(),
        "session": {"name": session.name, "duration_s": args.duration,
                    "controller": session.controller.name, "dt_s": session.plant.dt_s,
                    "summary": session.summary()},
        "repeats": args.repeats,
        "headless": headless,
        "breakdown_us_per_step": {k: {**b.parts(), "total": b.total_us}
                                  for k, b in breakdowns.items()},
        "profile_top": profile.splitlines(),
        "population": {**dataclasses.asdict(population), "target_s": population.target_s,
                       "throughput": population.throughput},
        "live": [r.as_json() for r in live_results],
        "targets": [t.as_json() for t in targets],
        "notes": notes,
    }
    markdown = markdown_report(data, targets, breakdowns, live_results)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_outputs(out, "speed", markdown, data)
    print(markdown)
    for path in paths:
        say(f"wrote {path}")
    return 0


def make_targets(headless: dict[str, dict[str, Any]], population: PopulationRun,
                 live_results: list, live_seconds: float) -> list[Target]:
    """The issue's targets next to what was measured."""
    from rehab_app.bench.live import DRIFT_LIMIT_MS, LAG_P99_TARGET_MS, TARGET_CLIENTS

    targets = []
    if "mujoco" in headless:
        speedup = headless["mujoco"]["ratio_reference_over_ours"]
        targets.append(Target(
            f"headless {headless['pinocchio']['steps'] / 1000:g} s session vs MuJoCo plant",
            f"{speedup:.2f}× (engine {headless['pinocchio']['us_per_step_median']:.1f} µs/step, "
            f"MuJoCo {headless['mujoco']['us_per_step_median']:.1f} µs/step)",
            f"≥ {HEADLESS_SPEEDUP_TARGET:g}× faster", speedup >= HEADLESS_SPEEDUP_TARGET,
            "ratio of medians, same loop and controller",
        ))
    else:
        targets.append(Target("headless session vs MuJoCo plant", "not measured",
                              f"≥ {HEADLESS_SPEEDUP_TARGET:g}× faster", None,
                              "MuJoCo is not installed"))
    targets.append(Target(
        f"population: {population.subjects} subjects × {population.session_s:g} s",
        f"{population.wall_s:.1f} s on {population.workers} processes "
        f"({population.throughput:.0f}× real time; {population.completed} completed)",
        f"≤ {population.target_s:g} s on 2 cores",
        population.wall_s <= population.target_s,
        "includes starting the worker processes",
    ))
    with_target = [r for r in live_results if r.clients == TARGET_CLIENTS]
    if not with_target:
        targets.append(Target(f"live lag p99, {TARGET_CLIENTS} clients", "not measured",
                              f"≤ {LAG_P99_TARGET_MS:g} ms", None,
                              f"--clients did not include {TARGET_CLIENTS}"))
        targets.append(Target("live drift", "not measured", "none over 10 min", None, ""))
    for r in with_target:
        if r.error:
            targets.append(Target(f"live lag p99, {r.clients} clients", "failed",
                                  f"≤ {LAG_P99_TARGET_MS:g} ms", None, r.error))
            continue
        targets.append(Target(
            f"live lag p99, {r.clients} clients",
            f"{r.p99_ms:.2f} ms (p50 {r.p50_ms:.2f}, max {r.max_ms:.1f}; sampled over the "
            f"window {r.sampled_p99_ms:.2f})",
            f"≤ {LAG_P99_TARGET_MS:g} ms",
            max(r.p99_ms, r.sampled_p99_ms) <= LAG_P99_TARGET_MS, r.server,
        ))
        targets.append(Target(
            f"live drift, {r.clients} clients",
            f"{r.drift_ms_per_min:+.3f} ms/min over {r.measured_s:.0f} s",
            "none over 10 min",
            math.isfinite(r.drift_ms_per_min) and abs(r.drift_ms_per_min) * 10.0 <= DRIFT_LIMIT_MS,
            f"sustained lag change × 10 min within ±{DRIFT_LIMIT_MS:g} ms"
            + ("" if live_seconds >= 600 else
               f"; measured over {live_seconds:g} s, not 10 min (--live-seconds 600)"),
        ))
    return targets


def markdown_report(data: dict[str, Any], targets: list[Target],
                    breakdowns: dict[str, Breakdown], live_results: list) -> str:
    s = data["session"]
    headless = data["headless"]
    lines = [
        "# Engine speed benchmark",
        "",
        f"Machine: {machine_line(data['machine'])}.",
        "",
        f"Session: {s['summary']}; {s['duration_s']:g} s at {1 / s['dt_s']:g} Hz, "
        "recorded to a run folder; the same SessionRunner loop and controller with each plant.",
        "",
        "## Targets",
        "",
        targets_table(targets),
        "",
        f"## Headless loop (median of {data['repeats']} runs)",
        "",
        markdown_table(
            ["plant", "µs per step (min–max)", "real-time factor", "reference / ours",
             "RMSE ° (" + " / ".join(JOINT_NAMES) + ")", "status"],
            [[PLANT_LABELS[k],
              f"{h['us_per_step_median']:.1f} ({h['us_per_step_min']:.1f}–"
              f"{h['us_per_step_max']:.1f})", fmt(h["realtime_factor_median"]),
              fmt(h["ratio_reference_over_ours"]),
              " / ".join(fmt(v, 4) for v in h["rmse_deg"]), ", ".join(sorted(set(h["status"])))]
             for k, h in headless.items()],
        ),
        "",
        "## Where the time goes (one instrumented run per plant, µs per step)",
        "",
        "Plant = `read`/`true_state`/`step`; controller = `compute`; supervisor = `check`; "
        "recording = CSV blocks + metrics, replayed on the run's samples; loop = the rest "
        "(reference, sample rows, ring buffer, commands, the timers themselves).",
        "",
        markdown_table(
            ["plant", "plant", "controller", "supervisor", "recording", "loop",
             "total (timed run)"],
            [[PLANT_LABELS[k], *(f"{v:.1f} ({100 * v / b.total_us:.0f} %)"
                                 for v in b.parts().values()), f"{b.total_us:.1f}"]
             for k, b in breakdowns.items()],
        ),
        "",
        f"## Profile of the engine run (cProfile, top {PROFILE_TOP} by own time)",
        "",
        "```",
        *data["profile_top"],
        "```",
        "",
        "## Population",
        "",
        f"{data['population']['subjects']} subjects × {data['population']['session_s']:g} s "
        f"(AITSMC, the speed session's protocol) on {data['population']['workers']} "
        f"processes: {data['population']['wall_s']:.1f} s wall time, "
        f"{data['population']['throughput']:.0f} simulated s per wall s; outcomes "
        f"{data['population']['statuses']}.",
        "",
    ]
    from rehab_app.bench.live import live_markdown

    lines += [live_markdown(live_results), ""]
    if data["notes"]:
        lines += ["## Notes", "", *(f"- {n}" for n in data["notes"]), ""]
    return "\n".join(lines)
