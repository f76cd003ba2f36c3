"""The dashboard's logic without a browser: the form, its validation, files, the runner.

Number inputs hold the text typed (a program's numbers are shown as text); who may give
commands is in tests/test_dashboard_control.py, how text is read in
tests/test_dashboard_form.py."""

from __future__ import annotations

import contextlib
import json
import math
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.field_values import read_number, read_numbers
from rehab_app.dashboard.fields import CUSTOM_SUBJECT, FIELDS, SUBJECT_PRESETS
from rehab_app.dashboard.library import BUILTIN_SESSION
from rehab_app.dashboard.state import STOP_REASON, DashboardState
from rehab_app.engine.runner import Status
from rehab_app.errors import InvalidInputError, SessionStateError, UnknownNameError
from rehab_app.files import MAX_JSON_BYTES
from rehab_app.protocols import FORMAT_VERSION, paper_reproduction
from rehab_app.recording import read_run
from rehab_app.session_files import load_session, session_from_data, session_to_json_data
from tests.dashboard_helpers import QUICK, SESSIONS, long_session, sessions_folder, wait_until


@pytest.fixture
def state(tmp_path):
    state = DashboardState(sessions_folder(tmp_path), tmp_path / "runs", patient=DEMO)
    yield state
    state.close("test teardown", wait_s=30)


def problems_of(state: DashboardState) -> list[str]:
    return [str(p) for p in state.validate().problems]


def data_of(state: DashboardState) -> dict:
    return session_to_json_data(state.valid_session())


# -- the form -----------------------------------------------------------------------------------


def test_the_default_form_is_the_papers_session(state):
    assert state.source == BUILTIN_SESSION
    assert data_of(state) == session_to_json_data(paper_reproduction())
    assert state.validate().problems == ()


def test_every_session_file_loads_into_the_form_unchanged(state):
    labels = state.session_choices()[1:]
    assert len(labels) == len(list(SESSIONS.glob("*.json"))) + 1
    for label in labels:
        state.load_choice(label)
        expected = load_session(state.sessions_dir / f"{label}.json")
        assert data_of(state) == session_to_json_data(expected), label


INVALID_VALUES = [
    # (input, value, field path named, part of what is allowed)
    ("elbow.period_s", 2.0, "protocol.elbow.period_s", "peak speed"),
    ("elbow.period_s", 0.5, "protocol.elbow.period_s", "greater than or equal to 1"),
    ("elbow.period_s", math.inf, "protocol.elbow.period_s", "is not a number"),
    ("elbow.period_s", -math.inf, "protocol.elbow.period_s", "is not a number"),
    ("elbow.period_s", "inf", "protocol.elbow.period_s", "is not a number"),
    ("elbow.period_s", "1e999", "protocol.elbow.period_s", "is too large a number"),
    ("elbow.period_s", 1e308, "protocol.elbow.period_s", "less than or equal to 600"),
    ("elbow.period_s", "0,5", "protocol.elbow.period_s", "greater than or equal to 1"),
    ("elbow.period_s", "ten", "protocol.elbow.period_s", "is not a number"),
    ("elbow.period_s", "", "protocol.elbow.period_s", "is empty"),
    ("elbow.period_s", "1,000.5", "protocol.elbow.period_s", "not both"),
    ("elbow.to_deg", 170.0, "protocol.elbow.range_deg[1]", "elbow joint limits [-5, 145]"),
    ("elbow.to_deg", "170,5", "protocol.elbow.range_deg[1]", "elbow joint limits [-5, 145]"),
    ("elbow.to_deg", math.nan, "protocol.elbow.range_deg[1]", "is not a number"),
    ("elbow.to_deg", "nan", "protocol.elbow.range_deg[1]", "is not a number"),
    ("shoulder.from_deg", -40.0, "protocol.shoulder.range_deg[0]", "[-30, 150]"),
    ("shoulder.from_deg", 1e300, "protocol.shoulder.range_deg[0]", "joint limits"),
    ("elbow.repetitions", 0.0, "protocol.elbow.repetitions", "greater than or equal to 1"),
    ("elbow.repetitions", -3.0, "protocol.elbow.repetitions", "greater than or equal to 1"),
    ("elbow.repetitions", 2.5, "protocol.elbow.repetitions", "integer"),
    ("elbow.ramp_s", 20.0, "protocol.elbow", "ramp_s 20 s is too long"),
    ("elbow.hold_s", -1.0, "protocol.elbow.hold_s", "greater than or equal to 0"),
    ("aitsmc.p", 8.0, "controller.gains.p", "odd integer"),
    ("aitsmc.p", 5.0, "controller.gains", "p must be greater than q"),
    ("aitsmc.q", 11.0, "controller.gains", "p must be greater than q"),
    ("aitsmc.epsilon", 0.0, "controller.gains.epsilon", "greater than 0"),
    ("aitsmc.epsilon", -0.1, "controller.gains.epsilon", "greater than 0"),
    ("aitsmc.alpha", (0.0, 3.0), "controller.gains.alpha[0]", "greater than 0"),
    ("aitsmc.beta", (-1.0, -1.0), "controller.gains.beta", "greater than 0"),
    ("aitsmc.gamma_M", (1e9, 1.0), "controller.gains.gamma_M[0]", "less than or equal to"),
    ("aitsmc.alpha", "0; 3", "controller.gains.alpha[0]", "greater than 0"),
    ("aitsmc.alpha", "1; 2; 3", "controller.gains.alpha", "one value, or one per joint"),
    ("aitsmc.gamma_theta", "ten", "controller.gains.gamma_theta", "separate them with ';'"),
    ("aitsmc.gamma_theta", "1; 2", "controller.gains.gamma_theta", "one value or six"),
    ("aitsmc.gamma_theta", (1.0, 2.0), "controller.gains.gamma_theta", "one value or six"),
    ("subject.height_m", 3.0, "subject.height_m", "less than or equal to 2.1"),
    ("subject.mass_kg", 0.0, "subject.mass_kg", "greater than or equal to 35"),
]


