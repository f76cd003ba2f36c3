"""Engine speed benchmark: the headless session against a plain peer loop, where the
engine's time goes, a population through ``rehab-app sweep``, the cost of the first run
after an install, and the live loop's lag with clients connected.

**Headless.** One session — the paper's protocol (section 4) repeated to fill
``--duration``, robust AITSMC, the paper's subject, 1 kHz — runs

- through the engine as ``rehab-app run`` does: :class:`rehab_app.engine.runner.SessionRunner`
  recording a run folder (``samples.csv`` of every step, metrics);
- through the peer (:mod:`rehab_app.bench.peer`): what a user would write instead, a plain
  Python loop around MuJoCo's ``mj_step`` with the same controller in floats, recording
  into a NumPy array.

Each is timed ``--repeats`` times, interleaved (slow phases of a shared machine hit both),
after an untimed warm-up run each; the figures are medians (with the range), and the
ratio is peer over engine (above 1: the engine is faster). Where the engine's time goes
comes from separate runs: the same session unrecorded, and the four ``pinocchio.aba``
calls of a step alone on the same model.

**Population.** ``rehab-app sweep`` of 100 generated subjects × ``--duration`` s of the same
protocol with the AITSMC on 2 processes, as a command (wall time includes Python's
start, the worker processes and writing ``sweep.csv``); once with the kernels cached, once
with an empty cache (they compile first).

**First run.** ``rehab-app run`` of one simulated second, cold (empty cache) and warm: the
difference is the kernels' compilation.

**Live.** See :mod:`rehab_app.bench.live`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from rehab_app.bench.common import Target, fmt, markdown_table, targets_table, write_outputs
from rehab_app.bench.live import (
    LAG_MAX_TARGET_MS,
    LAG_P99_TARGET_MS,
    TARGET_CLIENTS,
    LiveResult,
    live_markdown,
    measure_live,
)
from rehab_app.bench.workload import speed_session
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import write_json
from rehab_app.machine import machine, machine_line
from rehab_app.protocols import Session
from rehab_app.session_files import session_to_json_data

HEADLESS_SPEEDUP_TARGET = 1.5
"""The engine's recorded headless session should be at least this much faster than the peer."""
POPULATION_SUBJECTS = 100
POPULATION_WORKERS = 2
POPULATION_TARGET_S = 10.0
FIRST_RUN_TARGET_S = 15.0
WARMUP_S = 5.0


def say(text: str) -> None:
    """Progress on stderr (stdout is the report)."""
    print(text, file=sys.stderr, flush=True)


# -- headless --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class HeadlessRun:
    """One timed headless run: wall time (s) and its outcome."""

    kind: str
    wall_s: float
    steps: int
    rmse_deg: tuple[float, ...]

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.wall_s / max(self.steps, 1)


def time_engine(session: Session, runs_dir: pathlib.Path | None) -> HeadlessRun:
    from rehab_app.engine.runner import SessionRunner

    runner = SessionRunner(session, runs_dir=runs_dir, keep_samples=False)
    t0 = time.perf_counter()
    result = runner.run()
    wall = time.perf_counter() - t0
    if not result.ran_as_planned:
        raise RuntimeError(f"the benchmark session did not complete: {result.reason}")
    steps = result.metrics.steps
    rmse = tuple(v for v in result.metrics.rmse_deg or () if v is not None)
    if steps is None or len(rmse) != len(JOINT_NAMES):
        raise RuntimeError("the benchmark session's metrics have no step count or no RMSE "
                           f"for every joint: {result.metrics.rmse_deg}")
    return HeadlessRun("engine" if runs_dir is not None else "engine, unrecorded", wall,
                       int(steps), rmse)


def time_peer(session: Session) -> HeadlessRun:
    from rehab_app.bench.peer import run_peer

    run = run_peer(session)
    return HeadlessRun("peer", run.wall_s, run.steps, tuple(run.rmse_deg()))


