"""``rehab-app patient …`` and ``rehab-app clinic …``: the clinic's records on the command line.

Every option is checked where it is parsed (one line naming the option, the value and what
is allowed; exit 2); what only the whole record can tell (free text, the birth year) is
checked by :class:`rehab_app.patients.Patient`, its fields named by their options. The
database (:class:`rehab_app.clinic.Clinic`, in ``--data``, default ``clinic/``) writes
each change in one transaction: a refused command leaves nothing behind.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import pathlib
import re
from collections.abc import Sequence
from typing import Any

from rehab_app.errors import InvalidInputError

OPTION_OF_FIELD = {
    "code": "--code", "display_name": "--name", "birth_year": "--birth-year", "sex": "--sex",
    "height_m": "--height", "mass_kg": "--mass", "affected_side": "--side",
    "diagnosis": "--diagnosis", "notes": "--notes", "upper_arm_length_m": "--upper-arm",
    "forearm_length_m": "--forearm", "rom_shoulder": "--rom shoulder",
    "rom_elbow": "--rom elbow", "rom_margin_deg": "--margin",
}
"""The option that sets each field of a patient's record (messages name the option)."""


# -- the record from the options --------------------------------------------------------------


def _changes(args: argparse.Namespace) -> dict[str, Any]:
    """The record's fields the options give (only those given)."""
    values = {
        "display_name": args.name, "birth_year": args.birth_year, "sex": args.sex,
        "height_m": args.height, "mass_kg": args.mass, "affected_side": args.side,
        "diagnosis": args.diagnosis, "notes": args.notes,
        "upper_arm_length_m": args.upper_arm, "forearm_length_m": args.forearm,
        "rom_margin_deg": args.margin,
    }
    changes = {key: value for key, value in values.items() if value is not None}
    roms = args.rom or []
    if args.rom_date is not None and not roms:
        raise InvalidInputError.single("--rom-date", args.rom_date,
                                       "is the date of a --rom measurement: give --rom too")
    day = args.rom_date or _dt.date.today().isoformat()
    seen: set[str] = set()
    for joint, lo, hi in roms:
        if joint in seen:
            raise InvalidInputError.single("--rom", joint,
                                           "is given twice: one measurement per joint")
        seen.add(joint)
        changes[f"rom_{joint}"] = {"from_deg": lo, "to_deg": hi, "measured_on": day}
    return changes


def _named_by_options(exc: InvalidInputError) -> InvalidInputError:
    """The same problems, each field named by the option that sets it."""
    problems = []
    for p in exc.problems:
        head = p.field.partition(".")[0]
        option = OPTION_OF_FIELD.get(head)
        field = f"{option} ({p.field})" if option else p.field
        problems.append(p.at(field))
    return InvalidInputError(problems, source=exc.source)


def _clinic(args: argparse.Namespace):
    from rehab_app.clinic import Clinic

    return Clinic(args.data)


def find_patient(clinic, code: str, field: str = "patient"):
    """The patient ``code`` of ``clinic``; unknown: the message says so and points to
    ``rehab-app patient list`` (or says there are no patients yet)."""
    from rehab_app.errors import UnknownNameError, UnknownPatientError
    from rehab_app.files import display_name
    from rehab_app.patients import CODE_RE, CODE_RULE

    if not CODE_RE.fullmatch(code):  # also text that is not UTF-8 (kept as surrogates)
        raise InvalidInputError.single(field, display_name(code), CODE_RULE)
    try:
        return clinic.patient(code)
    except UnknownNameError:
        if clinic.patients():
            raise UnknownPatientError(field, code) from None
        raise InvalidInputError.single(
            field, code, f"is not a patient: {clinic.data_dir}/ has none yet (add one with "
            "rehab-app patient add, or rehab-app clinic demo)") from None


# -- commands ---------------------------------------------------------------------------------


def cmd_patient_add(args: argparse.Namespace) -> int:
    clinic = _clinic(args)
    data = _changes(args)
    if args.code is not None:
        data["code"] = args.code
    try:
        patient = clinic.add_patient(data)
    except InvalidInputError as exc:
        raise _named_by_options(exc) from None
    print(patient.code)
    return 0


def cmd_patient_edit(args: argparse.Namespace) -> int:
    clinic = _clinic(args)
    find_patient(clinic, args.code, "CODE")
    changes = _changes(args)
    if not changes:
        raise InvalidInputError.single(
            "patient edit", args.code,
            "nothing to change: give at least one option (see rehab-app patient edit --help)")
    try:
        patient = clinic.update_patient(args.code, changes)
    except InvalidInputError as exc:
        raise _named_by_options(exc) from None
    print(f"{patient.label}: changed {', '.join(OPTION_OF_FIELD[k] for k in changes)}")
    return 0