@pytest.mark.parametrize(("key", "value", "path", "allowed"), INVALID_VALUES)
def test_an_invalid_value_is_named_with_its_field_value_and_what_is_allowed(
    state, key, value, path, allowed
):
    state.set_value(key, value)
    validation = state.validate()
    assert not validation.valid
    matching = [p for p in validation.problems if p.field == path]
    assert matching, f"no problem names {path}: {problems_of(state)}"
    text = str(matching[0])
    assert allowed in text
    assert any(shown in text for shown in _shown(value)), f"{text!r} does not show {value!r}"


def _shown(value) -> list[str]:
    """Ways a value may be written in a message (text as typed, or as the numbers read)."""
    out = []
    values = value if isinstance(value, tuple) else (value,)
    if isinstance(value, str):
        out.append(repr(value))
        with contextlib.suppress(ValueError):
            numbers = [read_number(value)] if ";" not in value else read_numbers(value)
            out.append(repr(numbers))
            values = tuple(numbers)
    if len(values) > 1:
        out.append(repr(list(values)))
    for v in values:
        out.append(repr(v))
        if isinstance(v, float) and math.isfinite(v):
            out.append(f"{v:g}")
            if v.is_integer():
                out.append(str(int(v)))
    return out


def test_fixing_the_value_makes_the_form_valid_again(state):
    state.set_value("elbow.period_s", 2.0)
    assert not state.validate().valid
    state.set_value("elbow.period_s", 10.0)
    assert state.validate().valid
    state.set_value("elbow.period_s", "ten")
    assert not state.validate().valid
    state.set_value("elbow.period_s", "10,5")
    assert state.valid_session().protocol.elbow.period_s == 10.5


def test_inputs_hold_text_and_numbers_from_programs_are_shown_as_text(state):
    assert state.value("elbow.period_s") == "10"
    assert state.value("elbow.moves") is True
    assert state.value("controller.name") == "aitsmc"
    state.set_value("elbow.period_s", 12.5)
    assert state.value("elbow.period_s") == "12.5"
    state.set_value("elbow.repetitions", 2)
    assert state.value("elbow.repetitions") == "2"
    state.set_value("pd-gravity.kp_nm_per_rad", (100.0, 50.0))
    assert state.value("pd-gravity.kp_nm_per_rad") == "100; 50"
    assert all(isinstance(v, str) for k, v in state.values().items()
               if FIELDS[k].kind.value in ("number", "integer", "per_joint", "numbers"))