def aba_us_per_step(session: Session, calls: int = 20_000) -> float:
    """Four ``pinocchio.aba`` calls, as one step makes them, on the engine's model (µs)."""
    import pinocchio as pin

    from rehab_app.engine.kernels import plant as pk
    from rehab_app.engine.plant import SimulatedArms

    arms = SimulatedArms([session])
    model, data = arms.pin_model, arms.pin_data
    q, v, tau = (arms.x[row] for row in (pk.Q_IN, pk.V_IN, pk.TAU_IN))
    world = pin.Convention.WORLD
    t0 = time.perf_counter()
    for _ in range(calls):
        pin.aba(model, data, q, v, tau, world)
    return 4e6 * (time.perf_counter() - t0) / calls


def measure_headless(session: Session, repeats: int, tmp: pathlib.Path) -> dict[str, Any]:
    warmup = speed_session(min(session.run_duration_s, WARMUP_S))
    time_engine(warmup, tmp / "warm-up")
    time_peer(warmup)
    runs: dict[str, list[HeadlessRun]] = {"engine": [], "peer": [], "engine, unrecorded": []}
    for r in range(repeats):
        order = ["engine", "peer"] if r % 2 == 0 else ["peer", "engine"]
        for kind in order:
            run = (time_engine(session, tmp / f"timed-{r}") if kind == "engine"
                   else time_peer(session))
            runs[kind].append(run)
            say(f"  headless {kind}: {run.us_per_step:.2f} µs/step (repeat {r + 1}/{repeats})")
        runs["engine, unrecorded"].append(time_engine(session, None))
    out: dict[str, Any] = {}
    for kind, rs in runs.items():
        us = [r.us_per_step for r in rs]
        out[kind] = {"us_per_step_median": statistics.median(us), "us_per_step_min": min(us),
                     "us_per_step_max": max(us), "us_per_step_all": [round(u, 3) for u in us],
                     "steps": rs[0].steps, "rmse_deg": list(rs[0].rmse_deg)}
    engine = out["engine"]["us_per_step_median"]
    out["ratio_peer_over_engine"] = out["peer"]["us_per_step_median"] / engine
    aba = aba_us_per_step(session)
    unrecorded = out["engine, unrecorded"]["us_per_step_median"]
    out["breakdown_us_per_step"] = {
        "pinocchio.aba (4 calls)": aba,
        "kernels and loop": max(unrecorded - aba, 0.0),
        "recording (CSV, run folder)": max(engine - unrecorded, 0.0),
        "total": engine,
    }
    return out


# -- population and first run (as commands) --------------------------------------------------


def _command(args: list[str], cache: pathlib.Path | None = None) -> tuple[float, str]:
    """Run ``rehab-app args`` in a fresh process; (wall s, stdout). ``cache``: its kernel
    cache (``NUMBA_CACHE_DIR``; an empty folder makes it compile first)."""
    env = dict(os.environ)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "rehab_app.cli", *args], env=env,
                          capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"rehab-app {' '.join(args)} failed: {proc.stderr.strip()[-500:]}")
    return wall, proc.stdout


def measure_population(session: Session, subjects: int, tmp: pathlib.Path,
                       cold: bool = True) -> dict[str, Any]:
    path = tmp / "population-session.json"
    write_json(path, session_to_json_data(session))
    args = ["sweep", "--session", str(path), "--subjects", str(subjects),
            "--controllers", "aitsmc", "--workers", str(POPULATION_WORKERS), "--quiet"]
    out: dict[str, Any] = {"subjects": subjects, "session_s": session.run_duration_s,
                           "workers": POPULATION_WORKERS}
    wall, _ = _command([*args, "--out", str(tmp / "warm")])
    record = json.loads((tmp / "warm" / "sweep.json").read_text())
    out.update(wall_s=wall, in_command_s=record["wall_time_s"], statuses=record["statuses"])
    if cold:
        cold_wall, _ = _command([*args, "--out", str(tmp / "cold")], cache=tmp / "cold-cache")
        out["cold_wall_s"] = cold_wall
    return out


