"""``rehab-app patient …``, ``rehab-app clinic …`` and ``rehab-app run --patient`` (in process)."""

from __future__ import annotations

import datetime
import json
import sys
import types

import pytest

from rehab_app.cli import main
from rehab_app.clinic import Clinic
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.session_files import session_to_json_data
from tests.conftest import short_session

BODY = ["--height", "1.72", "--mass", "70", "--sex", "female"]


@pytest.fixture
def cli(tmp_path, capsys):
    """``cli(*args)`` runs ``rehab-app ARGS --data <tmp>/clinic``: (exit code, stdout,
    stderr)."""
    data = tmp_path / "clinic"

    def run(*args: str, data_option: bool = True):
        argv = [*args, "--data", str(data)] if data_option else list(args)
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: bad arguments, --help
            code = exc.code
        out, err = capsys.readouterr()
        assert "Traceback" not in err
        return code, out, err

    run.data = data
    return run


@pytest.fixture
def session_file(tmp_path):
    """A 3 s session: shoulder 0→30°, elbow 10→50°."""
    path = tmp_path / "short.json"
    path.write_text(json.dumps(session_to_json_data(short_session(3.0))))
    return path


def test_add_list_show_edit(cli):
    code, out, err = cli("patient", "add", "--code", "P-0007", *BODY, "--side", "left",
                         "--rom", "shoulder=0:120", "--rom", "elbow=5:130",
                         "--rom-date", "2024-03-01", "--name", "Zoë Ærø",
                         "--birth-year", "1950", "--diagnosis", "stroke (test)",
                         "--notes", "first line\nsecond line", "--upper-arm", "0.31",
                         "--forearm", "0.26")
    assert code == 0, err
    assert out.strip() == "P-0007"
    code, out, _ = cli("patient", "add", *BODY)  # no --code: the next free one
    assert (code, out.strip()) == (0, "P-0008")

    code, out, _ = cli("patient", "list")
    assert code == 0
    header, first, second = out.strip().splitlines()
    assert header.split() == ["Code", "Name", "Sex", "Height", "Mass", "Side", "Sessions",
                              "Last", "session"]
    assert first.split()[:8] == ["P-0007", "Zoë", "Ærø", "female", "1.72", "m", "70", "kg"]
    assert first.split()[-3:] == ["left", "0", "—"]
    assert second.split()[0] == "P-0008"
    code, out, _ = cli("patient", "list", "--search", "STROKE")
    assert code == 0 and "P-0007" in out and "P-0008" not in out

    code, out, _ = cli("patient", "show", "P-0007")
    assert code == 0
    assert "P-0007 · Zoë Ærø" in out
    assert "born 1950, female, 1.72 m, 70 kg, left side, stroke (test)" in out
    assert "upper arm 0.310 m, forearm 0.260 m (measured)" in out
    assert "shoulder [5, 115]°, elbow [10, 125]° (margin 5°)" in out
    assert "first line" in out and "second line" in out
    assert "2024-03-01  shoulder  0–120°" in out and "2024-03-01  elbow     5–130°" in out
    assert "History: no sessions yet" in out

    code, out, err = cli("patient", "edit", "P-0007", "--mass", "72.5", "--rom",
                         "elbow=10:125", "--margin", "3")
    assert code == 0, err
    patient = Clinic(cli.data).patient("P-0007")
    assert patient.mass_kg == 72.5 and patient.rom_margin_deg == 3.0
    assert (patient.rom_elbow.from_deg, patient.rom_elbow.to_deg) == (10.0, 125.0)
    assert patient.height_m == 1.72 and patient.display_name == "Zoë Ærø"  # unchanged
    assert patient.rom_shoulder.measured_on == "2024-03-01"
    code, out, _ = cli("patient", "show", "P-0007")
    assert "2024-03-01  elbow     5–130°" in out  # the earlier measurement stays
    assert "elbow     10–125°" in out
    assert "elbow [13, 122]°" in out