def test_gains_of_the_selected_controller_only_are_validated(state):
    state.set_value("pd-gravity.kp_nm_per_rad", (0.0, 80.0))
    assert state.validate().valid, "aitsmc is selected: pd-gravity's gains are not used"
    state.set_value("controller.name", "pd-gravity")
    assert "controller.gains.kp_nm_per_rad[0]" in [p.field for p in state.validate().problems]


def test_severity_applies_to_the_pathological_conditions_only(state):
    state.set_value("condition.severity", -1.0)
    assert state.validate().valid, "relaxed has no severity"
    state.set_value("condition.kind", "spastic")
    assert [p.field for p in state.validate().problems] == ["condition.severity"]
    state.set_value("condition.severity", 2.0)
    session = state.valid_session()
    assert session.condition.kind == "spastic" and session.condition.severity == 2.0


def test_an_unknown_controller_or_condition_is_a_problem_not_a_crash(state):
    state.set_value("controller.name", "bang-bang")
    state.set_value("condition.kind", "sleepy")
    fields = {p.field for p in state.validate().problems}
    assert {"controller.name", "condition.kind"} <= fields


def test_an_unknown_input_is_refused(state):
    with pytest.raises(UnknownNameError):
        state.set_value("protocol.wrist.period_s", 1.0)


NUMERIC_KEYS = sorted(k for k, f in FIELDS.items()
                      if f.kind.value in ("number", "integer") and not k.startswith(
                          ("itsm.", "pd-gravity.", "computed-torque.", "smc.", "aitsmc-paper.")))


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(NUMERIC_KEYS),
       value=st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**30, 10**30))
def test_any_number_in_any_input_is_accepted_or_named_never_a_crash(state, key, value):
    state.set_value(key, value)
    validation = state.validate()
    if validation.valid:
        session = validation.session
        assert session_from_data(session_to_json_data(session)) == session
    else:
        for problem in validation.problems:
            assert problem.field and problem.allowed
    state.load(paper_reproduction(), BUILTIN_SESSION)


def test_a_joint_can_be_held_and_moved_again(state):
    state.set_value("shoulder.moves", False)
    assert state.valid_session().protocol.shoulder is None
    state.set_value("shoulder.moves", True)
    assert state.valid_session().protocol.shoulder == paper_reproduction().protocol.shoulder


def test_a_subject_preset_fills_the_numbers_and_editing_them_makes_it_custom(state):
    name, subject = list(SUBJECT_PRESETS.items())[1]
    revision = state.form_revision
    state.set_value("subject.preset", name)
    assert state.form_revision > revision, "the GUI must copy the numbers back"
    assert state.valid_session().subject == subject
    state.set_value("subject.mass_kg", subject.mass_kg + 1.0)
    assert state.value("subject.preset") == CUSTOM_SUBJECT


def test_reset_gains_restores_the_papers_defaults(state):
    state.set_value("aitsmc.epsilon", 0.5)
    state.set_value("aitsmc.p", 11.0)
    state.reset_gains("aitsmc")
    assert state.valid_session().controller == paper_reproduction().controller


# -- session files ------------------------------------------------------------------------------


def test_the_dropdown_offers_the_builtin_and_the_valid_files(state, tmp_path):
    (state.sessions_dir / "broken.json").write_text("{not json")
    state.refresh_session_files()
    choices = state.session_choices()
    assert choices[0] == BUILTIN_SESSION
    assert QUICK in choices and "gentle-elbow" in choices and "broken" not in choices
    assert state.invalid_files == ("broken.json",)


def test_loading_a_file_shows_its_session(state):
    state.load_choice(QUICK)
    assert state.source == QUICK
    assert state.valid_session() == load_session(state.sessions_dir / f"{QUICK}.json")
    assert state.value("shoulder.moves") is False


def test_an_unknown_dropdown_entry_is_refused(state):
    with pytest.raises(UnknownNameError):
        state.load_choice("../../etc/passwd")


