"""The command line's grammar: every command, its options and their types."""

from __future__ import annotations

import argparse
import pathlib

from rehab_app.cli import commands, options, patients
from rehab_app.cli.options import DEFAULT_RUNS, DEFAULT_SESSIONS


def build_parser() -> argparse.ArgumentParser:
    from rehab_app.controllers import CONTROLLER_NAMES
    from rehab_app.human import CONDITION_KINDS
    from rehab_app.version import VERSION

    parser = argparse.ArgumentParser(
        prog="rehab-app",
        description="Upper-limb rehabilitation sessions with a simulated exoskeleton "
        "and the AITSMC controller.",
    )
    parser.add_argument("--version", action="version", version=f"rehab_app {VERSION}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="run a session headless and record it",
                         description="Run a session file headless (faster than real time) "
                         "and record it in a run folder.")
    run.add_argument("session", type=pathlib.Path, help="session file (JSON)")
    run.add_argument("--out", type=options.folder, default=DEFAULT_RUNS,
                     help="folder for run folders (default: runs/)")
    run.add_argument("--controller", type=options.choice(CONTROLLER_NAMES, "controller"),
                     help="use this controller with its default gains: "
                     + ", ".join(CONTROLLER_NAMES))
    run.add_argument("--condition", type=options.choice(CONDITION_KINDS, "condition"),
                     help="patient condition: " + ", ".join(CONDITION_KINDS))
    run.add_argument("--duration", type=options.positive_seconds,
                     help="run this many seconds instead of the protocol's length")
    run.add_argument("--seed", type=options.seed, help="seed of sensor noise and patient behaviour")
    run.add_argument("--no-record", action="store_true", help="do not write a run folder")
    run.add_argument("--report", action="store_true",
                     help="also write the HTML/PNG report into the run folder")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    device_option(run)
    run.add_argument("--patient", metavar="CODE",
                     help="run for this patient: their body and measured range of motion "
                     "(refused if the protocol leaves it), added to their history")
    data_option(run)
    run.set_defaults(func=commands.cmd_run)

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
    sweep.add_argument("--subjects", type=options.integer(1, 100_000), default=20,
                       help="generated subjects (default 20)")
    sweep.add_argument("--patients", type=options.patient_codes, metavar="CODES",
                       help="the clinic's patients instead: comma-separated codes, or all")
    data_option(sweep)
    sweep.add_argument("--seed", type=options.seed, default=0, help="seed of the population")
    sweep.add_argument("--conditions", type=options.names(CONDITION_KINDS, "condition"),
                       help="comma-separated patient conditions (default: the session's): "
                       + ",".join(CONDITION_KINDS))
    sweep.add_argument("--controllers", type=options.names(CONTROLLER_NAMES, "controller"),
                       help="comma-separated controllers (default: the session's): "
                       + ",".join(CONTROLLER_NAMES))
    sweep.add_argument("--grid", type=options.grid, action="append", default=[],
                       metavar="GAIN=FROM:TO:COUNT|V1,V2,…",
                       help="sweep a controller gain (repeat for more: every combination)")
    sweep.add_argument("--duration", type=options.positive_seconds,
                       help="seconds per run instead of the protocol's length")
    sweep.add_argument("--workers", type=options.integer(1, 256),
                       help="processes (default: all cores)")
    sweep.add_argument("--scheduler", metavar="tcp://HOST:PORT|local:N",
                       help="run on a Dask cluster (pip install -e '.[cluster]'): a "
                       "scheduler's address, or local:N for N worker processes here")
    sweep.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out (the same arguments): run only the "
                       "runs not in its sweep.csv")
    sweep.add_argument("--out", type=options.folder, required=True, help="output folder")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    device_option(sweep)
    sweep.set_defaults(func=commands.cmd_sweep, controller=None, condition=None)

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
    tune.add_argument("--budget", type=options.integer(4, 4096), default=64,
                      help="candidates in all, the current gains included (default 64)")
    tune.add_argument("--duration", type=options.positive_seconds, default=20.0,
                      help="seconds of the protocol per candidate (default 20)")
    tune.add_argument("--seed", type=options.seed, default=0, help="seed of the search")
    tune.add_argument("--top", type=options.integer(1, 4096), default=10,
                      help="candidates shown (default 10)")
    tune.add_argument("--workers", type=options.integer(1, 256),
                       help="processes (default: all cores)")
    tune.add_argument("--save", type=pathlib.Path, metavar="FILE",
                      help="also write the session with the best gains to this new file")
    tune.add_argument("--out", type=options.folder, default=pathlib.Path("tune-out"),
                      help="folder for tune.json and tune.png (default tune-out)")
    tune.add_argument("--quiet", action="store_true", help="no progress bar")
    device_option(tune)
    tune.set_defaults(func=commands.cmd_tune)

    validate = sub.add_parser("validate", help="check session files",
                              description="Validate session files; exit code 2 if any is "
                              "invalid, with one line per problem.")
    validate.add_argument("files", nargs="+", type=pathlib.Path, metavar="FILE")
    device_option(validate)
    validate.set_defaults(func=commands.cmd_validate)

    lst = sub.add_parser("list", help="list saved sessions and recent runs",
                         description="List the sessions in a folder with one-line summaries, "
                         "and the most recent runs.")
    lst.add_argument("--sessions", type=pathlib.Path, default=DEFAULT_SESSIONS)
    lst.add_argument("--runs", type=pathlib.Path, default=DEFAULT_RUNS)
    lst.add_argument("--runs-limit", type=options.integer(0, 1000), default=10,
                     help="how many recent runs to show (default 10)")
    lst.set_defaults(func=commands.cmd_list)

    serve = sub.add_parser("serve", help="start the therapist dashboard",
                           description="Start the browser dashboard (viser). It binds "
                           "127.0.0.1 unless --host says otherwise and prints the link to "
                           "open, with an access token made for this launch: browsers and "
                           "clients without it, and pages of other sites, are refused.")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=options.port, default=8080, help="port (default 8080)")
    serve.add_argument("--sessions", type=options.folder, default=DEFAULT_SESSIONS)
    serve.add_argument("--runs", type=options.folder, default=DEFAULT_RUNS)
    device_option(serve)
    serve.add_argument("--token", metavar="TOKEN",
                       help="access token to use instead of a random one (16–256 letters, "
                       "digits, . _ ~ -, hard to guess: at least 128 bits, e.g. 40 random "
                       "letters and digits); REHAB_APP_TOKEN in the environment does the same "
                       "without showing it to other users of the machine")
    serve.add_argument("--no-token", action="store_true",
                       help="no access token (only with a loopback --host: every program "
                       "on this machine may then drive the arm; other sites' pages are "
                       "still refused)")
    data_option(serve)
    serve.set_defaults(func=commands.cmd_serve)

    urdf = sub.add_parser("urdf", help="write the arm URDF of a subject",
                          description="Generate the exoskeleton + arm URDF of a subject.")
    urdf.add_argument("--height", type=options.number("m"), default=1.69, help="height, m (1.40–2.10)")
    urdf.add_argument("--mass", type=options.number("kg"), default=73.0, help="body mass, kg (35–150)")
    urdf.add_argument("--sex", choices=("female", "male"), default="male")
    urdf.add_argument("--table", choices=("winter", "de_leva"), default="winter",
                      help="anthropometric table (default winter)")
    urdf.add_argument("--out", type=pathlib.Path, default=pathlib.Path("rehab_arm.urdf"))
    urdf.set_defaults(func=commands.cmd_urdf)

    report = sub.add_parser("report", help="write the HTML/PNG report of a run",
                            description="Write figures (position, velocity, torque, error) "
                            "and an HTML page with the metrics next to a recorded run.")
    report.add_argument("run_dir", type=pathlib.Path, metavar="RUN_DIR")
    report.set_defaults(func=commands.cmd_report)

    bench = sub.add_parser("bench", help="controller comparison and engine speed benchmarks",
                           description="Benchmarks: 'controllers' compares every controller "
                           "over protocols and a subject population; 'precision' measures "
                           "tracking with ideal and real sensors; 'speed' measures the "
                           "engine against reference implementations.")
    bench_sub = bench.add_subparsers(dest="bench", metavar="WHICH", required=True)
    controllers = bench_sub.add_parser("controllers", help="controller × protocol × subject sweep")
    controllers.add_argument("--subjects", type=options.integer(1, 10_000), default=20)
    controllers.add_argument("--seed", type=options.seed, default=0)
    controllers.add_argument("--duration", type=options.positive_seconds,
                             help="seconds per run (default: each protocol's length)")
    controllers.add_argument("--sessions", type=pathlib.Path, default=DEFAULT_SESSIONS)
    controllers.add_argument("--workers", type=options.integer(1, 256),
                             help="processes (default: all cores)")
    controllers.add_argument("--out", type=options.folder, default=pathlib.Path("bench-out"))
    precision = bench_sub.add_parser(
        "precision", help="tracking precision: controllers × sensors × subjects, and a "
        "population with the realistic encoder")
    precision.add_argument("--population", type=options.integer(0, 10_000), default=50,
                           help="subjects of the population part, × 4 conditions "
                           "(default 50; 0 skips it)")
    precision.add_argument("--population-duration", type=options.positive_seconds, default=600.0,
                           help="seconds per population run (default 600)")
    precision.add_argument("--seed", type=options.seed, default=0)
    precision.add_argument("--workers", type=options.integer(1, 256),
                           help="processes (default: all cores)")
    precision.add_argument("--out", type=options.folder, default=pathlib.Path("bench-out"))
    speed = bench_sub.add_parser("speed", help="engine cost per step and live-loop lag")
    speed.add_argument("--duration", type=options.positive_seconds, default=60.0,
                       help="simulated seconds of the headless session (default 60)")
    speed.add_argument("--repeats", type=options.integer(1, 100), default=3)
    speed.add_argument("--live-seconds", type=options.positive_seconds, default=60.0,
                       help="wall seconds of each live-loop measurement (default 60)")
    speed.add_argument("--clients", type=options.counts, default=(0, 1, 3),
                       help="comma-separated websocket client counts, 0–32 (default 0,1,3)")
    speed.add_argument("--browsers", type=options.integer(0, 8), default=0,
                       help="also measure with this many headless Chromium tabs (default 0)")
    speed.add_argument("--population", type=options.integer(1, 10_000), default=100,
                       help="subjects of the population sweep (default 100)")
    speed.add_argument("--warm-only", action="store_true",
                       help="skip the cold-cache measurements (they compile the kernels)")
    speed.add_argument("--out", type=options.folder, default=pathlib.Path("bench-out"))
    bench.set_defaults(func=commands.cmd_bench)

    drives = sub.add_parser("drive-sim", help="simulated CiA 402 drives on this machine's CAN bus",
                            description="Serve one simulated CiA 402 servo drive per joint "
                            "over CANopen, moving the simulated arm, on the CAN hub of the "
                            "device profile's plant.bus (loopback only); until Ctrl-C.")
    drives.add_argument("--device", type=pathlib.Path, metavar="FILE",
                        default=commands.CANOPEN_SIM_DEVICE,
                        help="device profile with a canopen plant (default: "
                        "urdf/canopen-sim.device.json)")
    drives.add_argument("--session", type=pathlib.Path, metavar="FILE",
                        default=commands.PAPER_SESSION,
                        help="the session whose arm and patient are simulated "
                        "(default: sessions/paper-reproduction.json)")
    drives.add_argument("--join", action="store_true",
                        help="join a CAN hub already serving the port instead of serving it")
    drives.set_defaults(func=commands.cmd_drive_sim)
    add_patient_parsers(sub)
    return parser