def test_duplicate_code_is_refused_and_nothing_changes(cli):
    assert cli("patient", "add", "--code", "P-0001", *BODY, "--name", "First")[0] == 0
    record = cli.data / "patients" / "P-0001.json"
    before = record.read_bytes()
    code, out, err = cli("patient", "add", "--code", "P-0001", "--height", "1.80", "--mass",
                         "90", "--sex", "male", "--name", "Second")
    assert code == 2 and out == ""
    assert "--code" in err and "'P-0001'" in err and "already" in err
    assert record.read_bytes() == before
    assert [p.display_name for p in Clinic(cli.data).patients()] == ["First"]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--rom", "shoulder=0:200"], ["--rom", "shoulder=0:200", "[-30, 150]°"]),
        (["--rom", "elbow=-20:100"], ["--rom", "elbow=-20:100", "[-5, 145]°"]),
        (["--rom", "elbow0:20"], ["--rom", "JOINT=FROM:TO"]),
        (["--rom", "elbow=a:20"], ["--rom", "numbers"]),
        (["--rom", "knee=0:20"], ["--rom", "unknown joint 'knee'", "shoulder, elbow"]),
        (["--rom", "elbow=50:20"], ["--rom", "at least 1° below"]),
        (["--rom", "elbow=0:90", "--rom", "elbow=5:90"], ["--rom", "twice"]),
        (["--rom-date", "2020-01-01"], ["--rom-date", "--rom"]),
        (["--rom", "elbow=0:90", "--rom-date", "2999-01-01"], ["--rom-date", "future"]),
        (["--rom", "elbow=0:90", "--rom-date", "1.1.2020"], ["--rom-date", "YYYY-MM-DD"]),
        (["--rom", "elbow=0:90", "--rom-date", "0001-01-01"],
         ["--rom-date", "0001-01-01", "not before 1900"]),
        (["--rom", "elbow=0:90", "--rom-date", "1899-12-31"], ["--rom-date", "1900-01-01"]),
        (["--rom", "elbow=1_0:100"], ["--rom", "elbow=1_0:100", "numbers"]),
        (["--rom", "elbow=١٠:100"], ["--rom", "numbers"]),
        (["--birth-year", "١٩٥٠"], ["--birth-year", "not a year"]),
        (["--birth-year", "19_50"], ["--birth-year", "not a year"]),
        (["--margin", "1_0"], ["--margin", "'1_0'", "no '_'"]),
        (["--margin", "40"], ["--margin", "40", "[0, 30]"]),
        (["--code", "p1"], ["--code", "'p1'", "capital letters"]),
        (["--side", "middle"], ["--side", "'middle'", "right, left, both"]),
        (["--birth-year", "1800"], ["--birth-year", "1800", "[1900,"]),
        (["--upper-arm", "0.9"], ["--upper-arm", "0.9", "[0.20, 0.45] m"]),
        (["--name", "a\x01b"], ["--name", "display_name", "control character"]),
    ],
)
def test_bad_options_are_refused_naming_the_field(cli, args, expected):
    code, out, err = cli("patient", "add", *BODY, *args)
    assert code == 2 and out == ""
    for text in expected:
        assert text in err
    assert not list((cli.data / "patients").glob("*.json"))


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        (["--height", "3", "--mass", "70", "--sex", "male"], ["--height", "3", "[1.40, 2.10] m"]),
        (["--height", "nan", "--mass", "70", "--sex", "male"], ["--height", "nan"]),
        (["--height", "1.7", "--mass", "500", "--sex", "male"], ["--mass", "500", "[35, 150]"]),
        (["--height", "1.7", "--mass", "٧٠", "--sex", "male"],
         ["--mass", "'٧٠'", "is not a number", "0-9"]),
        (["--height", "１.７", "--mass", "70", "--sex", "male"], ["--height", "0-9"]),
        (["--height", "1.7", "--mass", "7_0", "--sex", "male"], ["--mass", "'7_0'", "'_'"]),
        (["--height", "1.7", "--mass", "70", "--sex", "other"], ["--sex", "female, male"]),
        (["--mass", "70", "--sex", "male"], ["--height"]),
    ],
)
def test_bad_body_is_refused(cli, body, expected):
    code, _, err = cli("patient", "add", *body)
    assert code == 2
    for text in expected:
        assert text in err