def _upload_cases():
    good = json.loads((SESSIONS / "gentle-elbow.json").read_text())
    newer = {**good, "format_version": FORMAT_VERSION + 1}
    unknown = {**good, "protocol": {**good["protocol"], "speed": 3}}
    return [
        ("not JSON", b"\x89PNG\r\n\x1a\n\x00\x00", "UTF-8"),
        ("malformed JSON", b'{"format_version": 1,', "valid JSON"),
        ("NaN literal", b'{"format_version": NaN}', "finite number"),
        ("not an object", b"[1, 2, 3]", "JSON object"),
        ("newer format", json.dumps(newer).encode(), "newer than this software"),
        ("unknown field", json.dumps(unknown).encode(), "protocol.speed"),
        ("too fast", json.dumps({**good, "protocol": {**good["protocol"], "elbow": {
            **good["protocol"]["elbow"], "period_s": 1.5}}}).encode(), "peak speed"),
    ]


@pytest.mark.parametrize(("case", "content", "message"), _upload_cases(),
                         ids=[c[0] for c in _upload_cases()])
def test_an_invalid_upload_changes_nothing_and_says_why(state, case, content, message):
    before = data_of(state)
    revision = state.edit_revision
    with pytest.raises(InvalidInputError) as info:
        state.load_upload("upload.json", content)
    assert message in str(info.value)
    assert "\n" not in str(info.value), "one line for the notification"
    assert data_of(state) == before and state.edit_revision == revision


def test_a_50_mb_upload_is_rejected_by_size_before_parsing(state, monkeypatch):
    def parse_json(*args, **kwargs):
        raise AssertionError("a file over the size limit must not be parsed")

    monkeypatch.setattr("rehab_app.dashboard.library.parse_json", parse_json)
    content = b" " * (50 * 1024 * 1024)
    with pytest.raises(InvalidInputError) as info:
        state.load_upload("huge.json", content)
    assert f"at most {MAX_JSON_BYTES} bytes" in str(info.value)
    assert str(len(content)) in str(info.value)


def test_a_valid_upload_is_loaded(state):
    content = (SESSIONS / "spastic-elbow.json").read_bytes()
    session = state.load_upload("spastic.json", content)
    assert state.valid_session() == session
    assert state.value("condition.kind") == "spastic"
    assert state.source == "upload spastic.json"


def test_export_is_the_validated_session(state):
    state.set_value("elbow.repetitions", 2.0)
    name, content = state.export()
    assert name == "paper-reproduction.json"
    exported = session_from_data(json.loads(content))
    assert exported == state.valid_session() and exported.protocol.elbow.repetitions == 2


def test_save_as_writes_a_valid_file_and_offers_it(state):
    state.set_value("elbow.repetitions", 2.0)
    path = state.save_as("my-elbow")
    assert path == (state.sessions_dir / "my-elbow.json").resolve()
    assert load_session(path) == state.valid_session()
    assert "my-elbow" in state.session_choices()
    assert state.session_name == "my-elbow"


def test_save_as_refuses_to_overwrite_without_confirmation(state):
    path = state.save_as("twice")
    first = path.read_bytes()
    state.set_value("elbow.repetitions", 2.0)
    with pytest.raises(FileExistsError):
        state.save_as("twice")
    assert path.read_bytes() == first
    state.save_as("twice", overwrite=True)
    assert load_session(path).protocol.elbow.repetitions == 2


@pytest.mark.parametrize(("name", "saved"), [
    ("../../escape", "escape"),
    ("/etc/passwd", "etc-passwd"),
    ("a/b\\c", "a-b-c"),
    ("Mme Dupont coude séance 1", "Mme-Dupont-coude-seance-1"),
    ("リハビリ", "session"),
    ("con", "session"),
    ("LPT1.json", "session"),
    ("  spaces and * ? < > | : \"  ", "spaces-and"),
    ("..", "session"),
])
def test_save_as_names_stay_inside_the_sessions_folder(state, tmp_path, name, saved):
    path = state.save_as(name)
    folder = state.sessions_dir.resolve()
    assert path.parent == folder
    assert path.name == f"{saved}.json"
    files = [p.resolve() for p in tmp_path.rglob("*")
             if p.is_file() and p.relative_to(tmp_path).parts[0] != "clinic"]
    assert all(p.parent == folder for p in files), files