def measure_first_run(tmp: pathlib.Path) -> dict[str, float]:
    session = tmp / "first-run.json"
    write_json(session, session_to_json_data(speed_session(1.0)))
    args = ["run", str(session), "--no-record", "--quiet"]
    cold, _ = _command(args, cache=tmp / "first-run-cache")
    warm, _ = _command(args, cache=tmp / "first-run-cache")
    return {"cold_s": cold, "warm_s": warm, "compile_s": cold - warm}


# -- the command -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SpeedParams:
    """What ``rehab-app bench speed`` measures, and for how long.

    Attributes:
        duration_s: Simulated length of the headless session and of each population run.
        repeats: Timed runs of each headless loop (the figures are their medians).
        live_seconds: Wall-clock length of each live-loop measurement window.
        clients: Websocket client counts, one live window each.
        browsers: Headless Chromium tabs for one more live window (0: none).
        population_subjects: Generated subjects of the population sweep.
        cold: Also measure with an empty kernel cache (population, first run).
        out: Folder that receives ``speed.md`` and ``speed.json``.
    """

    duration_s: float = 60.0
    repeats: int = 3
    live_seconds: float = 60.0
    clients: tuple[int, ...] = (0, 1, 3)
    browsers: int = 0
    population_subjects: int = POPULATION_SUBJECTS
    cold: bool = True
    out: pathlib.Path = pathlib.Path("bench-out")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SpeedParams:
        """From the options of ``rehab-app bench speed``."""
        return cls(duration_s=args.duration, repeats=args.repeats,
                   live_seconds=args.live_seconds, clients=tuple(args.clients),
                   browsers=args.browsers, population_subjects=args.population,
                   cold=not args.warm_only, out=args.out)