def test_unknown_codes_and_empty_edits(cli):
    code, _, err = cli("patient", "show", "P-0001")
    assert code == 2 and "'P-0001'" in err and "none yet" in err
    cli("patient", "add", "--code", "P-0002", *BODY)
    cli("patient", "add", "--code", "P-0003", *BODY)
    for command in (["show", "P-0009"], ["edit", "P-0009", "--mass", "60"],
                    ["report", "P-0009", "--out", str(cli.data.parent / "out")]):
        code, _, err = cli("patient", *command)
        assert code == 2, command
        assert err == "rehab-app: error: CODE: no patient P-0009 (see `rehab-app patient " \
            "list`)\n", command  # not every code of the clinic
    code, _, err = cli("patient", "edit", "P-0002")
    assert code == 2 and "nothing to change" in err
    code, _, err = cli("patient", "edit", "P-0002", "--height", "2.5")
    assert code == 2 and "--height" in err
    assert Clinic(cli.data).patient("P-0002").height_m == 1.72


def test_run_for_a_patient_adds_to_their_history(cli, tmp_path, session_file):
    runs = tmp_path / "runs"
    cli("patient", "add", "--code", "P-0001", *BODY, "--rom", "shoulder=-10:130",
        "--rom", "elbow=0:140")
    code, out, err = cli("run", str(session_file), "--patient", "P-0001", "--out", str(runs),
                         "--quiet")
    assert code == 0, err
    assert "short: stopped (duration reached)" in out
    assert "added to P-0001's history" in out
    (folder,) = runs.iterdir()
    recorded = json.loads((folder / "session.json").read_text())["session"]
    assert recorded["patient"] == "P-0001"
    assert recorded["subject"]["height_m"] == 1.72 and recorded["subject"]["sex"] == "female"

    code, out, _ = cli("patient", "show", "P-0001")
    assert code == 0 and "History (1 session):" in out
    shoulder_row = next(line for line in out.splitlines() if "  shoulder  0→30°" in line)
    elbow_row = next(line for line in out.splitlines() if "  elbow     10→50°" in line)
    assert "short" in shoulder_row and "stopped (duration reached)" in shoulder_row
    assert "0/1" in shoulder_row and "0/1" in elbow_row  # 3 s of one 4 s repetition
    code, out, _ = cli("patient", "list")
    day = Clinic(cli.data).history("P-0001")[0].day
    assert out.strip().splitlines()[1].split()[-2:] == ["1", day]

    # the database is an index: rebuilt from the files
    for path in cli.data.glob("clinic.sqlite3*"):
        path.unlink()
    code, out, _ = cli("patient", "list")
    assert "No patients" in out
    code, out, err = cli("clinic", "reindex", "--runs", str(runs))
    assert code == 0, err
    assert "indexed 1 patient" in out and "1 run" in out
    code, out, _ = cli("patient", "show", "P-0001")
    assert "History (1 session):" in out and "10→50°" in out


def test_a_protocol_beyond_the_patients_range_is_refused(cli, tmp_path, session_file):
    runs = tmp_path / "runs"
    cli("patient", "add", "--code", "P-0001", *BODY, "--rom", "elbow=20:60")
    code, out, err = cli("run", str(session_file), "--patient", "P-0001", "--out", str(runs))
    assert code == 2 and out == ""
    assert "elbow" in err and "[25, 55]°" in err and "20–60°" in err
    assert not runs.exists()
    assert Clinic(cli.data).runs() == []


def test_run_for_an_unknown_patient_or_unrecorded_is_refused(cli, tmp_path, session_file):
    runs = tmp_path / "runs"
    cli("patient", "add", "--code", "P-0001", *BODY)
    code, _, err = cli("run", str(session_file), "--patient", "P-0404", "--out", str(runs))
    assert code == 2 and "--patient" in err and "no patient P-0404" in err
    assert "P-0001" not in err
    code, _, err = cli("run", str(session_file), "--patient", "P-0001", "--no-record")
    assert code == 2 and "--no-record" in err
    assert not runs.exists()


