"""``rehab-app``: the command line.

Every error a user can cause is one line on stderr and exit code 2 (invalid input) or 1
(anything else that went wrong); a traceback is a bug.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import pathlib
import re
import signal
import sys
import time
from collections.abc import Iterator, Sequence

from rehab_app.errors import InvalidInputError, RehabError
from rehab_app.files import printable
from rehab_app.progress import TimeBar, progress_bar

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2

DEFAULT_SESSIONS = pathlib.Path("sessions")
DEFAULT_RUNS = pathlib.Path("runs")


# -- argument types (each names the allowed range) -------------------------------------------


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or not 0.0 < value <= 86_400.0:
        raise argparse.ArgumentTypeError(f"{text} must be in (0, 86400] seconds")
    return value


def _integer(low: int, high: int, note: str = ""):
    """An argparse type: an integer in ``[low, high]`` (``note`` explains the range)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} must be in [{low}, {high}]{note}")
        return value

    return parse


_seed = _integer(0, 2**32 - 1)
_port = _integer(0, 65535, " (0: any free port)")


def _grid(text: str):
    from rehab_app.sweeps import parse_grid

    try:
        return parse_grid(text)
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _codes(text: str) -> list[str]:
    codes = [c.strip() for c in text.split(",") if c.strip()]
    if not codes or not all(re.fullmatch(r"all|[A-Z][A-Z0-9-]{0,15}", c) for c in codes):
        raise argparse.ArgumentTypeError(
            f"{text!r}: comma-separated patient codes (P-0001,P-0002) or all")
    return codes


def _folder(text: str) -> pathlib.Path:
    """An argparse type: a folder path, not empty (``""`` would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder (it is empty)")
    return pathlib.Path(text)


def _names(names: Sequence[str], what: str):
    """An argparse type: a comma-separated list of ``names``."""

    def parse(text: str) -> tuple[str, ...]:
        chosen = tuple(part.strip() for part in text.split(",") if part.strip())
        unknown = [c for c in chosen if c not in names]
        if unknown or not chosen:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(map(repr, unknown or [text]))}; choose from: "
                + ", ".join(names)
            )
        return chosen

    return parse


def _counts(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated client counts in [0, 32]."""
    try:
        counts = tuple(int(part) for part in text.split(",") if part.strip() != "")
    except ValueError:
        counts = ()
    if not counts or any(not 0 <= c <= 32 for c in counts):
        raise argparse.ArgumentTypeError(
            f"{text!r} must be comma-separated client counts in [0, 32], e.g. 0,1,3")
    return counts


def _choice(names: Sequence[str], what: str):
    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {text!r}; choose one of: {', '.join(names)}"
            )
        return text

    return parse


# -- commands --------------------------------------------------------------------------------