def device_option(parser: argparse.ArgumentParser) -> None:
    """``--device FILE``: another device profile than the shipped one."""
    parser.add_argument("--device", type=pathlib.Path, metavar="FILE",
                        help="device profile (safety limits) instead of the shipped one")


def data_option(parser: argparse.ArgumentParser) -> None:
    """``--data DIR``: the clinic's data folder."""
    from rehab_app.clinic import DEFAULT_DATA_DIR

    parser.add_argument("--data", type=options.folder, default=DEFAULT_DATA_DIR, metavar="DIR",
                        help="the clinic's data folder: database and patient records "
                        f"(default: {DEFAULT_DATA_DIR}/, created on first use)")


def _record_options(parser: argparse.ArgumentParser, adding: bool) -> None:
    from rehab_app.patients import SEXES, SIDES
    from rehab_app.subject import (
        FOREARM_RANGE_M,
        HEIGHT_RANGE_M,
        MASS_RANGE_KG,
        UPPER_ARM_RANGE_M,
    )

    parser.add_argument("--height", type=options.bounded(*HEIGHT_RANGE_M, "m"), required=adding,
                        help=f"height, m ({HEIGHT_RANGE_M[0]:.2f}–{HEIGHT_RANGE_M[1]:.2f})")
    parser.add_argument("--mass", type=options.bounded(*MASS_RANGE_KG, "kg", 0), required=adding,
                        help=f"body mass, kg ({MASS_RANGE_KG[0]:g}–{MASS_RANGE_KG[1]:g})")
    parser.add_argument("--sex", type=options.choice(SEXES, "sex"), required=adding,
                        help=", ".join(SEXES))
    parser.add_argument("--side", type=options.choice(SIDES, "side"),
                        help="affected side: " + ", ".join(SIDES)
                        + (" (default right)" if adding else ""))
    parser.add_argument("--rom", type=options.rom, action="append", metavar="JOINT=FROM:TO",
                        help="measured passive range of motion in degrees, e.g. "
                        "shoulder=0:120 (once per joint; "
                        + ("" if adding else "a new measurement; ")
                        + "within the joint limits: shoulder -30:150, elbow -5:145)")
    parser.add_argument("--rom-date", type=options.day, metavar="YYYY-MM-DD",
                        help="when --rom was measured (default today)")
    parser.add_argument("--margin", type=options.bounded(0.0, 30.0, "°", 0),
                        help="protocols stay this far inside the measured range, ° (0–30"
                        + ("; default 5)" if adding else ")"))
    parser.add_argument("--name", type=options.text("--name", 120),
                        help="display name (optional; the code is what identifies)")
    parser.add_argument("--birth-year", type=options.birth_year, metavar="YEAR")
    parser.add_argument("--diagnosis", type=options.text("--diagnosis", 200))
    parser.add_argument("--notes", type=options.text("--notes", 5000))
    parser.add_argument("--upper-arm", type=options.bounded(*UPPER_ARM_RANGE_M, "m"), metavar="M",
                        help="measured upper-arm length, m (overrides the anthropometric "
                        f"table; {UPPER_ARM_RANGE_M[0]:.2f}–{UPPER_ARM_RANGE_M[1]:.2f})")
    parser.add_argument("--forearm", type=options.bounded(*FOREARM_RANGE_M, "m"), metavar="M",
                        help="measured forearm length, m (overrides the anthropometric "
                        f"table; {FOREARM_RANGE_M[0]:.2f}–{FOREARM_RANGE_M[1]:.2f})")