def bench_speed(params: SpeedParams | None = None, **fields: Any) -> int:
    """``rehab-app bench speed``: measure, print and write ``speed.md`` and ``speed.json``.

    Args:
        params: What to measure; or its fields as keywords (``bench_speed(repeats=1)``).
    """
    from rehab_app.bench.mujoco_plant import import_mujoco

    p = params if params is not None else SpeedParams(**fields)
    import_mujoco()  # the peer needs it: say so before anything runs
    session = speed_session(p.duration_s)
    with tempfile.TemporaryDirectory(prefix="rehab-bench-") as tmp_name:
        tmp = pathlib.Path(tmp_name)
        headless = measure_headless(session, p.repeats, tmp)
        say(f"  population: {p.population_subjects} subjects × {p.duration_s:g} s …")
        population = measure_population(session, p.population_subjects, tmp, cold=p.cold)
        say(f"  population: {population['wall_s']:.1f} s")
        first = measure_first_run(tmp) if p.cold else None
    live_results = measure_live(list(p.clients), p.live_seconds, browsers=p.browsers,
                                progress=say)
    targets = make_targets(headless, population, first, live_results)
    data = {
        "benchmark": "speed", "machine": machine(),
        "session": {"name": session.name, "duration_s": p.duration_s,
                    "dt_s": session.plant.dt_s, "controller": session.controller.name,
                    "summary": session.summary()},
        "repeats": p.repeats, "headless": headless, "population": population,
        "first_run": first, "live": [r.as_json() for r in live_results],
        "targets": [t.as_json() for t in targets],
    }
    markdown = markdown_report(data, targets, live_results)
    out = pathlib.Path(p.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_outputs(out, "speed", markdown, data)
    print(markdown)
    for path in paths:
        say(f"wrote {path}")
    return 0


def make_targets(headless: dict[str, Any], population: dict[str, Any],
                 first: dict[str, float] | None,
                 live_results: list[LiveResult]) -> list[Target]:
    """The targets next to what was measured."""
    ratio = headless["ratio_peer_over_engine"]
    targets = [Target(
        f"headless {headless['engine']['steps'] / 1000:g} s session, recorded, vs the peer",
        f"{ratio:.2f}× (engine {headless['engine']['us_per_step_median']:.2f} µs/step, peer "
        f"{headless['peer']['us_per_step_median']:.2f} µs/step)",
        f"≥ {HEADLESS_SPEEDUP_TARGET:g}× faster", ratio >= HEADLESS_SPEEDUP_TARGET,
        "medians, interleaved in one run",
    )]
    subjects, seconds = population["subjects"], population["session_s"]
    targets.append(Target(
        f"population: rehab-app sweep, {subjects} subjects × {seconds:g} s",
        f"{population['wall_s']:.1f} s (in the command {population['in_command_s']:.1f} s"
        + (f"; cold cache {population['cold_wall_s']:.1f} s" if "cold_wall_s" in population
           else "") + ")",
        f"≤ {POPULATION_TARGET_S:g} s on {population['workers']} cores",
        population["wall_s"] <= POPULATION_TARGET_S,
        "the whole command: Python start, workers, sweep.csv; kernels cached",
    ))
    if first is not None:
        targets.append(Target(
            "first run after an install (empty kernel cache)",
            f"+{first['compile_s']:.1f} s ({first['cold_s']:.1f} s against "
            f"{first['warm_s']:.1f} s)",
            f"< {FIRST_RUN_TARGET_S:g} s", first["compile_s"] < FIRST_RUN_TARGET_S,
            "rehab-app run of 1 s, cold then warm",
        ))
    for r in live_results:
        if r.clients != TARGET_CLIENTS and r.browsers != TARGET_CLIENTS:
            continue
        who = f"{r.browsers} Chromium tabs" if r.browsers else f"{r.clients} websocket clients"
        if r.error:
            targets.append(Target(f"live lag, {who}", "failed",
                                  f"p99 ≤ {LAG_P99_TARGET_MS:g} ms, max ≤ {LAG_MAX_TARGET_MS:g}",
                                  None, r.error))
            continue
        targets.append(Target(
            f"live lag, {who}",
            f"p99 {r.p99_ms:.2f} ms, max {r.max_ms:.1f} ms ({r.status})",
            f"p99 ≤ {LAG_P99_TARGET_MS:g} ms, max ≤ {LAG_MAX_TARGET_MS:g} ms",
            r.p99_ms <= LAG_P99_TARGET_MS and r.max_ms <= LAG_MAX_TARGET_MS, r.server,
        ))
    return targets


def markdown_report(data: dict[str, Any], targets: list[Target],
                    live_results: list[LiveResult]) -> str:
    s, h = data["session"], data["headless"]
    rows = [[kind, f"{h[kind]['us_per_step_median']:.2f} ({h[kind]['us_per_step_min']:.2f}–"
                   f"{h[kind]['us_per_step_max']:.2f})",
             fmt(1e6 * s["dt_s"] / h[kind]["us_per_step_median"]),
             " / ".join(fmt(v, 4) for v in h[kind]["rmse_deg"])]
            for kind in ("engine", "engine, unrecorded", "peer")]
    parts = data["headless"]["breakdown_us_per_step"]
    lines = [
        "# Engine speed benchmark", "",
        f"Machine: {machine_line(data['machine'])}.", "",
        f"Session: {s['summary']}; {s['duration_s']:g} s at {1 / s['dt_s']:g} Hz.", "",
        "## Targets", "", targets_table(targets), "",
        f"## Headless session (median of {data['repeats']} runs, interleaved)", "",
        markdown_table(["loop", "µs per step (min–max)", "real-time factor",
                        "RMSE ° (" + " / ".join(JOINT_NAMES) + ")"], rows), "",
        "The peer has no patient model (the engine's session has a relaxed patient), hence "
        "slightly different errors.", "",
        "## Where the engine's time goes (µs per step)", "",
        markdown_table(list(parts), [[f"{v:.2f}" for v in parts.values()]]), "",
        "## Population", "",
        f"{data['population']['subjects']} subjects × {data['population']['session_s']:g} s: "
        f"{data['population']['wall_s']:.1f} s for the whole `rehab-app sweep` command; "
        f"outcomes {data['population']['statuses']}.", "",
        live_markdown(live_results), "",
    ]
    return "\n".join(lines)