def cmd_patient_list(args: argparse.Namespace) -> int:
    from rehab_app.files import printable

    clinic = _clinic(args)
    patients = clinic.patients(args.search or "")
    if not patients:
        print(f"No patients{' matching ' + repr(args.search) if args.search else ''} in "
              f"{clinic.data_dir}/")
        return 0
    rows = []
    for p in patients:
        history = clinic.history(p.code)
        rows.append([p.code, printable(p.display_name) or "—", p.sex, f"{p.height_m:.2f} m",
                     f"{p.mass_kg:g} kg", p.affected_side, str(len(history)),
                     history[-1].day if history else "—"])
    _print_table(["Code", "Name", "Sex", "Height", "Mass", "Side", "Sessions",
                  "Last session"], rows)
    return 0


def cmd_patient_show(args: argparse.Namespace) -> int:
    from rehab_app.exoskeleton import JOINT_NAMES
    from rehab_app.files import printable

    clinic = _clinic(args)
    patient = find_patient(clinic, args.code, "CODE")
    print(printable(patient.label))
    print(f"  {printable(patient.summary())}")
    segments = [f"{name} {value:.3f} m" for name, value in
                (("upper arm", patient.upper_arm_length_m),
                 ("forearm", patient.forearm_length_m)) if value is not None]
    print("  segments: " + (", ".join(segments) + " (measured)" if segments
                            else "from the anthropometric table"))
    allowed = []
    for joint in JOINT_NAMES:
        span = patient.allowed_deg(joint)
        allowed.append(f"{joint} " + ("device limits" if span is None
                                      else f"[{span[0]:g}, {span[1]:g}]°"))
    print(f"  protocols may reach: {', '.join(allowed)} (margin {patient.rom_margin_deg:g}°)")
    if patient.notes:
        print("  notes: " + "\n         ".join(printable(line)
                                              for line in patient.notes.splitlines()))
    measured = clinic.rom_history(patient.code)
    print("Measured range of motion:" if measured else "Measured range of motion: none")
    for day, joint, lo, hi in measured:
        print(f"  {day}  {joint:<8}  {lo:g}–{hi:g}°")
    history = clinic.history(patient.code)
    if not history:
        print("History: no sessions yet")
        return 0
    print(f"History ({len(history)} session{'s' if len(history) != 1 else ''}):")
    rows: list[list[str] | str] = []  # a text: a note under its run
    for run in history:
        status = run.status + (f" ({printable(run.reason)})" if run.reason else "")
        for k, j in enumerate(run.joints):
            first = k == 0
            planned = "held" if j.repetitions_planned is None else \
                f"{_cell(j.repetitions)}/{j.repetitions_planned}"
            lo, hi = j.range_deg
            reached = "—" if lo is None or hi is None else f"{lo:.1f}–{hi:.1f}"
            rows.append([
                run.started_at[:16].replace("T", " ") if first else "",
                printable(run.session_name) if first else "",
                status if first else "", str(run.emergency_stops) if first else "",
                j.joint, _joint_protocol(run.protocol, j.joint), planned, reached,
                _cell(j.rmse_deg, ".2f"), _cell(j.resistance_nm, ".2f"),
            ])
        if run.note:
            rows.append(f"note: {printable(run.note)}")
    _print_table(["Date", "Session", "Status", "E-stops", "Joint", "Protocol", "Reps",
                  "Range °", "RMSE °", "Resistance N·m"], rows)
    return 0


def cmd_patient_report(args: argparse.Namespace) -> int:
    from rehab_app.progress_report import write_progress_report

    clinic = _clinic(args)
    find_patient(clinic, args.code, "CODE")
    print(f"wrote {write_progress_report(clinic, args.code, args.out)}")
    return 0


def cmd_clinic_reindex(args: argparse.Namespace) -> int:
    """Exit 1 if any file or folder was skipped (each said on its own line)."""
    import sys

    from rehab_app.cli.options import EXIT_FAILED, EXIT_OK

    clinic = _clinic(args)
    runs_dirs = args.runs or [pathlib.Path("runs")]
    done = clinic.reindex(runs_dirs)
    print(f"indexed {done.patients} patient{'s' if done.patients != 1 else ''} from "
          f"{clinic.patients_dir}/ and {done.runs} run{'s' if done.runs != 1 else ''} from "
          + ", ".join(f"{d}/" for d in runs_dirs))
    for skipped in done.skipped:
        print(f"rehab-app: {skipped}", file=sys.stderr)
    if done.skipped:
        print(f"rehab-app: {len(done.skipped)} skipped: check "
              f"{'it' if len(done.skipped) == 1 else 'them'}, then reindex again",
              file=sys.stderr)
    return EXIT_FAILED if done.skipped else EXIT_OK