def test_save_as_of_an_invalid_form_writes_nothing(state):
    state.set_value("elbow.period_s", 1.0)
    with pytest.raises(InvalidInputError):
        state.save_as("bad")
    assert not (state.sessions_dir / "bad.json").exists()


# -- the runner ---------------------------------------------------------------------------------


@pytest.fixture
def running(state):
    """A long live session started by the operator, screen 1 (client 0); screen 2
    (client 1) watches."""
    state.connect(0)
    state.connect(1)
    state.load(long_session(), "test", by=0)
    runner = state.start(by=0)
    # Under load the session's process can start late: a session that did not start must
    # fail here, saying so, not later in a test about something else.
    assert runner.status is Status.RUNNING and runner.run_dir is not None, (
        f"the session did not start: {runner.status.value}, {runner.reason}")
    yield state, runner
    state.emergency_stop(reason="test teardown")
    runner.wait(timeout=30)


def test_a_second_start_is_refused_and_only_one_session_runs(running):
    state, runner = running
    with pytest.raises(SessionStateError, match=r"already running \(started from screen 1\)"):
        state.start(by=1)
    with pytest.raises(SessionStateError, match=r"already running \(started from screen 1\)"):
        state.start(by=0)
    with pytest.raises(SessionStateError, match=r"already running"):
        state.start()
    assert state.runner is runner and state.started_by == 0
    assert state.shows_run and state.run_revision == 1
    assert state.shown_revision == 2, "bumped by the load and by the start"


