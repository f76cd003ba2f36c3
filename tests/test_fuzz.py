"""Fuzz and fault suite: no input crashes or hangs the tool, every refusal is one line
that names the field, and nothing a file says can loosen the device's limits.

- every leaf of a session file and of the device profile × wrong types, sizes and
  special values (exhaustive), then random values at random places (Hypothesis);
- JSON the standard parser would accept: duplicate keys, NaN, huge integers;
- files that are not files: a FIFO, a symlink to /dev/zero, a folder, a huge file;
- damaged run folders, for ``list``, ``report``, the dashboard's list and downloads;
- names that are not UTF-8 or carry terminal escape sequences.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import pathlib
import re
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehab_app import device
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.state import DashboardState
from rehab_app.errors import InvalidInputError
from rehab_app.files import MAX_JSON_BYTES, read_capped
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.run_folders import list_run_folders, run_state
from rehab_app.safety import loosening
from rehab_app.session_files import load_session, session_to_json_data
from tests.conftest import REPO, SESSIONS, short_session, slow_except

RAW = "\u0000raw:"
"""Marks a value that is put into the JSON text as it is (what ``json.dumps`` cannot
write: NaN, numbers out of range, integers of thousands of digits)."""

MUTATIONS: dict[str, object] = {
    "true": True,
    "false": False,
    "null": None,
    "a number as text": "10",
    "empty text": "",
    "long text": "x" * 5000,
    "terminal escapes": "\x1b[2J\x1b[31mred",
    "right-to-left override": "abc\u202edef",
    "empty list": [],
    "list of three": [1, 2, 3],
    "empty object": {},
    "object": {"a": 1},
    "zero": 0,
    "minus one": -1,
    "negative zero": -0.0,
    "smallest float": 5e-324,
    "largest float": 1.7976931348623157e308,
    "most negative float": -1.7976931348623157e308,
    "25-digit integer": 10**25,
    "NaN": RAW + "NaN",
    "Infinity": RAW + "Infinity",
    "-Infinity": RAW + "-Infinity",
    "1e999": RAW + "1e999",
    "5000-digit integer": RAW + "9" * 5000,
}


def _dumps(data: object) -> str:
    """JSON text of ``data``, RAW values written as they are."""
    text = json.dumps(data)
    for value in MUTATIONS.values():
        if isinstance(value, str) and value.startswith(RAW):
            text = text.replace(json.dumps(value), value[len(RAW):])
    return text


def leaves(node: object, path: tuple = ()) -> list[tuple]:
    """Paths (keys and indices) of every scalar in ``node``."""
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in leaves(v, (*path, k))]
    if isinstance(node, list) and node:
        return [p for i, v in enumerate(node) for p in leaves(v, (*path, i))]
    return [path]


def field_of(path: tuple) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else part)
    return text


def changed(data: dict, path: tuple, value: object) -> dict:
    data = copy.deepcopy(data)
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return data


def related(a: str, b: str) -> bool:
    """One field is the other or contains it (a union may name the parent)."""
    return a == b or a.startswith((b + ".", b + "[")) or b.startswith((a + ".", a + "["))


def check_refusal(exc: InvalidInputError, field: str | None = None) -> list[str]:
    """What is wrong with a refusal: more than one line per problem, raw control
    characters, or no problem naming ``field``."""
    wrong = []
    for line in exc.lines():
        if "\n" in line or "\r" in line:
            wrong.append(f"a line break in {line!r}")
        if any(not (c.isprintable() or c == " ") for c in line):
            wrong.append(f"a raw control character in {line!r}")
    if field is not None and not (
            any(related(f, field) for f in exc.fields)
            or any(f"({field})" in line for line in exc.lines())):  # a limit it sets
        wrong.append(f"{field} not named: {exc.lines()}")
    return wrong


def session_documents() -> dict[str, dict]:
    """The embedded session, the same with every safety field the device has, and every
    shipped session file."""
    paper = session_to_json_data(paper_reproduction())
    limits = json.loads(device.SHIPPED.read_text())["safety"]
    documents = {"paper": paper, "paper with a safety block": {**paper, "safety": limits}}
    for path in sorted(SESSIONS.glob("*.json")):
        documents[path.stem] = json.loads(path.read_text())
    return documents


DOCUMENTS = session_documents()


# -- session files: every leaf × every mutation -----------------------------------------------


@pytest.mark.parametrize("document", slow_except({"rigid-shoulder"},
                                                [(d,) for d in DOCUMENTS], list(DOCUMENTS)))
def test_every_leaf_of_a_session_file_takes_any_value_without_a_crash(tmp_path, document):
    """Each mutation gives a valid session or a refusal naming the field, and a session
    that loads never has looser limits than the device."""
    data = DOCUMENTS[document]
    shipped = device.load()
    wrong: list[str] = []
    path = tmp_path / "mutated.json"
    tried = 0
    for leaf in leaves(data):
        for name, value in MUTATIONS.items():
            path.write_text(_dumps(changed(data, leaf, value)))
            tried += 1
            try:
                session = load_session(path)
            except InvalidInputError as exc:
                wrong += [f"{field_of(leaf)} = {name}: {w}"
                          for w in check_refusal(exc, field_of(leaf))]
            else:
                assert isinstance(session, Session)
                loosened = loosening(shipped.safety, device.limits_of(session))
                if loosened:
                    wrong.append(f"{field_of(leaf)} = {name} loosened {loosened}")
    assert tried > 100
    assert not wrong, "\n".join(wrong[:20])


def test_a_deleted_field_is_a_default_or_a_refusal_naming_it(tmp_path):
    data = DOCUMENTS["paper with a safety block"]
    wrong = []
    for leaf in leaves(data):
        mutated = copy.deepcopy(data)
        node = mutated
        for part in leaf[:-1]:
            node = node[part]
        del node[leaf[-1]]
        try:
            load_session_text(tmp_path, json.dumps(mutated))
        except InvalidInputError as exc:
            wrong += check_refusal(exc, field_of(leaf[:-1]) if len(leaf) > 1 else None)
    assert not wrong, "\n".join(wrong[:20])


def load_session_text(folder: pathlib.Path, text: str | bytes) -> Session:
    path = folder / "session.json"
    path.write_bytes(text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text)
    return load_session(path)


@pytest.mark.parametrize(("case", "text", "field", "says"), [
    ("a second safety block", '{"format_version": 1, "safety": {}, "name": "a", "safety": '
     '{"max_speed_deg_s": 360}}', "safety", "appears twice"),
    ("a duplicate nested key", '{"format_version": 1, "seed": 1, "protocol": {"settle_s": 1, '
     '"settle_s": 2}}', "protocol.settle_s", "appears twice"),
    ("true for a number", '{"format_version": 1, "seed": true}', "seed", "integer"),
    ('"10" for 10', '{"format_version": 1, "seed": "10"}', "seed", "integer"),
    ("a number for a name", '{"format_version": 1, "name": 7}', "name", "string"),
    ("5000 digits", '{"format_version": 1, "seed": ' + "1" * 5000 + "}", "seed", "at most 30"),
    ("NaN", '{"format_version": 1, "duration_s": NaN}', "duration_s", "finite number"),
    ("1e999", '{"format_version": 1, "duration_s": 1e999}', "duration_s", "too large"),
    ("an escape in a key", '{"format_version": 1, "\\u001b[2Jevil": 1}', "\x1b[2Jevil",
     "\\x1b[2Jevil"),
    ("an escape in a value", '{"format_version": 1, "name": "\\u001b[31mred"}', "name",
     "\\x1b[31mred"),
    ("a lone surrogate", '{"format_version": 1, "name": "\\ud800"}', "name", "surrogate"),
    ("deep nesting", '{"format_version": 1, "name": ' + "[" * 100_000 + "]" * 100_000 + "}",
     "(file)", "nested"),
    ("not an object", "[1, 2]", "(file)", "object"),
    ("empty", "", "(file)", "valid JSON"),
    ("not UTF-8", b'{"name": "\xff\xfe"}', "(file)", "UTF-8"),
    ("a byte-order mark", "\ufeff{}", "(file)", "valid JSON"),
])
def test_json_that_a_lenient_parser_would_take_is_refused_naming_the_field(
    tmp_path, case, text, field, says
):
    with pytest.raises(InvalidInputError) as info:
        load_session_text(tmp_path, text)
    assert not check_refusal(info.value), info.value.lines()
    assert field in info.value.fields, info.value.lines()
    assert says in " ".join(info.value.lines())
    assert "\x1b" not in " ".join(info.value.lines())


def test_every_problem_of_a_damaged_upload_is_listed(tmp_path):
    data = session_to_json_data(paper_reproduction())
    data["seed"] = True
    data["duration_s"] = -3
    data["subject"]["mass_kg"] = "73"
    data["controller"]["gains"]["epsilon"] = 0
    state = DashboardState(tmp_path / "sessions", tmp_path / "runs", patient=DEMO)
    with pytest.raises(InvalidInputError) as info:
        state.load_upload("damaged.json", json.dumps(data).encode())
    assert {"seed", "duration_s", "subject.mass_kg", "controller.gains.epsilon"} <= \
        set(info.value.fields)
    text = "{" + '"seed": 1, "name": "a", "seed": 2, "duration_s": NaN, "format_version": 1}'
    with pytest.raises(InvalidInputError) as info:
        state.load_upload("damaged.json", text.encode())
    assert {"seed", "duration_s"} <= set(info.value.fields)


# -- random values in random places ---------------------------------------------------------


_json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(min_value=-10**20, max_value=10**20),
              st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20),
              st.sampled_from([0, 1, -1, 0.001, 1e6, 1e300, "aitsmc", "spastic", "elbow"])),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)
_SAFETY = DOCUMENTS["paper with a safety block"]["safety"]
_FUZZED = {name: {**data, "safety": _SAFETY} for name, data in DOCUMENTS.items()}
"""Every shipped session (and the embedded one), each with every safety field."""


@st.composite
def _random_changes(draw) -> tuple[str, list[tuple[tuple, object]]]:
    name = draw(st.sampled_from(sorted(_FUZZED)))
    places = st.sampled_from(leaves(_FUZZED[name]))
    return name, draw(st.lists(st.tuples(places, _json_values), min_size=1, max_size=4))


@pytest.mark.slow
@settings(max_examples=400, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(document=_random_changes())
def test_random_values_anywhere_give_a_session_or_one_line_per_problem(tmp_path, document):
    name, changes = document
    data = _FUZZED[name]
    for leaf, value in changes:
        with contextlib.suppress(KeyError, IndexError, TypeError):  # an earlier change
            data = changed(data, leaf, value)  # may have removed the place
    try:
        session = load_session_text(tmp_path, json.dumps(data))
    except InvalidInputError as exc:
        assert exc.problems
        assert not check_refusal(exc), exc.lines()
    else:
        assert not loosening(device.load().safety, device.limits_of(session))


# -- the device profile ---------------------------------------------------------------------


def test_every_leaf_of_the_device_profile_takes_any_value_without_a_crash(tmp_path):
    data = json.loads(device.SHIPPED.read_text())
    path = tmp_path / "rig.device.json"
    wrong = []
    for leaf in leaves(data):
        for name, value in MUTATIONS.items():
            path.write_text(_dumps(changed(data, leaf, value)))
            try:
                device.load(path)
            except InvalidInputError as exc:
                wrong += [f"{field_of(leaf)} = {name}: {w}"
                          for w in check_refusal(exc, field_of(leaf))]
    assert not wrong, "\n".join(wrong[:20])


@pytest.mark.slow
def test_a_damaged_device_profile_stops_every_command_with_one_line(tmp_path):
    bad = tmp_path / "rig.device.json"
    data = json.loads(device.SHIPPED.read_text())
    data["safety"]["max_speed_deg_s"] = "fast"
    bad.write_text(json.dumps(data))
    for args in (["validate", str(SESSIONS / "gentle-elbow.json")],
                 ["run", str(SESSIONS / "gentle-elbow.json"), "--no-record", "--quiet"]):
        proc = cli(*args, "--device", str(bad))
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "safety.max_speed_deg_s" in proc.stderr
    proc = cli("validate", str(SESSIONS / "gentle-elbow.json"),
               env={device.ENV: str(tmp_path / "missing.json")})
    assert proc.returncode == 2 and "missing.json" in proc.stderr and "Traceback" not in \
        proc.stderr


# -- files that are not files ---------------------------------------------------------------


def special_files(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    folder.mkdir(parents=True, exist_ok=True)
    fifo = folder / "fifo.json"
    os.mkfifo(fifo)
    zero = folder / "zero.json"
    zero.symlink_to("/dev/zero")
    (folder / "folder.json").mkdir()
    huge = folder / "huge.json"
    with open(huge, "wb") as f:
        f.truncate(MAX_JSON_BYTES * 3)  # sparse: 3 MB of NUL bytes
    dangling = folder / "dangling.json"
    dangling.symlink_to(folder / "nowhere")
    return {"a FIFO": fifo, "/dev/zero": zero, "a folder": folder / "folder.json",
            "3 MB": huge, "a dangling link": dangling}


def test_special_files_are_refused_at_once_in_process(tmp_path):
    for name, path in special_files(tmp_path).items():
        for read in (read_capped, load_session, device.load):
            with pytest.raises(InvalidInputError) as info:
                read(path)
            assert not check_refusal(info.value), (name, info.value.lines())


def cli(*args: str, env: dict[str, str] | None = None, timeout: float = 120.0,
        cwd: pathlib.Path = REPO) -> subprocess.CompletedProcess:
    """``rehab-app`` in a subprocess (a hang fails the test by its timeout)."""
    return subprocess.run([sys.executable, "-m", "rehab_app", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_special_files_never_hang_or_crash_a_command(tmp_path):
    sessions = tmp_path / "sessions"
    files = special_files(sessions)
    for name, path in files.items():
        for args in (["validate", str(path)], ["run", str(path), "--no-record"],
                     ["sweep", "--session", str(path), "--subjects", "1", "--out",
                      str(tmp_path / "s")],
                     ["run", str(SESSIONS / "gentle-elbow.json"), "--device", str(path)]):
            proc = cli(*args, timeout=60)
            assert proc.returncode == 2, (name, args, proc.stderr)
            assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    proc = cli("list", "--sessions", str(sessions), "--runs", str(tmp_path / "runs"), timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("INVALID") == len(files)


def test_the_dashboard_starts_with_special_files_in_its_folders(tmp_path):
    special_files(tmp_path / "sessions")
    runs = tmp_path / "runs"
    damaged_runs(runs)
    state = DashboardState(tmp_path / "sessions", runs, patient=DEMO)
    state.refresh_session_files()
    assert len(state.invalid_files) >= 4
    assert len(state.recent_runs(limit=None)) == len(DAMAGED)
    assert all(run.damaged for run in state.recent_runs(limit=None))


# -- damaged run folders ---------------------------------------------------------------------


def _good_run(folder: pathlib.Path) -> pathlib.Path:
    from rehab_app.engine.runner import run_session

    return run_session(short_session(1.0), runs_dir=folder, keep_samples=False).run_dir


def _write(name: str, content: str | bytes):
    def make(run: pathlib.Path) -> None:
        target = run / name
        if target.is_dir():
            target.rmdir()
        elif target.exists() or target.is_symlink():
            target.unlink()
        if isinstance(content, bytes):
            target.write_bytes(content)
        else:
            target.write_text(content)
    return make


def _special(name: str, kind: str):
    def make(run: pathlib.Path) -> None:
        target = run / name
        if kind == "link":  # the same content, kept elsewhere
            elsewhere = run.parent / f".{run.name}-{name}"
            target.rename(elsewhere)
            target.symlink_to(elsewhere)
            return
        target.unlink()
        if kind == "fifo":
            os.mkfifo(target)
        elif kind == "zero":
            target.symlink_to("/dev/zero")
        else:
            target.mkdir()
    return make


def _remove(name: str):
    def make(run: pathlib.Path) -> None:
        (run / name).unlink()
    return make


def _edit(name: str, change):
    def make(run: pathlib.Path) -> None:
        text = (run / name).read_text(encoding="utf-8")
        edited = change(text)
        assert edited != text, f"{name}: the damage changed nothing"
        (run / name).write_text(edited, encoding="utf-8")
    return make


DAMAGED = {
    "metrics: a list": _write("metrics.json", "[]"),
    "no RMSE (no samples)": _write("metrics.json", '{"status": "fault", "rmse_deg": '
                                                   "[null, null]}"),
    "metrics: RMSE as text": _write("metrics.json", '{"status": "completed", "rmse_deg": "a"}'),
    "metrics: not UTF-8": _write("metrics.json", b'{"status": "\xff"}'),
    "metrics: truncated": _write("metrics.json", '{"status": "compl'),
    "metrics: unknown status": _write("metrics.json", '{"status": "\\u001b[31mfine"}'),
    "metrics: huge integer": _write("metrics.json", '{"status": "completed", "steps": '
                                                    + "9" * 5000 + "}"),
    "metrics: duplicate status": _write("metrics.json", '{"status": "fault", "status": '
                                                        '"completed"}'),
    "metrics: a FIFO": _special("metrics.json", "fifo"),
    "metrics: /dev/zero": _special("metrics.json", "zero"),
    "metrics: a folder": _special("metrics.json", "folder"),
    "samples: garbage": _write("samples.csv", "t,q_shoulder\nnot,numbers\n"),
    "samples: a FIFO": _special("samples.csv", "fifo"),
    "samples: not UTF-8": _write("samples.csv", b"\xff\xfe\x00\x01"),
    "session: garbage": _write("session.json", "{]"),
    "session: a FIFO": _special("session.json", "fifo"),
    "samples: missing": _remove("samples.csv"),
    "samples: empty": _write("samples.csv", ""),
    "samples: a folder": _special("samples.csv", "folder"),
    "samples: a symbolic link": _special("samples.csv", "link"),
    "samples: a row short": _edit("samples.csv", lambda text: text[:text.rstrip().rfind("\n")]
                                   + "\n"),
    "session: wrong schema": _edit("session.json", lambda text: text.replace(
        '"format_version": 1', '"format_version": "one"', 1)),
    "session: missing": _remove("session.json"),
    "metrics: steps -5": _edit("metrics.json", lambda text: re.sub(r'"steps": \d+',
                                                                    '"steps": -5', text)),
}


def damaged_runs(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    """One good run copied and damaged in each way of :data:`DAMAGED`."""
    import shutil

    good = _good_run(folder / ".." / "good-source")
    made = {}
    folder.mkdir(parents=True, exist_ok=True)
    for k, (case, damage) in enumerate(DAMAGED.items()):
        run = folder / f"2026-01-01T00-00-{k:02d}_damaged"
        shutil.copytree(good, run)
        damage(run)
        made[case] = run
    return made


def test_damaged_run_folders_are_listed_as_damaged_with_why(tmp_path):
    runs = damaged_runs(tmp_path / "runs")
    good = _good_run(tmp_path / "runs")
    for case, run in runs.items():
        info = run_state(run)  # never raises, never blocks
        assert info.label, case
        assert info.damaged and info.status == "damaged", case
        assert info.problem and "\n" not in info.problem and "\x1b" not in info.problem
    assert run_state(good).status in ("completed", "stopped") and not run_state(good).damaged
    assert len(list_run_folders(tmp_path / "runs")) == len(DAMAGED) + 1
    proc = cli("list", "--runs", str(tmp_path / "runs"), "--runs-limit", "100",
               "--sessions", str(tmp_path / "none"), timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("damaged:") == len(DAMAGED)
    assert f"{good.name}  {run_state(good).status} " in proc.stdout
    assert "\x1b" not in proc.stdout and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_report_of_a_damaged_run_is_one_line_never_a_traceback(tmp_path):
    runs = damaged_runs(tmp_path / "runs")
    for case, run in runs.items():
        proc = cli("report", str(run), timeout=120)
        if proc.returncode == 0:
            assert not case.startswith("metrics"), f"{case}: a report of damaged metrics"
            continue
        assert proc.returncode in (1, 2), (case, proc.stderr)
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, (case,
                                                                                 proc.stderr)
        assert "internal error" not in proc.stderr, (case, proc.stderr)


@pytest.mark.slow
def test_a_report_that_cannot_be_written_is_one_line(tmp_path):
    """Here the report's place is taken by a folder (a read-only folder would do, but
    not for root)."""
    from rehab_app.report import REPORT_FILE

    run = _good_run(tmp_path / "runs")
    (run / REPORT_FILE).mkdir()
    (run / REPORT_FILE / "keep").write_text("")
    proc = cli("report", str(run))
    assert proc.returncode == 1, proc.stderr
    assert "cannot write the report" in proc.stderr and proc.stderr.count("\n") == 1
    assert (run / REPORT_FILE / "keep").exists()


def test_damaged_runs_do_not_break_the_dashboards_list_or_downloads(tmp_path):
    runs = tmp_path / "runs"
    damaged_runs(runs)
    good = _good_run(runs)
    state = DashboardState(tmp_path / "sessions", runs, patient=DEMO)
    listed = {run.label: run for run in state.recent_runs(limit=None)}
    assert len(listed) == len(DAMAGED) + 1
    assert state.run_file(good.name, "metrics.json").startswith(b"{")
    for label, run in listed.items():
        for file in ("samples.csv", "metrics.json", "session.json"):
            try:
                state.run_file(label, file)
            except InvalidInputError as exc:
                assert not check_refusal(exc), exc.lines()
        if run.damaged:
            with pytest.raises(InvalidInputError, match="is damaged"):
                state.run_report(label)


# -- names -----------------------------------------------------------------------------------


def test_names_that_are_not_utf8_or_hold_escapes_are_shown_escaped(tmp_path):
    sessions = tmp_path / "sessions"
    sessions.mkdir()
    good = (SESSIONS / "gentle-elbow.json").read_bytes()
    for raw in (b"caf\xe9.json", b"\x1b[2Jclear.json", b"tab\there.json"):
        with open(os.fsencode(sessions) + b"/" + raw, "wb") as f:
            f.write(good)
    runs = tmp_path / "runs"
    run = _good_run(runs)
    os.rename(run, os.fsencode(runs) + b"/2026-01-01T00-00-00_caf\xe9")
    proc = cli("list", "--sessions", str(sessions), "--runs", str(runs), timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "caf\\xe9" in proc.stdout and "\\x1b[2Jclear" in proc.stdout
    assert "\x1b" not in proc.stdout and "\t" not in proc.stdout
    state = DashboardState(sessions, runs, patient=DEMO)
    names = [choice for choice in state.session_choices()]
    assert any("caf\\xe9" in n for n in names) and not any("\x1b" in n for n in names)
    (listed,) = state.recent_runs()
    assert listed.label.endswith("caf\\xe9")
    assert state.run_file(listed.label, "metrics.json").startswith(b"{")