DEMO_PROFILES: tuple[dict[str, Any], ...] = (
    {"sex": "female", "height_m": 1.62, "mass_kg": 61.0, "affected_side": "left",
     "birth_year": 1948, "diagnosis": "stroke, left hemiparesis (demo)",
     "rom": {"shoulder": (0.0, 110.0), "elbow": (10.0, 120.0)}},
    {"sex": "male", "height_m": 1.78, "mass_kg": 84.0, "affected_side": "right",
     "birth_year": 1956, "diagnosis": "stroke, right hemiparesis (demo)",
     "rom": {"shoulder": (-10.0, 130.0), "elbow": (5.0, 135.0)}},
    {"sex": "female", "height_m": 1.70, "mass_kg": 66.0, "affected_side": "right",
     "birth_year": 1979, "diagnosis": "elbow stiffness after a radial head fracture (demo)",
     "rom": {"shoulder": (-20.0, 150.0), "elbow": (25.0, 105.0)}},
    {"sex": "male", "height_m": 1.85, "mass_kg": 92.0, "affected_side": "both",
     "birth_year": 1990, "diagnosis": "incomplete spinal cord injury, C6 (demo)",
     "rom": {"shoulder": (0.0, 120.0), "elbow": (0.0, 140.0)}},
    {"sex": "female", "height_m": 1.55, "mass_kg": 52.0, "affected_side": "left",
     "birth_year": 1963, "diagnosis": "multiple sclerosis, left arm spasticity (demo)",
     "rom": {"shoulder": (5.0, 100.0), "elbow": (15.0, 125.0)}},
    {"sex": "male", "height_m": 1.68, "mass_kg": 77.0, "affected_side": "right",
     "birth_year": 1944, "diagnosis": "frozen shoulder, right (demo)",
     "rom": {"shoulder": (0.0, 80.0), "elbow": (0.0, 145.0)}},
)
"""Invented profiles for ``clinic demo``: no real patient's data ships."""


def demo_patient_data(number: int, day: str) -> dict[str, Any]:
    """The record of ``Demo patient <number>`` (invented; ROM measured on ``day``)."""
    profile = dict(DEMO_PROFILES[(number - 1) % len(DEMO_PROFILES)])
    rom = profile.pop("rom")
    cycle = (number - 1) // len(DEMO_PROFILES)  # later rounds differ a little
    data = {**profile, "display_name": f"Demo patient {number}",
            "height_m": round(min(profile["height_m"] + 0.02 * cycle, 2.05), 2),
            "mass_kg": min(profile["mass_kg"] + 3.0 * cycle, 140.0),
            "notes": "Invented record for trying rehab_app; not a real person."}
    for joint, (lo, hi) in rom.items():
        data[f"rom_{joint}"] = {"from_deg": lo, "to_deg": hi, "measured_on": day}
    return data


def cmd_clinic_demo(args: argparse.Namespace) -> int:
    clinic = _clinic(args)
    taken = [int(m.group(1)) for p in clinic.patients()
             if (m := re.fullmatch(r"Demo patient (\d+)", p.display_name))]
    first = max(taken, default=0) + 1
    day = _dt.date.today().isoformat()
    codes = [clinic.add_patient(demo_patient_data(n, day)).code
             for n in range(first, first + args.patients)]
    print(f"added {len(codes)} demo patient{'s' if len(codes) != 1 else ''} "
          f"(invented records): {', '.join(codes)}")
    return 0


# -- output -----------------------------------------------------------------------------------


def _cell(value: Any, spec: str = "") -> str:
    return "—" if value is None else format(value, spec)


def _joint_protocol(summary: str, joint: str) -> str:
    """The joint's part of a protocol summary (``elbow 20→100° × 5 @ 12 s``), or held."""
    for part in summary.split("; "):
        if part.startswith(joint + " "):
            return part[len(joint) + 1:]
    return "held"


def _print_table(headers: Sequence[str], rows: Sequence[Sequence[str] | str]) -> None:
    """Columns padded to their widest cell; a row that is one text (a note) is printed from
    the third column on, without widening the columns."""
    cells = [r for r in rows if not isinstance(r, str)]
    widths = [max([len(h), *(len(r[i]) for r in cells)]) for i, h in enumerate(headers)]
    indent = " " * (2 + sum(w + 2 for w in widths[:2]))
    print("  " + "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip())
    for row in rows:
        if isinstance(row, str):
            print(indent + row)
        else:
            print("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True))
                  .rstrip())