def test_run_without_a_patient_needs_no_database(cli, tmp_path, session_file):
    code, out, err = cli("run", str(session_file), "--out", str(tmp_path / "runs"), "--quiet")
    assert code == 0, err
    assert "history" not in out
    assert not cli.data.exists()


def test_clinic_demo_makes_valid_invented_patients(cli):
    code, out, err = cli("clinic", "demo")
    assert code == 0, err
    assert "P-0001, P-0002, P-0003" in out
    code, out, _ = cli("clinic", "demo", "--patients", "8")
    assert code == 0
    patients = Clinic(cli.data).patients()
    today = datetime.date.today().isoformat()
    assert len(patients) == 11
    assert [p.display_name for p in patients] == [f"Demo patient {n}" for n in range(1, 12)]
    assert len({(p.sex, p.affected_side, p.diagnosis) for p in patients}) >= 5
    for p in patients:
        assert "(demo)" in p.diagnosis and "not a real person" in p.notes
        for joint, limits in zip(JOINT_NAMES, DEFAULT_EXOSKELETON.joints, strict=True):
            rom = p.rom(joint)
            assert rom is not None and limits.lower_deg <= rom.from_deg < rom.to_deg \
                <= limits.upper_deg
            assert rom.measured_on == today
    ranges = {(p.rom_shoulder.from_deg, p.rom_shoulder.to_deg, p.rom_elbow.from_deg,
               p.rom_elbow.to_deg) for p in patients}
    assert len(ranges) >= 5  # invented patients differ, not one range for all
    code, _, err = cli("clinic", "demo", "--patients", "0")
    assert code == 2 and "--patients" in err and "[1, 100]" in err


def test_patient_report_calls_the_progress_report(cli, tmp_path, monkeypatch):
    calls = []

    def write_progress_report(clinic, code, out_dir):
        calls.append((clinic.data_dir, code, out_dir))
        return out_dir / "index.html"

    fake = types.ModuleType("rehab_app.progress_report")
    fake.write_progress_report = write_progress_report
    monkeypatch.setitem(sys.modules, "rehab_app.progress_report", fake)
    cli("patient", "add", *BODY)
    code, out, err = cli("patient", "report", "P-0001", "--out", str(tmp_path / "rep"))
    assert code == 0, err
    assert calls == [(cli.data, "P-0001", tmp_path / "rep")]
    assert out.strip() == f"wrote {tmp_path / 'rep' / 'index.html'}"


def test_serve_is_given_the_data_folder(cli, monkeypatch):
    import rehab_app.dashboard

    seen = {}
    monkeypatch.setattr(rehab_app.dashboard, "serve", lambda **kwargs: seen.update(kwargs))
    code, _, err = cli("serve", "--port", "0", "--no-token")
    assert code == 0, err
    assert seen["data_dir"] == cli.data
    code, _, _ = cli("serve", "--port", "0", "--no-token", data_option=False)
    assert seen["data_dir"].name == "clinic"


@pytest.mark.parametrize(
    "args",
    [["patient"], ["patient", "add"], ["patient", "list"], ["patient", "show"],
     ["patient", "edit"], ["patient", "report"], ["clinic"], ["clinic", "reindex"],
     ["clinic", "demo"]],
)
def test_every_clinic_command_has_help(cli, args):
    code, out, _ = cli(*args, "--help", data_option=False)
    assert code == 0 and "usage: rehab-app" in out


@pytest.mark.slow
def test_a_locked_database_is_one_line_saying_so_not_a_bug(cli):
    import sqlite3
    import time

    cli("patient", "add", "--code", "P-0001", *BODY)
    other = sqlite3.connect(cli.data / "clinic.sqlite3", isolation_level=None)
    other.execute("BEGIN IMMEDIATE")  # another program writing, and not finishing
    try:
        t0 = time.monotonic()
        code, out, err = cli("patient", "add", *BODY)
        assert time.monotonic() - t0 < 15.0
    finally:
        other.rollback()
        other.close()
    assert code == 1 and out == ""
    assert "another program is writing to the clinic database" in err
    assert "try again" in err and "internal error" not in err and len(err.splitlines()) == 1
    assert [p.code for p in Clinic(cli.data).patients()] == ["P-0001"]
    assert sorted(p.name for p in (cli.data / "patients").iterdir()) == ["P-0001.json"]


