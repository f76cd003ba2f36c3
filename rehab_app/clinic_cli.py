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
import math
import pathlib
import re
from collections.abc import Sequence
from typing import Any

from rehab_app.errors import InvalidInputError, Problem

OPTION_OF_FIELD = {
    "code": "--code", "display_name": "--name", "birth_year": "--birth-year", "sex": "--sex",
    "height_m": "--height", "mass_kg": "--mass", "affected_side": "--side",
    "diagnosis": "--diagnosis", "notes": "--notes", "upper_arm_length_m": "--upper-arm",
    "forearm_length_m": "--forearm", "rom_shoulder": "--rom shoulder",
    "rom_elbow": "--rom elbow", "rom_margin_deg": "--margin",
}
"""The option that sets each field of a patient's record (messages name the option)."""

ROM_RE = re.compile(r"^\s*([A-Za-z_]+)\s*=\s*([^:]+?)\s*:\s*(.+?)\s*$")


# -- argument types ---------------------------------------------------------------------------


def _bounded(low: float, high: float, unit: str, digits: int = 2):
    """An argparse type: a finite number in ``[low, high]`` (``unit`` is shown)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number ({unit})") from None
        if not math.isfinite(value) or not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"{text} must be in [{low:.{digits}f}, {high:.{digits}f}] {unit}")
        return value

    return parse


def _code(text: str) -> str:
    from rehab_app.patients import CODE_RE, CODE_RULE

    if not CODE_RE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"{text!r} {CODE_RULE}")
    return text


def _date(text: str) -> str:
    try:
        day = _dt.date.fromisoformat(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be a date YYYY-MM-DD") from None
    if day > _dt.date.today():
        raise argparse.ArgumentTypeError(
            f"{text} must not be in the future (today is {_dt.date.today().isoformat()})")
    return day.isoformat()


def _birth_year(text: str) -> int:
    this_year = _dt.date.today().year
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a year") from None
    if not 1900 <= value <= this_year:
        raise argparse.ArgumentTypeError(f"{text} must be in [1900, {this_year}]")
    return value


def _rom(text: str) -> tuple[str, float, float]:
    """An argparse type: ``JOINT=FROM:TO`` in degrees, within the joint's mechanical limits."""
    from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES

    match = ROM_RE.fullmatch(text)
    if match is None:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be JOINT=FROM:TO in degrees, e.g. shoulder=0:120 or elbow=5:130")
    joint, low, high = match.group(1).lower(), match.group(2), match.group(3)
    if joint not in JOINT_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown joint {match.group(1)!r} in {text!r}; choose from: "
            + ", ".join(JOINT_NAMES))
    try:
        lo, hi = float(low), float(high)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: FROM and TO must be numbers of degrees, e.g. {joint}=0:120") from None
    limits = DEFAULT_EXOSKELETON.joints[JOINT_NAMES.index(joint)]
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < limits.lower_deg \
            or hi > limits.upper_deg:
        raise argparse.ArgumentTypeError(
            f"{text!r}: the {joint} range must be within the {joint} joint limits "
            f"[{limits.lower_deg:g}, {limits.upper_deg:g}]°")
    if hi - lo < 1.0:
        raise argparse.ArgumentTypeError(
            f"{text!r}: FROM ({lo:g}°) must be at least 1° below TO ({hi:g}°)")
    return joint, lo, hi


def _text(what: str, limit: int):
    def parse(text: str) -> str:
        if len(text) > limit:
            raise argparse.ArgumentTypeError(
                f"must be at most {limit} characters ({what}; got {len(text)})")
        return text

    return parse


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
        problems.append(Problem(field, p.value, p.allowed))
    return InvalidInputError(problems, source=exc.source)


def _clinic(args: argparse.Namespace):
    from rehab_app.clinic import Clinic

    return Clinic(args.data)


def find_patient(clinic, code: str, field: str = "patient"):
    """The patient ``code`` of ``clinic``; unknown: the message lists the known codes (or
    says there are none yet)."""
    from rehab_app.errors import UnknownNameError

    try:
        return clinic.patient(code)
    except UnknownNameError:
        known = [p.code for p in clinic.patients()]
        if known:
            raise UnknownNameError(field, code, known) from None
        raise InvalidInputError.single(
            field, code, f"is not a patient: {clinic.data_dir}/ has none yet (add one with "
            "rehab-app patient add, or rehab-app clinic demo)") from None


