"""The commands on sessions and runs: ``run``, ``sweep``, ``tune``, ``validate``, ``list``,
``urdf``, ``serve``, ``report`` and ``bench``."""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

from rehab_app.cli.options import EXIT_FAILED, EXIT_INVALID, EXIT_OK
from rehab_app.cli.patients import find_patient
from rehab_app.cli.signals import SIGNAL_REASONS, interrupts_deferred, signals_stop
from rehab_app.errors import ClinicBusyError, InvalidInputError
from rehab_app.metrics import DURATION_REACHED, row_ran_as_planned
from rehab_app.progress import TimeBar, progress_bar


def _session_with_overrides(args: argparse.Namespace):
    from rehab_app.controllers import default_config
    from rehab_app.human import condition_from_kind
    from rehab_app.session_files import load_session

    session = load_session(args.session)
    changes: dict[str, object] = {}
    if args.controller is not None:
        changes["controller"] = default_config(args.controller)
    if args.condition is not None:
        changes["condition"] = condition_from_kind(args.condition)
    if args.duration is not None:
        changes["duration_s"] = args.duration
    if args.seed is not None:
        changes["seed"] = args.seed
    return session.with_changes(**changes) if changes else session


def cmd_run(args: argparse.Namespace) -> int:
    with interrupts_deferred():
        from rehab_app.drives.runner import device_runner

        session = _session_with_overrides(args)
        clinic = None
        if args.patient is not None:
            session, clinic = _for_patient(session, args)
    with device_runner(session, runs_dir=None if args.no_record else args.out,
                       keep_samples=False) as runner:
        if runner.plant.realtime_critical:  # paced to the wall clock, as the live loop is
            from rehab_app.engine.child import request_realtime_scheduling

            runner.record_info["scheduling"] = request_realtime_scheduling()
        bar = None if args.quiet else TimeBar(session.run_duration_s)
        with signals_stop(runner) as received:
            try:
                result = runner.run(progress=bar)
            finally:
                if bar is not None:
                    bar.close()
    m = result.metrics
    rmse = _per_joint(m.joints, m.rmse_deg, ".3f", "°")
    steady = _per_joint(m.joints, m.rmse_steady_deg, ".4f", "°")
    first = _per_joint(m.joints, m.first_cycle_max_error_deg, ".3f", "°")
    peak = _per_joint(m.joints, m.peak_torque_nm, ".1f", " N·m")
    print(f"{session.name}: {result.status.value}"
          + (f" ({result.reason})" if result.reason else ""))
    print(f"  {m.duration_s:.1f} s simulated in {m.wall_time_s:.2f} s "
          f"({m.realtime_factor}× real time), controller {m.controller}")
    print(f"  RMSE {rmse} (steady state {steady}; first cycle's max error {first}); "
          f"peak torque {peak}")
    if result.run_dir is not None:
        print(f"  recorded in {result.run_dir}")
        if clinic is not None:
            try:
                indexed = clinic.index_run(result.run_dir)
            except ClinicBusyError:  # the run is recorded: only its index waits
                raise ClinicBusyError(
                    f"{session.patient}'s run is recorded in {result.run_dir} but not in "
                    f"their history: another program is writing to the clinic database "
                    f"{clinic.path}; add it later with rehab-app clinic reindex") from None
            print(f"  added to {session.patient}'s history in {clinic.data_dir}/"
                  if indexed is not None else
                  f"  not added to {session.patient}'s history: the run folder is unreadable")
        if args.report and not received:
            from rehab_app.report import write_report

            print(f"  report: {write_report(result.run_dir)}")
    if received:
        print(f"rehab-app: {SIGNAL_REASONS[received[0]]}", file=sys.stderr)
        return 128 + int(received[0])
    return EXIT_OK if result.ran_as_planned else EXIT_FAILED


def _per_joint(joints: tuple[str, ...], values: tuple[float | None, ...] | None, spec: str,
               unit: str) -> str:
    """``shoulder 1.234°, elbow 0.567°``; a joint without a number (not finite) shows "—"."""
    shown = values if values is not None else (None,) * len(joints)
    return ", ".join(f"{j} " + ("—" if v is None else f"{v:{spec}}{unit}")
                     for j, v in zip(joints, shown, strict=True))


def _for_patient(session, args: argparse.Namespace):
    """The session as run for ``--patient`` (refused if it leaves the measured range), and
    the clinic that will index the run."""
    from rehab_app.clinic import Clinic
    from rehab_app.patients import prepare

    if args.no_record:
        raise InvalidInputError.single("--patient", args.patient,
                                       "a patient's run is recorded in their history: "
                                       "drop --no-record (or --patient)")
    clinic = Clinic(args.data)
    return prepare(session, find_patient(clinic, args.patient, "--patient")), clinic