def test_a_code_beyond_the_numbering_does_not_stop_adding_without_code(cli):
    assert cli("patient", "add", "--code", "P-99999999999999", *BODY)[0] == 0
    code, out, err = cli("patient", "add", *BODY)
    assert (code, out.strip()) == (0, "P-0001"), err


def test_a_code_that_is_not_text_is_one_line_naming_it(cli):
    cli("patient", "add", "--code", "P-0002", *BODY)
    bad = b"\xff".decode("utf-8", "surrogateescape")  # what Python makes of $'\xff'
    for command in (["show", bad], ["edit", bad, "--mass", "60"]):
        code, _, err = cli("patient", *command)
        assert code == 2 and "internal error" not in err and len(err.splitlines()) == 1
        assert "CODE" in err and "\\xff" in err and "capital letters" in err


def test_the_command_line_reads_numbers_as_the_dashboard_does():
    from rehab_app.cli import options
    from rehab_app.dashboard import field_values
    from rehab_app.number_text import read_number

    assert field_values.read_number is read_number  # one parser, not two that drift apart
    parse = options.bounded(35.0, 150.0, "kg", 0)
    for text in ("70", "70.5", "70,5", " 7e1 "):
        assert parse(text) == read_number(text)
    for text in ("٧٠", "7_0", "７０", "inf", "70 kg"):
        with pytest.raises(ValueError):
            read_number(text)
        with pytest.raises(Exception, match="is not a number"):
            parse(text)


def _tamper(path, change):
    data = json.loads(path.read_text(encoding="utf-8"))
    change(data)
    path.write_text(json.dumps(data), encoding="utf-8")