# -- commands ---------------------------------------------------------------------------------


def _cmd_patient_add(args: argparse.Namespace) -> int:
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


def _cmd_patient_edit(args: argparse.Namespace) -> int:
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


def _cmd_patient_list(args: argparse.Namespace) -> int:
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


def _cmd_patient_show(args: argparse.Namespace) -> int:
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
    rows = []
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


def _cmd_patient_report(args: argparse.Namespace) -> int:
    from rehab_app.progress_report import write_progress_report

    clinic = _clinic(args)
    find_patient(clinic, args.code, "CODE")
    print(f"wrote {write_progress_report(clinic, args.code, args.out)}")
    return 0


def _cmd_clinic_reindex(args: argparse.Namespace) -> int:
    clinic = _clinic(args)
    runs_dirs = args.runs or [pathlib.Path("runs")]
    patients, runs = clinic.reindex(runs_dirs)
    print(f"indexed {patients} patient{'s' if patients != 1 else ''} from "
          f"{clinic.patients_dir}/ and {runs} run{'s' if runs != 1 else ''} from "
          + ", ".join(f"{d}/" for d in runs_dirs))
    return 0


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


def _cmd_clinic_demo(args: argparse.Namespace) -> int:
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


# -- parser -----------------------------------------------------------------------------------


def data_option(parser: argparse.ArgumentParser) -> None:
    """``--data DIR``: the clinic's data folder."""
    from rehab_app.cli import _folder
    from rehab_app.clinic import DEFAULT_DATA_DIR

    parser.add_argument("--data", type=_folder, default=DEFAULT_DATA_DIR, metavar="DIR",
                        help="the clinic's data folder: database and patient records "
                        f"(default: {DEFAULT_DATA_DIR}/, created on first use)")


