"""``rehab-app``: the command line.

Every error a user can cause is one line on stderr and exit code 2 (invalid input) or 1
(anything else that went wrong); a traceback is a bug.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from collections.abc import Sequence

from rehab_app.errors import InvalidInputError, RehabError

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


def _choice(names: Sequence[str], what: str):
    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {text!r}; choose one of: {', '.join(names)}"
            )
        return text

    return parse


# -- commands --------------------------------------------------------------------------------


def _cmd_run(args: argparse.Namespace) -> int:
    from rehab_app.controllers import default_config
    from rehab_app.human import condition_from_kind
    from rehab_app.protocols import load_session
    from rehab_app.session import SessionRunner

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
    if changes:
        session = session.with_changes(**changes)

    runner = SessionRunner(session, runs_dir=None if args.no_record else args.out,
                           keep_samples=False)
    bar = None if args.quiet else _ProgressBar(sys.stderr)
    result = runner.run(progress=bar)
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
        if args.report:
            from rehab_app.report import write_report

            print(f"  report: {write_report(result.run_dir)}")
    return EXIT_OK if result.status.value == "completed" else EXIT_FAILED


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
    from rehab_app.protocols import list_sessions
    from rehab_app.recording import list_runs

    entries = list_sessions(args.sessions)
    print(f"Sessions in {args.sessions}/:" if entries else f"No sessions in {args.sessions}/")
    width = max((len(e.name) for e in entries), default=0)
    for entry in entries:
        if entry.session is not None:
            print(f"  {entry.name:<{width}}  {entry.session.summary()}")
        else:
            print(f"  {entry.name:<{width}}  INVALID: {entry.error}")
    runs = list_runs(args.runs, limit=args.runs_limit)
    if runs:
        print(f"Recent runs in {args.runs}/:")
        for run in runs:
            rmse = run.metrics.get("rmse_deg")
            detail = f"RMSE {', '.join(f'{v:.2f}' for v in rmse)}°" if rmse else ""
            reason = run.metrics.get("fault_reason") or run.metrics.get("stop_reason") or ""
            print(f"  {run.path.name}  {run.status}  {detail}  {reason}".rstrip())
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

    serve(host=args.host, port=args.port, sessions_dir=args.sessions, runs_dir=args.runs)
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from rehab_app.report import write_report

    print(f"wrote {write_report(args.run_dir)}")
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from rehab_app import bench

    return bench.main(args)


# -- parser ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from rehab_app import __version__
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
    run.add_argument("--out", type=pathlib.Path, default=DEFAULT_RUNS,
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
    run.set_defaults(func=_cmd_run)

    validate = sub.add_parser("validate", help="check session files",
                              description="Validate session files; exit code 2 if any is "
                              "invalid, with one line per problem.")
    validate.add_argument("files", nargs="+", type=pathlib.Path, metavar="FILE")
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
                           "127.0.0.1 unless --host says otherwise; there is no "
                           "authentication, so only expose it on a trusted network.")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=_port, default=8080, help="port (default 8080)")
    serve.add_argument("--sessions", type=pathlib.Path, default=DEFAULT_SESSIONS)
    serve.add_argument("--runs", type=pathlib.Path, default=DEFAULT_RUNS)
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
                           "over protocols and a subject population; 'speed' measures the "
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
    controllers.add_argument("--out", type=pathlib.Path, default=pathlib.Path("bench-out"))
    speed = bench_sub.add_parser("speed", help="engine cost per step and live-loop lag")
    speed.add_argument("--duration", type=_positive_seconds, default=60.0,
                       help="simulated seconds of the headless session (default 60)")
    speed.add_argument("--repeats", type=_integer(1, 100), default=3)
    speed.add_argument("--live-seconds", type=_positive_seconds, default=60.0,
                       help="wall seconds of each live-loop measurement (default 60)")
    speed.add_argument("--clients", default="0,1,3",
                       help="comma-separated websocket client counts (default 0,1,3)")
    speed.add_argument("--out", type=pathlib.Path, default=pathlib.Path("bench-out"))
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InvalidInputError as exc:
        for line in exc.lines():
            print(f"rehab-app: error: {line}", file=sys.stderr)
        return EXIT_INVALID
    except FileExistsError as exc:
        print(f"rehab-app: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except RehabError as exc:
        print(f"rehab-app: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("rehab-app: interrupted", file=sys.stderr)
        return 130


class _ProgressBar:
    """A one-line progress bar on a terminal (plain lines every 10 % otherwise).

    Shown only once a run has taken more than :attr:`DELAY_S` of wall time, so short runs
    print nothing.
    """

    DELAY_S = 2.0
    WIDTH = 30

    def __init__(self, stream) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.shown = False
        self.last_decile = -1

    def __call__(self, t_s: float, total_s: float) -> None:
        elapsed = time.perf_counter() - self.t0
        if elapsed < self.DELAY_S:
            return
        fraction = min(t_s / total_s, 1.0) if total_s > 0 else 1.0
        speed = t_s / elapsed if elapsed > 0 else 0.0
        filled = int(fraction * self.WIDTH)
        text = (f"[{'#' * filled}{'.' * (self.WIDTH - filled)}] {fraction:4.0%} "
                f"{t_s:7.1f}/{total_s:.1f} s ({speed:.1f}× real time)")
        if self.tty:
            self.stream.write("\r" + text)
        elif int(fraction * 10) != self.last_decile:
            self.last_decile = int(fraction * 10)
            self.stream.write(text + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()


if __name__ == "__main__":
    sys.exit(main())