@pytest.mark.parametrize("fresh_database", [False, True])
def test_reindex_checks_every_patient_file_and_says_what_it_skipped(cli, fresh_database):
    for n in range(1, 6):
        assert cli("patient", "add", "--code", f"P-000{n}", *BODY, "--name", f"Real {n}",
                   "--rom", "elbow=5:130", "--rom-date", "2024-03-01")[0] == 0
    files = cli.data / "patients"
    one = json.loads((files / "P-0001.json").read_text(encoding="utf-8"))
    impostor = {**one, "patient": {**one["patient"], "display_name": "IMPOSTOR"}}
    (files / "P-0002.json").write_text(json.dumps(impostor), encoding="utf-8")  # names P-0002
    _tamper(files / "P-0003.json", lambda d: d["rom_measurements"].append(
        {"joint": "elbow", "from_deg": 130.0, "to_deg": 5.0, "measured_on": "2024-04-01"}))
    text = (files / "P-0004.json").read_text(encoding="utf-8")
    (files / "P-0004.json").write_text(text[:len(text) // 2], encoding="utf-8")  # truncated
    _tamper(files / "P-0005.json", lambda d: d["patient"].update(mass_kg=900.0))
    if fresh_database:
        for path in cli.data.glob("clinic.sqlite3*"):
            path.unlink()
    code, out, err = cli("clinic", "reindex", "--runs", str(cli.data.parent / "runs"))
    assert code == 1 and "indexed 1 patient " in out
    lines = err.splitlines()
    assert len(lines) == 5 and "4 skipped" in lines[-1]
    for line, (name, why) in zip(lines, [
            ("P-0002.json", "patient.code = 'P-0001': must be 'P-0002', the file's name"),
            ("P-0003.json", "rom_measurements[1]: from_deg 130 must be at least 1° below"),
            ("P-0004.json", "must be valid JSON"),
            ("P-0005.json", "patient.mass_kg = 900.0")], strict=False):
        assert f"{name}: skipped: " in line and why in line, line
    clinic = Clinic(cli.data)
    if fresh_database:  # only what passed every check
        assert [p.code for p in clinic.patients()] == ["P-0001"]
    else:  # nothing written over: every record as it was
        assert [p.display_name for p in clinic.patients()] == [f"Real {n}" for n in range(1, 6)]
        assert clinic.rom_history("P-0003") == [("2024-03-01", "elbow", 5.0, 130.0)]
    assert clinic.patient("P-0001").display_name == "Real 1"


def test_reindex_keeps_the_databases_record_when_its_file_differs(cli):
    cli("patient", "add", "--code", "P-0001", *BODY, "--name", "Real")
    path = cli.data / "patients" / "P-0001.json"
    _tamper(path, lambda d: d["patient"].update(display_name="Changed behind its back"))
    code, _, err = cli("clinic", "reindex")
    assert code == 1 and "P-0001.json: skipped: differs from the record the database " in err
    assert Clinic(cli.data).patient("P-0001").display_name == "Real"
    cli("patient", "edit", "P-0001", "--mass", "71")  # the file is written again
    code, _, err = cli("clinic", "reindex")
    assert (code, err) == (0, "")


def test_reindex_indexes_a_damaged_run_as_damaged_and_names_a_folder_it_cannot_read(cli,
                                                                                    tmp_path):
    import os
    import shutil

    from rehab_app.engine.runner import run_session
    from rehab_app.recording import read_run

    cli("patient", "add", "--code", "P-0001", *BODY)
    runs = tmp_path / "runs"
    good = run_session(short_session(1.0, patient="P-0001"), runs_dir=runs,
                       keep_samples=False).run_dir
    fifo = runs / "b-samples-a-fifo"
    shutil.copytree(good, fifo)
    (fifo / "samples.csv").unlink()
    os.mkfifo(fifo / "samples.csv")
    short = runs / "c-a-row-short"
    shutil.copytree(good, short)
    lines = (short / "samples.csv").read_bytes().splitlines(keepends=True)
    (short / "samples.csv").write_bytes(b"".join(lines[:-1]))
    (runs / "a-no-session").mkdir()
    (runs / "a-no-session" / "samples.csv").write_text("t\n")
    code, out, err = cli("clinic", "reindex", "--runs", str(runs))
    assert code == 1 and "and 3 runs from" in out
    assert err.splitlines()[0].endswith("a-no-session: skipped: session.json is missing")
    history = {r.folder.name: r for r in Clinic(cli.data).history("P-0001")}
    assert history[good.name].status == read_run(good).status != "damaged"  # as recorded
    assert history[fifo.name].status == "damaged"
    assert history[fifo.name].reason == "samples.csv is not a regular file (a pipe or a device?)"
    assert history[short.name].status == "damaged"
    assert "rows, metrics.json says" in history[short.name].reason
    code, out, _ = cli("list", "--runs", str(runs), "--sessions", str(tmp_path / "none"),
                       data_option=False)
    assert code == 0 and out.count("damaged: ") == 3
    assert f"{good.name}  {read_run(good).status} " in out


@pytest.mark.slow
def test_a_run_recorded_while_the_database_is_locked_says_how_to_add_it(cli, tmp_path,
                                                                        session_file):
    import sqlite3

    cli("patient", "add", "--code", "P-0001", *BODY, "--rom", "shoulder=-20:120",
        "--rom", "elbow=0:130")
    other = sqlite3.connect(cli.data / "clinic.sqlite3", isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        code, out, err = cli("run", str(session_file), "--patient", "P-0001", "--quiet",
                             "--out", str(tmp_path / "runs"))
    finally:
        other.rollback()
        other.close()
    assert code == 1 and "recorded in" in out and "internal error" not in err
    assert "P-0001's run is recorded in" in err and "rehab-app clinic reindex" in err
    assert Clinic(cli.data).history("P-0001") == []
    assert cli("clinic", "reindex", "--runs", str(tmp_path / "runs"))[0] == 0
    assert len(Clinic(cli.data).history("P-0001")) == 1