SIGNAL_REASONS = {
    signal.SIGINT: "interrupted (Ctrl-C)",
    signal.SIGTERM: "terminated (SIGTERM)",
    **({signal.SIGHUP: "hung up (SIGHUP)"} if hasattr(signal, "SIGHUP") else {}),
}
"""Signals that end a run like Stop (safe stop, record finished), with the reason."""


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Ctrl-C while the engine loads is acted on when it has loaded (a KeyboardInterrupt
    raised inside the compiler's callbacks would be swallowed there, and the run go on)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started ignoring it: it stays so
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _signals_stop(runner) -> Iterator[list[int]]:
    """While running, SIGINT, SIGTERM and SIGHUP stop ``runner`` (its safe stop, then the
    record is finished); a repeated signal changes nothing. Yields the signals received.
    A signal the tool was started with ignored stays ignored (``nohup``: SIGHUP; a
    background job: SIGINT)."""
    received: list[int] = []

    def handler(signum, frame) -> None:
        if not received:
            runner.stop(SIGNAL_REASONS[signum], source="signal")
        received.append(signum)

    previous = {s: signal.signal(s, handler) for s in SIGNAL_REASONS
                if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield received
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _session_with_overrides(args: argparse.Namespace):
    from rehab_app.controllers import default_config
    from rehab_app.human import condition_from_kind
    from rehab_app.protocols import load_session

    session = load_session(args.session)
    changes = {}
    if args.controller is not None:
        changes["controller"] = default_config(args.controller)
    if args.condition is not None:
        changes["condition"] = condition_from_kind(args.condition)
    if args.duration is not None:
        changes["duration_s"] = args.duration
    if args.seed is not None:
        changes["seed"] = args.seed
    return session.with_changes(**changes) if changes else session


def _cmd_run(args: argparse.Namespace) -> int:
    with _interrupts_deferred():
        from rehab_app.engine.runner import SessionRunner

        session = _session_with_overrides(args)
        clinic = None
        if args.patient is not None:
            session, clinic = _for_patient(session, args)
        runner = SessionRunner(session, runs_dir=None if args.no_record else args.out,
                               keep_samples=False)
    bar = None if args.quiet else TimeBar(session.run_duration_s)
    with _signals_stop(runner) as received:
        try:
            result = runner.run(progress=bar)
        finally:
            if bar is not None:
                bar.close()
    m = result.metrics
    joints = m["joints"]
    rmse = ", ".join(f"{j} {v:.3f}°" for j, v in zip(joints, m["rmse_deg"], strict=True))
    peak = ", ".join(f"{j} {v:.1f} N·m" for j, v in zip(joints, m["peak_torque_nm"], strict=True))
    print(f"{session.name}: {result.status.value}"
          + (f" ({result.reason})" if result.reason else ""))
    print(f"  {m['duration_s']:.1f} s simulated in {m['wall_time_s']:.2f} s "
          f"({m['realtime_factor']}× real time), controller {m['controller']}")
    print(f"  RMSE {rmse}; peak torque {peak}")
    if result.run_dir is not None:
        print(f"  recorded in {result.run_dir}")
        if clinic is not None:
            indexed = clinic.index_run(result.run_dir)
            print(f"  added to {session.patient}'s history in {clinic.data_dir}/"
                  if indexed is not None else
                  f"  not added to {session.patient}'s history: the run folder is unreadable")
        if args.report and not received:
            from rehab_app.report import write_report

            print(f"  report: {write_report(result.run_dir)}")
    if received:
        print(f"rehab-app: {SIGNAL_REASONS[received[0]]}", file=sys.stderr)
        return 128 + int(received[0])
    return EXIT_OK if result.status.value == "completed" else EXIT_FAILED


def _for_patient(session, args: argparse.Namespace):
    """The session as run for ``--patient`` (refused if it leaves the measured range), and
    the clinic that will index the run."""
    from rehab_app.clinic import Clinic
    from rehab_app.clinic_cli import find_patient
    from rehab_app.patients import prepare

    if args.no_record:
        raise InvalidInputError.single("--patient", args.patient,
                                       "a patient's run is recorded in their history: "
                                       "drop --no-record (or --patient)")
    clinic = Clinic(args.data)
    return prepare(session, find_patient(clinic, args.patient, "--patient")), clinic


def _cmd_sweep(args: argparse.Namespace) -> int:
    with _interrupts_deferred():
        from rehab_app import sweeps
        from rehab_app.engine.sweep import MAX_BATCH, OUTCOME_COLUMNS, run_sweep
        from rehab_app.machine import machine
        from rehab_app.protocols import load_session

    bases = [load_session(path) for path in args.session]
    if args.patients is not None:
        codes = None if args.patients == ["all"] else args.patients
        subjects = sweeps.clinic_subjects(args.data, codes)
    else:
        subjects = sweeps.generated_subjects(args.subjects, args.seed)
    runs = sweeps.plan(bases, subjects, args.conditions, args.controllers, args.grid,
                       args.duration)
    columns = [*dict(runs[0].labels), *OUTCOME_COLUMNS]
    folder = sweeps.SweepFolder(args.out, columns, sweeps.plan_digest(runs), args.resume)
    todo = [run for run in runs if run.index not in folder.done]
    simulated = sum(run.duration_s for run in todo)
    with sweeps.executor(args.scheduler, args.workers) as (pool, workers, where):
        info = {"sessions": [b.name for b in bases], "runs": len(runs),
                "grid": {g.name: list(g.values) for g in args.grid},
                "seed": args.seed, "where": where, "finished": False}
        folder.write_info(**info)
        if folder.done:
            print(f"resuming: {len(folder.done)} of {len(runs)} runs already in "
                  f"{folder.csv_path}", file=sys.stderr)
        # Small enough batches that rows arrive often (and a resume loses little), large
        # enough that the Python around each step is shared by several arms.
        batch = max(8, min(MAX_BATCH, math.ceil(len(todo) / max(1, 4 * workers))))
        t0 = time.perf_counter()
        with progress_bar(len(todo), "runs", quiet=args.quiet) as update:
            run_sweep(todo, workers=workers, executor=pool, progress=update,
                      on_rows=folder.append, max_batch=batch)
        wall = time.perf_counter() - t0
    rows = folder.finish()
    statuses: dict[str, int] = {}
    for row in rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    figure = sweeps.summary_figure(rows, args.grid, folder.out / "sweep.png")
    folder.write_info(**{**info, "finished": True, "statuses": statuses,
                         "simulated_s": round(simulated, 3), "wall_time_s": round(wall, 3),
                         "workers": workers, "machine": machine()})
    summary = ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
    print(f"{len(rows)} runs ({summary}); {len(todo)} run now, {simulated:.0f} s simulated "
          f"in {wall:.1f} s on {where}; wrote {folder.csv_path} and {figure.name}")
    return EXIT_OK


def _cmd_tune(args: argparse.Namespace) -> int:
    with _interrupts_deferred():
        from rehab_app import tuning
        from rehab_app.bench.common import markdown_table
        from rehab_app.clinic import Clinic
        from rehab_app.clinic_cli import find_patient
        from rehab_app.files import atomic_write_text, dumps_json, write_json
        from rehab_app.patients import prepare
        from rehab_app.protocols import load_session, session_to_json_data

    session = load_session(args.session)
    if args.patient is not None:
        session = prepare(session, find_patient(Clinic(args.data), args.patient, "--patient"))
    tuning.space_for(session)  # a tunable controller, before any work
    if args.save is not None and args.save.exists():
        raise InvalidInputError.single("--save", str(args.save),
                                       "a new file (an existing session is never replaced)")
    t0 = time.perf_counter()
    with progress_bar(args.budget, "candidates", quiet=args.quiet) as update:
        result = tuning.tune(session, budget=args.budget, duration_s=args.duration,
                             seed=args.seed, workers=args.workers, progress=update)
    wall = time.perf_counter() - t0
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure = tuning.trade_off_figure(result, out / "tune.png")
    best, current = result.best, result.current
    write_json(out / "tune.json", {
        "session": session.name, "patient": session.patient, "controller": result.controller,
        "budget": args.budget, "duration_s": result.duration_s, "seed": args.seed,
        "score": result.score_label, "wall_time_s": round(wall, 3),
        "current": current.as_json(), "best": best.as_json() if best else None,
        "candidates": [c.as_json() for c in result.candidates],
    })
    print(f"{len(result.candidates)} candidates of {result.controller} gains, "
          f"{result.duration_s:g} s each, in {wall:.1f} s; score: {result.score_label}, "
          "RMS over the joints")
    print(markdown_table(tuning.TABLE_HEADER, tuning.table(result, args.top)))
    if best is None:
        print("no candidate is feasible: keep the current gains", file=sys.stderr)
        return EXIT_FAILED
    gains = result.best_gains()
    print(f"current: {current.score_deg:.3g}° ({tuning.describe(current.gains)})")
    print(f"best:    {best.score_deg:.3g}° ({tuning.describe(best.gains)})")
    print(dumps_json({"controller": {"name": result.controller,
                                     "gains": gains.model_dump(mode="json")}}))
    if args.save is not None:
        base = load_session(args.session)
        note = (f"Gains from rehab-app tune ({len(result.candidates)} candidates, seed "
                f"{args.seed}{', patient ' + session.patient if session.patient else ''}). ")
        tuned = base.with_changes(
            controller={"name": result.controller, "gains": gains.model_dump(mode="json")},
            description=(note + base.description)[:500])
        atomic_write_text(args.save, dumps_json(session_to_json_data(tuned)))
        print(f"wrote {args.save}")
    print(f"wrote {out / 'tune.json'} and {figure}")
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from rehab_app.protocols import load_session

    status = EXIT_OK
    for path in args.files:
        try:
            session = load_session(path)
        except InvalidInputError as exc:
            for line in exc.lines():
                print(line, file=sys.stderr)
            status = EXIT_INVALID
        else:
            print(f"{path}: valid ({session.summary()})")
    return status


def _cmd_list(args: argparse.Namespace) -> int:
    from rehab_app.files import printable
    from rehab_app.protocols import list_sessions
    from rehab_app.recording import list_runs

    entries = list_sessions(args.sessions)
    print(f"Sessions in {args.sessions}/:" if entries else f"No sessions in {args.sessions}/")
    width = max((len(e.name) for e in entries), default=0)
    for entry in entries:
        if entry.session is not None:
            print(f"  {entry.name:<{width}}  {printable(entry.session.summary())}")
        else:
            print(f"  {entry.name:<{width}}  INVALID: {entry.error}")
    runs = list_runs(args.runs, limit=args.runs_limit)
    if runs:
        print(f"Recent runs in {args.runs}/:")
        for run in runs:
            if run.damaged:
                print(f"  {run.label}  damaged: {run.problem}")
                continue
            rmse = [v for v in run.metrics.get("rmse_deg") or [] if v is not None]
            detail = f"RMSE {', '.join(f'{v:.2f}' for v in rmse)}°" if rmse else ""
            reason = run.metrics.get("fault_reason") or run.metrics.get("stop_reason") or ""
            print(f"  {run.label}  {run.status}  {detail}  {printable(reason)}".rstrip())
    return EXIT_OK


def _cmd_urdf(args: argparse.Namespace) -> int:
    from rehab_app.arm import Arm
    from rehab_app.protocols import parse_model
    from rehab_app.subject import Subject

    subject = parse_model(
        Subject,
        {"height_m": args.height, "mass_kg": args.mass, "sex": args.sex,
         "anthropometry": args.table},
        prefix="subject",
    )
    path = Arm(subject).write_urdf(args.out)
    print(f"wrote {path} ({subject.label()})")
    return EXIT_OK


def _cmd_serve(args: argparse.Namespace) -> int:
    from rehab_app.dashboard import serve
    from rehab_app.dashboard.access import Access

    access = Access.from_options(args.host, token=args.token, no_token=args.no_token)
    serve(host=args.host, port=args.port, sessions_dir=args.sessions, runs_dir=args.runs,
          access=access, data_dir=args.data)
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from rehab_app.report import write_report

    print(f"wrote {write_report(args.run_dir)}")
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.bench == "controllers":
        from rehab_app.bench.controllers import bench_controllers

        return bench_controllers(subjects=args.subjects, seed=args.seed,
                                 duration_s=args.duration, sessions_dir=args.sessions,
                                 workers=args.workers, out=args.out)
    if args.bench == "precision":
        from rehab_app.bench.precision import bench_precision

        return bench_precision(population=args.population, seed=args.seed,
                               population_duration_s=args.population_duration,
                               workers=args.workers, out=args.out)
    from rehab_app.bench.speed import bench_speed

    return bench_speed(duration_s=args.duration, repeats=args.repeats,
                       live_seconds=args.live_seconds, clients=args.clients,
                       browsers=args.browsers, out=args.out,
                       population_subjects=args.population, cold=not args.warm_only)


# -- parser ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from rehab_app import __version__
    from rehab_app.clinic_cli import add_parsers, data_option
    from rehab_app.controllers import CONTROLLER_NAMES
    from rehab_app.human import CONDITION_KINDS

    parser = argparse.ArgumentParser(
        prog="rehab-app",
        description="Upper-limb rehabilitation sessions with a simulated exoskeleton "
        "and the AITSMC controller.",
    )
    parser.add_argument("--version", action="version", version=f"rehab_app {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="run a session headless and record it",
                         description="Run a session file headless (faster than real time) "
                         "and record it in a run folder.")
    run.add_argument("session", type=pathlib.Path, help="session file (JSON)")
    run.add_argument("--out", type=_folder, default=DEFAULT_RUNS,
                     help="folder for run folders (default: runs/)")
    run.add_argument("--controller", type=_choice(CONTROLLER_NAMES, "controller"),
                     help="use this controller with its default gains: "
                     + ", ".join(CONTROLLER_NAMES))
    run.add_argument("--condition", type=_choice(CONDITION_KINDS, "condition"),
                     help="patient condition: " + ", ".join(CONDITION_KINDS))
    run.add_argument("--duration", type=_positive_seconds,
                     help="run this many seconds instead of the protocol's length")
    run.add_argument("--seed", type=_seed, help="seed of sensor noise and patient behaviour")
    run.add_argument("--no-record", action="store_true", help="do not write a run folder")
    run.add_argument("--report", action="store_true",
                     help="also write the HTML/PNG report into the run folder")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--device", type=pathlib.Path, metavar="FILE",
                       help="device profile (safety limits) instead of the shipped one")
    run.add_argument("--patient", metavar="CODE",
                     help="run for this patient: their body and measured range of motion "
                     "(refused if the protocol leaves it), added to their history")
    data_option(run)
    run.set_defaults(func=_cmd_run)

    sweep = sub.add_parser("sweep", help="run sessions over subjects, conditions, controllers "
                           "and gain grids",
                           description="Run every combination of protocols (session files), "
                           "subjects (generated, or the clinic's patients), patient "
                           "conditions, controllers and gain grids, in batches on every core "
                           "or on a Dask cluster; sweep.csv gets one row per run as it "
                           "arrives (every swept value a column), sweep.json the plan and "
                           "sweep.png a summary. --resume continues a sweep that stopped.")
    sweep.add_argument("--session", type=pathlib.Path, required=True, action="append",
                       help="session file (JSON): protocol, plant and safety options; "
                       "repeat for several protocols")
    sweep.add_argument("--subjects", type=_integer(1, 100_000), default=20,
                       help="generated subjects (default 20)")
    sweep.add_argument("--patients", type=_codes, metavar="CODES",
                       help="the clinic's patients instead: comma-separated codes, or all")
    data_option(sweep)
    sweep.add_argument("--seed", type=_seed, default=0, help="seed of the population")
    sweep.add_argument("--conditions", type=_names(CONDITION_KINDS, "condition"),
                       help="comma-separated patient conditions (default: the session's): "
                       + ",".join(CONDITION_KINDS))
    sweep.add_argument("--controllers", type=_names(CONTROLLER_NAMES, "controller"),
                       help="comma-separated controllers (default: the session's): "
                       + ",".join(CONTROLLER_NAMES))
    sweep.add_argument("--grid", type=_grid, action="append", default=[],
                       metavar="GAIN=FROM:TO:COUNT|V1,V2,…",
                       help="sweep a controller gain (repeat for more: every combination)")
    sweep.add_argument("--duration", type=_positive_seconds,
                       help="seconds per run instead of the protocol's length")
    sweep.add_argument("--workers", type=_integer(1, 256), help="processes (default: all cores)")
    sweep.add_argument("--scheduler", metavar="tcp://HOST:PORT|local:N",
                       help="run on a Dask cluster (pip install -e '.[cluster]'): a "
                       "scheduler's address, or local:N for N worker processes here")
    sweep.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out (the same arguments): run only the "
                       "runs not in its sweep.csv")
    sweep.add_argument("--out", type=_folder, required=True, help="output folder")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.add_argument("--device", type=pathlib.Path, metavar="FILE",
                       help="device profile (safety limits) instead of the shipped one")
    sweep.set_defaults(func=_cmd_sweep, controller=None, condition=None)

    tune = sub.add_parser("tune", help="search a controller's gains for a patient",
                          description="Search the gains of the session's controller on the "
                          "patient's model and condition with the batched engine: the "
                          "score is the tracking error, under limits on peak torque, "
                          "chattering, supervisor warnings and the sampling limit; "
                          "quasi-random (Sobol) candidates, then a local refinement, with a "
                          "fixed seed. Prints the best gains and the top candidates and "
                          "writes tune.json and the trade-off plot tune.png.")
    tune.add_argument("--session", type=pathlib.Path, required=True,
                      help="session file (JSON): protocol, condition and controller")
    tune.add_argument("--patient", metavar="CODE",
                      help="tune for this patient of the clinic (their body and range)")
    data_option(tune)
    tune.add_argument("--budget", type=_integer(4, 4096), default=64,
                      help="candidates in all, the current gains included (default 64)")
    tune.add_argument("--duration", type=_positive_seconds, default=20.0,
                      help="seconds of the protocol per candidate (default 20)")
    tune.add_argument("--seed", type=_seed, default=0, help="seed of the search")
    tune.add_argument("--top", type=_integer(1, 4096), default=10,
                      help="candidates shown (default 10)")
    tune.add_argument("--workers", type=_integer(1, 256), help="processes (default: all cores)")
    tune.add_argument("--save", type=pathlib.Path, metavar="FILE",
                      help="also write the session with the best gains to this new file")
    tune.add_argument("--out", type=_folder, default=pathlib.Path("tune-out"),
                      help="folder for tune.json and tune.png (default tune-out)")
    tune.add_argument("--quiet", action="store_true", help="no progress bar")
    tune.add_argument("--device", type=pathlib.Path, metavar="FILE",
                      help="device profile (safety limits) instead of the shipped one")
    tune.set_defaults(func=_cmd_tune)

    validate = sub.add_parser("validate", help="check session files",
                              description="Validate session files; exit code 2 if any is "
                              "invalid, with one line per problem.")
    validate.add_argument("files", nargs="+", type=pathlib.Path, metavar="FILE")
    validate.add_argument("--device", type=pathlib.Path, metavar="FILE",
                       help="device profile (safety limits) instead of the shipped one")
    validate.set_defaults(func=_cmd_validate)

    lst = sub.add_parser("list", help="list saved sessions and recent runs",
                         description="List the sessions in a folder with one-line summaries, "
                         "and the most recent runs.")
    lst.add_argument("--sessions", type=pathlib.Path, default=DEFAULT_SESSIONS)
    lst.add_argument("--runs", type=pathlib.Path, default=DEFAULT_RUNS)
    lst.add_argument("--runs-limit", type=_integer(0, 1000), default=10,
                     help="how many recent runs to show (default 10)")
    lst.set_defaults(func=_cmd_list)

    serve = sub.add_parser("serve", help="start the therapist dashboard",
                           description="Start the browser dashboard (viser). It binds "
                           "127.0.0.1 unless --host says otherwise and prints the link to "
                           "open, with an access token made for this launch: browsers and "
                           "clients without it, and pages of other sites, are refused.")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=_port, default=8080, help="port (default 8080)")
    serve.add_argument("--sessions", type=_folder, default=DEFAULT_SESSIONS)
    serve.add_argument("--runs", type=_folder, default=DEFAULT_RUNS)
    serve.add_argument("--device", type=pathlib.Path, metavar="FILE",
                       help="device profile (safety limits) instead of the shipped one")
    serve.add_argument("--token", metavar="TOKEN",
                       help="access token to use instead of a random one (16–256 letters, "
                       "digits, . _ ~ -); REHAB_APP_TOKEN in the environment does the same "
                       "without showing it to other users of the machine")
    serve.add_argument("--no-token", action="store_true",
                       help="no access token (only with a loopback --host: every program "
                       "on this machine may then drive the arm; other sites' pages are "
                       "still refused)")
    data_option(serve)
    serve.set_defaults(func=_cmd_serve)

    urdf = sub.add_parser("urdf", help="write the arm URDF of a subject",
                          description="Generate the exoskeleton + arm URDF of a subject.")
    urdf.add_argument("--height", type=float, default=1.69, help="height, m (1.40–2.10)")
    urdf.add_argument("--mass", type=float, default=73.0, help="body mass, kg (35–150)")
    urdf.add_argument("--sex", choices=("female", "male"), default="male")
    urdf.add_argument("--table", choices=("winter", "de_leva"), default="winter",
                      help="anthropometric table (default winter)")
    urdf.add_argument("--out", type=pathlib.Path, default=pathlib.Path("rehab_arm.urdf"))
    urdf.set_defaults(func=_cmd_urdf)

    report = sub.add_parser("report", help="write the HTML/PNG report of a run",
                            description="Write figures (position, velocity, torque, error) "
                            "and an HTML page with the metrics next to a recorded run.")
    report.add_argument("run_dir", type=pathlib.Path, metavar="RUN_DIR")
    report.set_defaults(func=_cmd_report)

    bench = sub.add_parser("bench", help="controller comparison and engine speed benchmarks",
                           description="Benchmarks: 'controllers' compares every controller "
                           "over protocols and a subject population; 'precision' measures "
                           "tracking with ideal and real sensors; 'speed' measures the "
                           "engine against reference implementations.")
    bench_sub = bench.add_subparsers(dest="bench", metavar="WHICH", required=True)
    controllers = bench_sub.add_parser("controllers", help="controller × protocol × subject sweep")
    controllers.add_argument("--subjects", type=_integer(1, 10_000), default=20)
    controllers.add_argument("--seed", type=_seed, default=0)
    controllers.add_argument("--duration", type=_positive_seconds,
                             help="seconds per run (default: each protocol's length)")
    controllers.add_argument("--sessions", type=pathlib.Path, default=DEFAULT_SESSIONS)
    controllers.add_argument("--workers", type=_integer(1, 256),
                             help="processes (default: all cores)")
    controllers.add_argument("--out", type=_folder, default=pathlib.Path("bench-out"))
    precision = bench_sub.add_parser(
        "precision", help="tracking precision: controllers × sensors × subjects, and a "
        "population with the realistic encoder")
    precision.add_argument("--population", type=_integer(0, 10_000), default=50,
                           help="subjects of the population part, × 4 conditions "
                           "(default 50; 0 skips it)")
    precision.add_argument("--population-duration", type=_positive_seconds, default=600.0,
                           help="seconds per population run (default 600)")
    precision.add_argument("--seed", type=_seed, default=0)
    precision.add_argument("--workers", type=_integer(1, 256),
                           help="processes (default: all cores)")
    precision.add_argument("--out", type=_folder, default=pathlib.Path("bench-out"))
    speed = bench_sub.add_parser("speed", help="engine cost per step and live-loop lag")
    speed.add_argument("--duration", type=_positive_seconds, default=60.0,
                       help="simulated seconds of the headless session (default 60)")
    speed.add_argument("--repeats", type=_integer(1, 100), default=3)
    speed.add_argument("--live-seconds", type=_positive_seconds, default=60.0,
                       help="wall seconds of each live-loop measurement (default 60)")
    speed.add_argument("--clients", type=_counts, default=(0, 1, 3),
                       help="comma-separated websocket client counts, 0–32 (default 0,1,3)")
    speed.add_argument("--browsers", type=_integer(0, 8), default=0,
                       help="also measure with this many headless Chromium tabs (default 0)")
    speed.add_argument("--population", type=_integer(1, 10_000), default=100,
                       help="subjects of the population sweep (default 100)")
    speed.add_argument("--warm-only", action="store_true",
                       help="skip the cold-cache measurements (they compile the kernels)")
    speed.add_argument("--out", type=_folder, default=pathlib.Path("bench-out"))
    bench.set_defaults(func=_cmd_bench)
    add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "device", None) is not None:
            from rehab_app.device import use

            use(args.device)
        return args.func(args)
    except InvalidInputError as exc:
        for line in exc.lines():
            print(f"rehab-app: error: {line}", file=sys.stderr)
        return EXIT_INVALID
    except FileExistsError as exc:
        print(f"rehab-app: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except RehabError as exc:
        print(f"rehab-app: error: {printable(str(exc))}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("rehab-app: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, the traceback on request
        if os.environ.get("REHAB_APP_DEBUG"):
            raise
        print(f"rehab-app: internal error: {type(exc).__name__}: {printable(str(exc))[:300]} "
              "(a bug: please report it with the command that caused it; "
              "REHAB_APP_DEBUG=1 shows the traceback)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