def add_patient_parsers(sub: argparse._SubParsersAction) -> None:
    """The ``patient`` and ``clinic`` commands, added to ``rehab-app``'s subcommands."""

    patient = sub.add_parser("patient", help="patients' records and history",
                             description="Add, list, show and edit patients' records (a "
                             "pseudonymous code, body, measured range of motion), and "
                             "write a patient's progress report.")
    patient_sub = patient.add_subparsers(dest="patient_command", metavar="ACTION",
                                         required=True)

    add = patient_sub.add_parser("add", help="add a patient (prints the code)",
                                 description="Add a patient; without --code the next free "
                                 "code (P-0001, P-0002…) is given. Prints the code.")
    add.add_argument("--code", type=options.patient_code, help="pseudonymous code, e.g. P-0001 "
                     "(default: the next free one)")
    _record_options(add, adding=True)
    data_option(add)
    add.set_defaults(func=patients.cmd_patient_add)

    lst = patient_sub.add_parser("list", help="list the patients",
                                 description="The patients: code, name, body, side, how "
                                 "many sessions and the last one's date.")
    lst.add_argument("--search", type=options.text("--search", 200), metavar="TEXT",
                     help="only those whose code, name or diagnosis contains TEXT")
    data_option(lst)
    lst.set_defaults(func=patients.cmd_patient_list)

    show = patient_sub.add_parser("show", help="a patient's record and history",
                                  description="A patient's record, measured ranges of "
                                  "motion and the history of sessions.")
    show.add_argument("code", metavar="CODE")
    data_option(show)
    show.set_defaults(func=patients.cmd_patient_show)

    edit = patient_sub.add_parser("edit", help="change a patient's record",
                                  description="Change some fields of a patient's record: "
                                  "only the options given change; --rom records a new "
                                  "measurement (the earlier ones stay in the history).")
    edit.add_argument("code", metavar="CODE")
    _record_options(edit, adding=False)
    data_option(edit)
    edit.set_defaults(func=patients.cmd_patient_edit)

    report = patient_sub.add_parser("report", help="write a patient's progress report",
                                    description="Write the progress report of a patient "
                                    "over their sessions into a folder.")
    report.add_argument("code", metavar="CODE")
    report.add_argument("--out", type=options.folder, required=True, metavar="DIR",
                        help="folder for the report")
    data_option(report)
    report.set_defaults(func=patients.cmd_patient_report)

    clinic = sub.add_parser("clinic", help="the clinic's database: rebuild, demo data",
                            description="The clinic's database: rebuild it from the files, "
                            "or add invented demo patients.")
    clinic_sub = clinic.add_subparsers(dest="clinic_command", metavar="ACTION",
                                       required=True)
    reindex = clinic_sub.add_parser("reindex", help="rebuild the database from the files",
                                    description="Rebuild the database from the patient "
                                    "records in DATA/patients/ and the run folders.")
    reindex.add_argument("--runs", type=options.folder, action="append", metavar="DIR",
                         help="folder of run folders (repeatable; default: runs/)")
    data_option(reindex)
    reindex.set_defaults(func=patients.cmd_clinic_reindex)
    demo = clinic_sub.add_parser("demo", help="add invented demo patients",
                                 description="Add invented, clearly fictitious patients "
                                 "(\"Demo patient 1\"…) to try the software with.")
    demo.add_argument("--patients", type=options.integer(1, 100), default=3,
                      help="how many (1–100, default 3)")
    data_option(demo)
    demo.set_defaults(func=patients.cmd_clinic_demo)