def _record_options(parser: argparse.ArgumentParser, adding: bool) -> None:
    from rehab_app.cli import _choice
    from rehab_app.patients import SEXES, SIDES
    from rehab_app.subject import (
        FOREARM_RANGE_M,
        HEIGHT_RANGE_M,
        MASS_RANGE_KG,
        UPPER_ARM_RANGE_M,
    )

    parser.add_argument("--height", type=_bounded(*HEIGHT_RANGE_M, "m"), required=adding,
                        help=f"height, m ({HEIGHT_RANGE_M[0]:.2f}–{HEIGHT_RANGE_M[1]:.2f})")
    parser.add_argument("--mass", type=_bounded(*MASS_RANGE_KG, "kg", 0), required=adding,
                        help=f"body mass, kg ({MASS_RANGE_KG[0]:g}–{MASS_RANGE_KG[1]:g})")
    parser.add_argument("--sex", type=_choice(SEXES, "sex"), required=adding,
                        help=", ".join(SEXES))
    parser.add_argument("--side", type=_choice(SIDES, "side"),
                        help="affected side: " + ", ".join(SIDES)
                        + (" (default right)" if adding else ""))
    parser.add_argument("--rom", type=_rom, action="append", metavar="JOINT=FROM:TO",
                        help="measured passive range of motion in degrees, e.g. "
                        "shoulder=0:120 (once per joint; "
                        + ("" if adding else "a new measurement; ")
                        + "within the joint limits: shoulder -30:150, elbow -5:145)")
    parser.add_argument("--rom-date", type=_date, metavar="YYYY-MM-DD",
                        help="when --rom was measured (default today)")
    parser.add_argument("--margin", type=_bounded(0.0, 30.0, "°", 0),
                        help="protocols stay this far inside the measured range, ° (0–30"
                        + ("; default 5)" if adding else ")"))
    parser.add_argument("--name", type=_text("--name", 120),
                        help="display name (optional; the code is what identifies)")
    parser.add_argument("--birth-year", type=_birth_year, metavar="YEAR")
    parser.add_argument("--diagnosis", type=_text("--diagnosis", 200))
    parser.add_argument("--notes", type=_text("--notes", 5000))
    parser.add_argument("--upper-arm", type=_bounded(*UPPER_ARM_RANGE_M, "m"), metavar="M",
                        help="measured upper-arm length, m (overrides the anthropometric "
                        f"table; {UPPER_ARM_RANGE_M[0]:.2f}–{UPPER_ARM_RANGE_M[1]:.2f})")
    parser.add_argument("--forearm", type=_bounded(*FOREARM_RANGE_M, "m"), metavar="M",
                        help="measured forearm length, m (overrides the anthropometric "
                        f"table; {FOREARM_RANGE_M[0]:.2f}–{FOREARM_RANGE_M[1]:.2f})")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The ``patient`` and ``clinic`` commands, added to ``rehab-app``'s subcommands."""
    from rehab_app.cli import _folder, _integer

    patient = sub.add_parser("patient", help="patients' records and history",
                             description="Add, list, show and edit patients' records (a "
                             "pseudonymous code, body, measured range of motion), and "
                             "write a patient's progress report.")
    patient_sub = patient.add_subparsers(dest="patient_command", metavar="ACTION",
                                         required=True)

    add = patient_sub.add_parser("add", help="add a patient (prints the code)",
                                 description="Add a patient; without --code the next free "
                                 "code (P-0001, P-0002…) is given. Prints the code.")
    add.add_argument("--code", type=_code, help="pseudonymous code, e.g. P-0001 "
                     "(default: the next free one)")
    _record_options(add, adding=True)
    data_option(add)
    add.set_defaults(func=_cmd_patient_add)

    lst = patient_sub.add_parser("list", help="list the patients",
                                 description="The patients: code, name, body, side, how "
                                 "many sessions and the last one's date.")
    lst.add_argument("--search", type=_text("--search", 200), metavar="TEXT",
                     help="only those whose code, name or diagnosis contains TEXT")
    data_option(lst)
    lst.set_defaults(func=_cmd_patient_list)

    show = patient_sub.add_parser("show", help="a patient's record and history",
                                  description="A patient's record, measured ranges of "
                                  "motion and the history of sessions.")
    show.add_argument("code", metavar="CODE")
    data_option(show)
    show.set_defaults(func=_cmd_patient_show)

    edit = patient_sub.add_parser("edit", help="change a patient's record",
                                  description="Change some fields of a patient's record: "
                                  "only the options given change; --rom records a new "
                                  "measurement (the earlier ones stay in the history).")
    edit.add_argument("code", metavar="CODE")
    _record_options(edit, adding=False)
    data_option(edit)
    edit.set_defaults(func=_cmd_patient_edit)

    report = patient_sub.add_parser("report", help="write a patient's progress report",
                                    description="Write the progress report of a patient "
                                    "over their sessions into a folder.")
    report.add_argument("code", metavar="CODE")
    report.add_argument("--out", type=_folder, required=True, metavar="DIR",
                        help="folder for the report")
    data_option(report)
    report.set_defaults(func=_cmd_patient_report)

    clinic = sub.add_parser("clinic", help="the clinic's database: rebuild, demo data",
                            description="The clinic's database: rebuild it from the files, "
                            "or add invented demo patients.")
    clinic_sub = clinic.add_subparsers(dest="clinic_command", metavar="ACTION",
                                       required=True)
    reindex = clinic_sub.add_parser("reindex", help="rebuild the database from the files",
                                    description="Rebuild the database from the patient "
                                    "records in DATA/patients/ and the run folders.")
    reindex.add_argument("--runs", type=_folder, action="append", metavar="DIR",
                         help="folder of run folders (repeatable; default: runs/)")
    data_option(reindex)
    reindex.set_defaults(func=_cmd_clinic_reindex)
    demo = clinic_sub.add_parser("demo", help="add invented demo patients",
                                 description="Add invented, clearly fictitious patients "
                                 "(\"Demo patient 1\"…) to try the software with.")
    demo.add_argument("--patients", type=_integer(1, 100), default=3,
                      help="how many (1–100, default 3)")
    data_option(demo)
    demo.set_defaults(func=_cmd_clinic_demo)


__all__ = ["add_parsers", "data_option", "demo_patient_data", "find_patient"]