@pytest.mark.slow
def test_starts_from_two_threads_at_once_give_exactly_one_session(state):
    state.connect(0)
    state.load(long_session(), "test")
    barrier = threading.Barrier(2)
    outcomes: list[str] = []

    def click(by: int | None) -> None:
        barrier.wait()
        try:
            state.start(by=by)
            outcomes.append("started")
        except SessionStateError:
            outcomes.append("refused")

    threads = [threading.Thread(target=click, args=(by,)) for by in (0, None)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert sorted(outcomes) == ["refused", "started"]
    finally:
        state.emergency_stop(reason="test")
        state.runner.wait(timeout=30)
    assert len(list(state.runs_dir.iterdir())) == 1


@pytest.mark.slow
def test_the_form_is_locked_while_a_session_runs(running):
    state, _ = running
    before = state.values()
    revision = state.form_revision
    assert state.locked
    assert state.set_value("elbow.period_s", "20", by=0) is False
    assert state.set_value("elbow.period_s", 20.0) is False
    assert state.values() == before
    assert state.form_revision > revision, "the GUI must put the refused value back"
    for command in (
        lambda: state.load(paper_reproduction(), BUILTIN_SESSION, by=0),
        lambda: state.load(paper_reproduction(), BUILTIN_SESSION),
        lambda: state.load_choice(QUICK, by=0),
        lambda: state.reset_gains("aitsmc", by=0),
        lambda: state.load_upload("x.json", (SESSIONS / "gentle-elbow.json").read_bytes(),
                                  by=0),
        lambda: state.save_as("while-running", by=0),
    ):
        with pytest.raises(SessionStateError, match="while a session is running"):
            command()
    assert state.values() == before
    assert not (state.sessions_dir / "while-running.json").exists()


@pytest.mark.slow
def test_the_form_unlocks_when_the_session_ends(running):
    state, runner = running
    shown = state.shown_revision
    assert state.shows_run
    assert state.stop("test", by=0)
    assert runner.wait(timeout=30) is not None
    assert not state.locked
    assert state.shows_run, "the last session stays on screen after it ends"
    assert state.set_value("elbow.period_s", "20", by=0) is True
    state.load(paper_reproduction(), BUILTIN_SESSION, by=0)
    assert not state.shows_run, "loading another session clears the last one from view"
    assert state.shown_revision > shown


def test_a_refused_start_leaves_what_the_screens_show(state):
    shown = state.shown_revision
    state.set_value("aitsmc.p", "4")
    with pytest.raises(InvalidInputError):
        state.start()
    assert state.shown_revision == shown and not state.shows_run
    state.load(paper_reproduction(), BUILTIN_SESSION)
    assert state.shown_revision == shown + 1


def test_an_invalid_form_does_not_start(state):
    state.set_value("aitsmc.p", 4.0)
    with pytest.raises(InvalidInputError, match=r"controller\.gains\.p"):
        state.start()
    assert state.runner is None


@pytest.mark.slow
def test_gains_applied_live_reach_the_running_controller_and_its_record(running):
    state, runner = running
    controller = runner.session.controller.name
    epsilon = f"{controller}.epsilon"
    assert epsilon in state.live_gain_keys
    assert f"{controller}.nominal_mismatch" not in state.live_gain_keys, "not a gain"
    with pytest.raises(SessionStateError, match="while a session is running"):
        state.reset_gains(controller, by=0)
    assert state.set_value("elbow.period_s", "20", by=0) is False, "the rest stays locked"
    assert state.set_value(epsilon, "0,2", by=0) is True
    assert state.set_value(epsilon, "0.3", by=1) is False, "a viewer's edit is refused"
    with pytest.raises(SessionStateError, match="only the operator can apply the gains"):
        state.apply_live_gains(by=1)
    applied = state.apply_live_gains(by=0)
    assert applied.epsilon == 0.2
    with pytest.raises(SessionStateError, match="the gains the session runs with"):
        state.apply_live_gains(by=0)

    state.set_value(epsilon, "-1", by=0)  # refused like at Start, at its input
    with pytest.raises(InvalidInputError, match=r"controller\.gains\.epsilon"):
        state.apply_live_gains(by=0)
    assert any(p.field == "controller.gains.epsilon" for p in state.validate().problems)

    state.stop(by=0)
    result = runner.wait(timeout=30)
    assert result is not None
    events = [e for e in read_run(runner.run_dir).metrics.events if e["kind"] == "gains"]
    assert [e["source"] for e in events] == ["screen 1", "screen 1"]
    assert events[0]["detail"] == (
        "changed live from screen 1: ε boundary layer (rad/s) 0.01 → 0.2")
    # The loop's own event: the controller took them (every gain, as JSON).
    assert json.loads(events[1]["detail"]) == applied.model_dump(mode="json")
    assert not state.live_gain_keys, "nothing is editable live once the session ended"


@pytest.mark.slow
def test_emergency_stop_records_stopped_and_the_reason(running):
    state, runner = running
    assert state.emergency_stop(by=0, reason="the patient said stop")
    result = runner.wait(timeout=30)
    assert result is not None and result.status.value == "stopped"
    metrics = read_run(runner.run_dir).metrics
    assert metrics.status == "stopped"
    assert metrics.stop_reason == "the patient said stop (screen 1)"
    assert not state.emergency_stop(by=1, reason="again"), "nothing left to stop"
    assert state.latch is not None and state.latch.by == 0


@pytest.mark.slow
def test_pause_and_resume_are_commands_of_the_running_session(running):
    state, runner = running
    assert state.pause(by=0)
    assert state.pause_requested
    wait_until(lambda: runner.status == Status.PAUSED, what="the pause ramp")
    assert not state.pause(by=0), "already paused"
    assert state.resume(by=0)
    assert not state.pause_requested
    wait_until(lambda: runner.status == Status.RUNNING, what="resume")


@pytest.mark.slow
def test_run_files_are_looked_up_never_joined(running):
    state, runner = running
    state.stop(by=0)
    runner.wait(timeout=30)
    assert read_run(runner.run_dir).metrics.stop_reason == STOP_REASON
    name = runner.run_dir.name
    assert state.run_file(name, "metrics.json") == (runner.run_dir / "metrics.json").read_bytes()
    samples = state.run_file(name, "samples.csv")
    assert samples == (runner.run_dir / "samples.csv").read_bytes()
    header = samples.split(b"\n", 1)[0].split(b",")
    assert header[0] == b"t" and b"q_d_shoulder" in header
    with pytest.raises(InvalidInputError):
        state.run_file("../sessions", "metrics.json")
    with pytest.raises(UnknownNameError):
        state.run_file(name, "../../etc/passwd")