def cmd_sweep(args: argparse.Namespace) -> int:
    with interrupts_deferred():
        from rehab_app import sweeps
        from rehab_app.engine.sweep import MAX_BATCH, OUTCOME_COLUMNS, run_sweep
        from rehab_app.executors import executor
        from rehab_app.machine import machine
        from rehab_app.session_files import load_session

    bases = [load_session(path) for path in args.session]
    if args.patients is not None:
        codes = None if args.patients == ["all"] else args.patients
        subjects = sweeps.clinic_subjects(args.data, codes)
    else:
        subjects = sweeps.generated_subjects(args.subjects, args.seed)
    runs = sweeps.plan(bases, subjects, args.conditions, args.controllers, args.grid,
                       args.duration)
    columns = [*dict(runs[0].labels), *OUTCOME_COLUMNS]
    with executor(args.scheduler, args.workers) as (pool, workers, where):
        # The folder once the scheduler answers: a refused --scheduler leaves nothing.
        folder = sweeps.SweepFolder(args.out, columns, sweeps.plan_digest(runs), args.resume,
                                    plan=[dict(run.labels) for run in runs])
        for refused in folder.refused:
            print(f"rehab-app: {folder.csv_path}: {refused}", file=sys.stderr)
        todo = [run for run in runs if run.index not in folder.done]
        simulated = sum(run.duration_s for run in todo)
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
    for row in rows:  # a run stopped at the duration it was given ran as planned: say so
        status = row["status"]
        if status == "stopped" and row_ran_as_planned(row):
            status = f"stopped ({DURATION_REACHED})"
        statuses[status] = statuses.get(status, 0) + 1
    figure = sweeps.summary_figure(rows, args.grid, folder.out / "sweep.png")
    folder.write_info(**{**info, "finished": True, "statuses": statuses,
                         "simulated_s": round(simulated, 3), "wall_time_s": round(wall, 3),
                         "workers": workers, "machine": machine()})
    summary = ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
    print(f"{len(rows)} runs ({summary}); {len(todo)} run now, {simulated:.0f} s simulated "
          f"in {wall:.1f} s on {where}; wrote {folder.csv_path} and {figure.name}")
    return EXIT_OK


def cmd_tune(args: argparse.Namespace) -> int:
    with interrupts_deferred():
        from rehab_app import tuning
        from rehab_app.bench.common import markdown_table
        from rehab_app.clinic import Clinic
        from rehab_app.files import atomic_write_text, dumps_json, write_json
        from rehab_app.patients import prepare
        from rehab_app.session_files import load_session, session_to_json_data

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


def cmd_validate(args: argparse.Namespace) -> int:
    from rehab_app.session_files import load_session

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


def cmd_list(args: argparse.Namespace) -> int:
    from rehab_app.files import printable
    from rehab_app.run_folders import list_run_folders
    from rehab_app.session_files import list_sessions

    entries = list_sessions(args.sessions)
    print(f"Sessions in {args.sessions}/:" if entries else f"No sessions in {args.sessions}/")
    width = max((len(e.name) for e in entries), default=0)
    for entry in entries:
        if entry.session is not None:
            print(f"  {entry.name:<{width}}  {printable(entry.session.summary())}")
        else:
            print(f"  {entry.name:<{width}}  INVALID: {entry.error}")
    runs = list_run_folders(args.runs, limit=args.runs_limit)
    if runs:
        print(f"Recent runs in {args.runs}/:")
        for run in runs:
            if run.damaged:
                print(f"  {run.label}  damaged: {run.problem}")
                continue
            rmse = [v for v in run.metrics.rmse_deg or [] if v is not None]
            detail = f"RMSE {', '.join(f'{v:.2f}' for v in rmse)}°" if rmse else ""
            reason = run.metrics.fault_reason or run.metrics.stop_reason or ""
            print(f"  {run.label}  {run.status}  {detail}  {printable(reason)}".rstrip())
    return EXIT_OK


def cmd_urdf(args: argparse.Namespace) -> int:
    from rehab_app.arm import Arm
    from rehab_app.subject import Subject
    from rehab_app.validation import parse_model

    subject = parse_model(
        Subject,
        {"height_m": args.height, "mass_kg": args.mass, "sex": args.sex,
         "anthropometry": args.table},
        prefix="subject",
    )
    path = Arm(subject).write_urdf(args.out)
    print(f"wrote {path} ({subject.label()})")
    return EXIT_OK


def cmd_serve(args: argparse.Namespace) -> int:
    from rehab_app.dashboard import serve
    from rehab_app.dashboard.access import Access

    access = Access.from_options(args.host, token=args.token, no_token=args.no_token)
    serve(host=args.host, port=args.port, sessions_dir=args.sessions, runs_dir=args.runs,
          access=access, data_dir=args.data)
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from rehab_app.report import write_report

    print(f"wrote {write_report(args.run_dir)}")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    if args.bench == "controllers":
        from rehab_app.bench.controllers import ControllersParams, bench_controllers

        return bench_controllers(ControllersParams.from_args(args))
    if args.bench == "precision":
        from rehab_app.bench.precision import PrecisionParams, bench_precision

        return bench_precision(PrecisionParams.from_args(args))
    from rehab_app.bench.speed import SpeedParams, bench_speed

    return bench_speed(SpeedParams.from_args(args))


CANOPEN_SIM_DEVICE = pathlib.Path(__file__).resolve().parents[2] / "urdf" / \
    "canopen-sim.device.json"
PAPER_SESSION = pathlib.Path(__file__).resolve().parents[2] / "sessions" / \
    "paper-reproduction.json"


def cmd_drive_sim(args: argparse.Namespace) -> int:
    from rehab_app.device import current
    from rehab_app.drives.config import CanopenPlant
    from rehab_app.drives.drive_sim import serve
    from rehab_app.session_files import load_session

    plant = current().plant
    if not isinstance(plant, CanopenPlant):
        raise InvalidInputError.single("--device", str(args.device), "a device profile whose "
                                       "plant.kind is canopen (urdf/canopen-sim.device.json)")
    session = load_session(args.session)
    return serve(plant, session, host_hub=not args.join,
                 announce=lambda line: print(line, flush=True))
