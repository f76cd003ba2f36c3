"""The form: number inputs keep the text typed, which is read when the session is built.

A decimal comma is a decimal point, lists are separated by ``;`` (or spaces), and text
that is not a number is a problem of its field: the session cannot be built or started.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.field_values import (
    TEXT_KINDS,
    read_number,
    read_numbers,
    show_number,
    show_numbers,
)
from rehab_app.dashboard.fields import CUSTOM_SUBJECT, FIELDS, GAIN_FIELDS, SUBJECT_PRESETS, Kind
from rehab_app.dashboard.form import Form
from rehab_app.dashboard.state import DashboardState
from rehab_app.errors import InvalidInputError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import paper_reproduction
from tests.dashboard_helpers import QUICK, SESSIONS, sessions_folder


@pytest.fixture
def form() -> Form:
    return Form(paper_reproduction())


@pytest.fixture
def state(tmp_path):
    state = DashboardState(sessions_folder(tmp_path), tmp_path / "runs", patient=DEMO)
    yield state
    state.close("test teardown", wait_s=30)


def problems(form: Form) -> list[str]:
    return [str(p) for p in form.validate().problems]


def text_fields() -> list[str]:
    """Every input that is a text box read as number(s)."""
    return sorted(k for k, f in FIELDS.items() if f.kind in TEXT_KINDS)


def use(form: Form, key: str) -> None:
    """Make ``key``'s input count: select its controller, a condition with a severity,
    move its joint."""
    head = key.split(".")[0]
    if head in CONTROLLER_NAMES:
        form.set_value("controller.name", head)
    if head in JOINT_NAMES:
        form.set_value(f"{head}.moves", True)
    if key == "condition.severity":
        form.set_value("condition.kind", "spastic")


# -- reading numbers ------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "number"), [
    ("10", 10.0),
    ("9,5", 9.5),
    ("9.5", 9.5),
    ("−5", -5.0),  # a real minus sign (U+2212), as a phone's keyboard types it
    ("-5", -5.0),
    ("+5", 5.0),
    ("5e-3", 0.005),
    ("5E-3", 0.005),
    ("1e−3", 0.001),
    ("2,5e2", 250.0),
    ("  7 ", 7.0),
    (".5", 0.5),
    ("1e308", 1e308),
])
def test_a_number_is_read_with_a_decimal_point_or_a_decimal_comma(text, number):
    assert read_number(text) == number


@pytest.mark.parametrize(("text", "why"), [
    ("1,000.5", "is not a number: use a decimal point or a decimal comma, not both"),
    ("1.000,5", "is not a number: use a decimal point or a decimal comma, not both"),
    ("1.2.3", "is not a number"),
    ("1,2,3", "is not a number"),
    ("abc", "is not a number"),
    ("", "is empty: type a number"),
    ("   ", "is empty: type a number"),
    ("inf", "is not a number"),
    ("-inf", "is not a number"),
    ("Infinity", "is not a number"),
    ("nan", "is not a number"),
    ("1e999", "is too large a number"),
    ("-1e999", "is too large a number"),
    ("1 000", "is not a number"),
    ("1_000", "is not a number"),
    ("٧٠", "is not a number (type the digits 0-9)"),
    ("７０", "is not a number (type the digits 0-9)"),
    ("1٫5", "is not a number"),
    ("0x10", "is not a number"),
    ("5 kg", "is not a number"),
    ("--5", "is not a number"),
    ("e5", "is not a number"),
])
def test_text_that_is_not_a_number_is_refused_saying_why(text, why):
    with pytest.raises(ValueError) as info:
        read_number(text)
    assert str(info.value).startswith(why)


@pytest.mark.parametrize(("text", "numbers"), [
    ("80; 40", [80.0, 40.0]),
    ("80;40", [80.0, 40.0]),
    ("80 40", [80.0, 40.0]),
    ("80", [80.0]),
    ("80;", [80.0]),
    ("1.5; 2.5", [1.5, 2.5]),
    ("1; 2; 3; 4; 5; 6", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
])
def test_lists_are_separated_by_semicolons_or_spaces(text, numbers):
    assert read_numbers(text) == numbers


@pytest.mark.parametrize("text", ["80, 40", "80 ,40", "1,2,3", "1,5; 2,5", "0,5"])
def test_a_comma_in_a_list_is_refused_as_ambiguous(text):
    """A comma in a list could separate values or be a decimal comma: neither is guessed."""
    with pytest.raises(ValueError, match="is ambiguous: in a list, separate the values "
                                         "with ';'"):
        read_numbers(text)


def test_a_list_of_words_is_refused_with_the_semicolon_hint():
    with pytest.raises(ValueError, match="separate them with ';'"):
        read_numbers("80; forty")


def test_an_empty_list_says_so():
    for text in ("", " ", ";", " ; "):
        with pytest.raises(ValueError, match="is empty"):
            read_numbers(text)


# -- showing numbers ------------------------------------------------------------------------------


@pytest.mark.parametrize(("number", "text"), [
    (170.0, "170"), (170, "170"), (-5.0, "-5"), (0.1, "0.1"), (1e-5, "1e-05"),
    (2.5, "2.5"), (1e20, "1e+20"), (0.0, "0"),
])
def test_numbers_are_shown_compactly(number, text):
    assert show_number(number) == text


def test_lists_are_shown_separated_by_semicolons():
    assert show_numbers([150.0, 80.0]) == "150; 80"
    assert show_numbers((0.5,)) == "0.5"
    assert show_numbers(3.0) == "3"


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_a_shown_number_reads_back_exactly(x):
    text = show_number(x)
    assert read_number(text) == x
    assert read_number(text.replace(".", ",")) == x, "the same with a decimal comma"


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=6))
def test_a_shown_list_reads_back_exactly(values):
    assert read_numbers(show_numbers(values)) == values


# -- the form keeps the text typed ----------------------------------------------------------------


def test_a_decimal_comma_is_used_and_shown_as_typed(form):
    assert form.set_value("elbow.period_s", "9,5")
    assert form.value("elbow.period_s") == "9,5", "the input shows what was typed"
    session = form.validate().session
    assert session is not None, problems(form)
    assert session.protocol.elbow.period_s == 9.5


def test_a_unicode_minus_and_an_exponent_are_used(form):
    form.set_value("elbow.from_deg", "−2")
    form.set_value("aitsmc.epsilon", "5e-3")
    session = form.validate().session
    assert session is not None, problems(form)
    assert session.protocol.elbow.range_deg[0] == -2.0
    assert session.controller.gains.epsilon == 0.005
    assert form.value("elbow.from_deg") == "−2"


def test_a_whole_number_typed_with_decimals_is_an_integer(form):
    form.set_value("elbow.repetitions", "2,0")
    session = form.validate().session
    assert session is not None, problems(form)
    assert session.protocol.elbow.repetitions == 2
    assert isinstance(session.protocol.elbow.repetitions, int)


@pytest.mark.parametrize(("value", "shown"), [
    (12.5, "12.5"), (12, "12"), (12.0, "12"), (1e-5, "1e-05"),
])
def test_a_number_set_by_a_program_is_shown_as_text(form, value, shown):
    form.set_value("elbow.period_s", value)
    assert form.value("elbow.period_s") == shown


def test_a_list_set_by_a_program_is_shown_as_text(form):
    form.set_value("pd-gravity.kp_nm_per_rad", (120.0, 60.0))
    assert form.value("pd-gravity.kp_nm_per_rad") == "120; 60"
    form.set_value("controller.name", "pd-gravity")
    assert form.validate().session.controller.gains.kp_nm_per_rad == (120.0, 60.0)


@pytest.mark.parametrize("text", ["abc", "", "inf", "1e999", "1,000.5", "1.2.3", "True"])
def test_text_that_is_not_a_number_names_the_field_and_the_text(form, text):
    form.set_value("elbow.period_s", text)
    validation = form.validate()
    assert not validation.valid and validation.session is None
    assert [(p.field, p.value) for p in validation.problems] == [
        ("protocol.elbow.period_s", text)]
    assert repr(text) in str(validation.problems[0])


@pytest.mark.parametrize("key", text_fields())
def test_every_number_input_holding_text_makes_the_form_invalid_naming_its_path(form, key):
    use(form, key)
    assert form.validate().valid, problems(form)
    form.set_value(key, "twelve")
    validation = form.validate()
    assert not validation.valid
    assert [(p.field, p.value) for p in validation.problems] == [(FIELDS[key].path, "twelve")]
    assert problems(form)[0].startswith(f"{FIELDS[key].path} = 'twelve': ")


@pytest.mark.parametrize("key", ["elbow.period_s", "elbow.repetitions", "aitsmc.alpha",
                                 "aitsmc.gamma_theta", "subject.mass_kg"])
def test_a_session_cannot_start_with_text_that_is_not_a_number(state, key):
    state.set_value(key, "1,2,3")
    with pytest.raises(InvalidInputError) as info:
        state.start()
    assert FIELDS[key].path in str(info.value) and "'1,2,3'" in str(info.value)
    assert state.runner is None and not state.locked
    with pytest.raises(InvalidInputError):
        state.export()
    with pytest.raises(InvalidInputError):
        state.save_as("unreadable")
    assert not (state.sessions_dir / "unreadable.json").exists()


PRINTABLE_NUMBERISH = st.text(alphabet="0123456789.,;-−+eE x", max_size=16)


@settings(max_examples=200, deadline=None)
@given(key=st.sampled_from([k for k in text_fields()
                            if not k.startswith(("itsm.", "smc.", "pd-gravity.",
                                                 "computed-torque.", "aitsmc-paper."))]),
       text=PRINTABLE_NUMBERISH | st.text(max_size=12))
def test_any_text_in_any_number_input_is_used_or_named_never_a_crash(key, text):
    form = Form(paper_reproduction())
    use(form, key)
    form.set_value(key, text)
    assert form.value(key) == text
    validation = form.validate()
    for problem in validation.problems:
        assert problem.field and problem.allowed
    if validation.valid:
        return
    field = FIELDS[key]
    reader = read_number if field.kind in (Kind.NUMBER, Kind.INTEGER) else read_numbers
    try:
        reader(text)
    except ValueError:
        assert [(p.field, p.value) for p in validation.problems] == [(field.path, text)]


# -- list inputs ----------------------------------------------------------------------------------


@pytest.fixture
def pd(form) -> Form:
    form.set_value("controller.name", "pd-gravity")
    return form


@pytest.mark.parametrize("text", ["80; 40", "80;40", "80 40", "  80 ;  40 ", "80.0; 40.0"])
def test_a_gain_per_joint_is_two_numbers_separated_by_a_semicolon_or_a_space(pd, text):
    pd.set_value("pd-gravity.kp_nm_per_rad", text)
    session = pd.validate().session
    assert session is not None, problems(pd)
    assert session.controller.gains.kp_nm_per_rad == (80.0, 40.0)
    assert pd.value("pd-gravity.kp_nm_per_rad") == text


@pytest.mark.parametrize("text", ["80, 40", "80 ,40", "80,40"])
def test_a_gain_per_joint_with_a_comma_is_refused_not_guessed(pd, text):
    """'80,40' could be two gains or 80.4: the field is marked, nothing is used."""
    pd.set_value("pd-gravity.kp_nm_per_rad", text)
    validation = pd.validate()
    assert not validation.valid
    (problem,) = validation.problems
    assert problem.field == "controller.gains.kp_nm_per_rad" and problem.value == text
    assert "separate the values with ';'" in problem.allowed


def test_one_value_is_used_for_both_joints(pd):
    pd.set_value("pd-gravity.kp_nm_per_rad", "80")
    gains = pd.validate().session.controller.gains
    assert gains.kp_nm_per_rad in (80.0, (80.0, 80.0))
    pd.set_value("pd-gravity.kp_nm_per_rad", "80; 80")
    assert pd.validate().session.controller.gains.kp_nm_per_rad in (80.0, (80.0, 80.0))


@pytest.mark.parametrize("text", ["80; 40; 20", "1 2 3"])
def test_three_values_for_two_joints_are_refused(pd, text):
    pd.set_value("pd-gravity.kp_nm_per_rad", text)
    validation = pd.validate()
    assert not validation.valid
    (problem,) = validation.problems
    assert problem.field == "controller.gains.kp_nm_per_rad" and problem.value == text
    assert "one value, or one per joint (shoulder; elbow)" in problem.allowed


@pytest.mark.parametrize(("text", "expected"), [
    ("5", 5.0),
    ("1; 2; 3; 4; 5; 6", (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)),
    ("1 2 3 4 5 6", (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)),
])
def test_gamma_theta_is_one_value_or_six(form, text, expected):
    form.set_value("aitsmc.gamma_theta", text)
    session = form.validate().session
    assert session is not None, problems(form)
    assert session.controller.gains.gamma_theta == expected


def test_gamma_theta_with_two_values_is_refused(form):
    form.set_value("aitsmc.gamma_theta", "1; 2")
    fields = [p.field for p in form.validate().problems]
    assert fields == ["controller.gains.gamma_theta"]
    assert "one value or six" in problems(form)[0]


def test_the_hints_of_list_inputs_say_to_separate_with_semicolons():
    lists = [f for fields in GAIN_FIELDS.values() for f in fields if f.kind is Kind.NUMBERS]
    assert lists
    for field in lists:
        assert "comma" not in (field.hint or ""), (field.key, field.hint)
        assert "';'" in (field.hint or ""), (field.key, field.hint)


# -- unsaved changes ------------------------------------------------------------------------------


def test_nothing_is_unsaved_after_loading(form):
    assert not form.dirty
    form.set_value("elbow.period_s", "12")
    assert form.dirty
    form.load(paper_reproduction())
    assert not form.dirty


@pytest.mark.parametrize("typed", ["10", "10.0", "10,0", "1e1", " 10 ", "10.", 10.0])
def test_editing_back_to_an_equal_number_typed_differently_is_not_a_change(form, typed):
    assert form.value("elbow.period_s") == "10"
    form.set_value("elbow.period_s", "11")
    assert form.dirty
    form.set_value("elbow.period_s", typed)
    assert not form.dirty, f"{typed!r} is the 10 s that was loaded"


def test_an_integer_typed_with_decimals_is_not_a_change(form):
    form.set_value("elbow.repetitions", "3,0")
    assert not form.dirty
    form.set_value("elbow.repetitions", "4")
    assert form.dirty


def test_a_list_typed_differently_is_not_a_change(form):
    form.set_value("controller.name", "pd-gravity")
    form.load(form.validate().session)
    assert form.value("pd-gravity.kp_nm_per_rad") == "150; 80"
    form.set_value("pd-gravity.kp_nm_per_rad", "150.0 80")
    assert not form.dirty
    form.set_value("pd-gravity.kp_nm_per_rad", "150; 81")
    assert form.dirty


def test_text_that_is_not_a_number_is_an_unsaved_change(form):
    form.set_value("elbow.period_s", "ten")
    assert form.dirty


def test_switching_the_controller_away_and_back_is_not_a_change(form):
    form.set_value("controller.name", "smc")
    assert form.dirty
    form.set_value("controller.name", "aitsmc")
    assert not form.dirty


def test_nothing_is_unsaved_after_save_as_or_loading_a_file(state):
    assert not state.unsaved
    state.set_value("elbow.repetitions", "2")
    assert state.unsaved
    state.save_as("two-reps")
    assert not state.unsaved
    assert state.session_name == "two-reps"
    state.set_value("elbow.repetitions", "2,0")
    assert not state.unsaved, "the saved 2 typed differently"
    state.set_value("elbow.repetitions", "3")
    assert state.unsaved
    state.load_choice(QUICK)
    assert not state.unsaved
    state.load_upload("spastic.json", (SESSIONS / "spastic-elbow.json").read_bytes())
    assert not state.unsaved


def test_an_edit_made_while_saving_stays_unsaved(state, monkeypatch):
    import rehab_app.dashboard.library as library_module

    real_save = library_module.save_session

    def save_session(session, *args, **kwargs):
        path = real_save(session, *args, **kwargs)
        state.set_value("elbow.repetitions", "5")  # another callback, during the save
        return path

    monkeypatch.setattr(library_module, "save_session", save_session)
    state.set_value("elbow.repetitions", "2")
    path = state.save_as("racing")
    assert state.value("elbow.repetitions") == "5"
    assert state.unsaved, "the file says 2 repetitions, the form 5"
    assert path.exists()


def test_edits_bump_the_edit_revision_but_equal_text_does_not(form):
    revision = form.edit_revision
    assert not form.set_value("elbow.period_s", "10"), "the same text: no change"
    assert form.edit_revision == revision
    assert form.set_value("elbow.period_s", "10.0"), "other text, even for the same number"
    assert form.edit_revision > revision


# -- subject presets ------------------------------------------------------------------------------


def test_a_preset_fills_the_numbers_as_text(form):
    name, subject = list(SUBJECT_PRESETS.items())[1]
    form.set_value("subject.preset", name)
    assert form.value("subject.height_m") == show_number(subject.height_m)
    assert form.value("subject.mass_kg") == show_number(subject.mass_kg)
    assert form.value("subject.sex") == subject.sex
    assert form.validate().session.subject == subject
    assert form.dirty


def test_editing_a_presets_numbers_makes_it_custom_and_back(form):
    name, subject = list(SUBJECT_PRESETS.items())[1]
    form.set_value("subject.preset", name)
    form.set_value("subject.height_m", show_number(subject.height_m).replace(".", ","))
    assert form.value("subject.preset") == name, "the same height typed with a comma"
    form.set_value("subject.mass_kg", show_number(subject.mass_kg + 1.0))
    assert form.value("subject.preset") == CUSTOM_SUBJECT
    revision = form.form_revision
    form.set_value("subject.mass_kg", f"{subject.mass_kg:.1f}")
    assert form.value("subject.preset") == name, "the numbers are the preset's again"
    assert form.form_revision > revision, "the GUI must show the preset"


def test_a_preset_with_unreadable_numbers_is_custom(form):
    form.set_value("subject.mass_kg", "heavy")
    assert form.value("subject.preset") == CUSTOM_SUBJECT
    assert [p.field for p in form.validate().problems] == ["subject.mass_kg"]


def test_going_back_to_the_loaded_preset_is_not_a_change(form):
    loaded = form.value("subject.preset")
    assert loaded in SUBJECT_PRESETS
    form.set_value("subject.preset", list(SUBJECT_PRESETS)[2])
    assert form.dirty
    form.set_value("subject.preset", loaded)
    assert not form.dirty


def test_custom_keeps_the_numbers(form):
    height, mass = form.value("subject.height_m"), form.value("subject.mass_kg")
    form.set_value("subject.preset", CUSTOM_SUBJECT)
    assert (form.value("subject.height_m"), form.value("subject.mass_kg")) == (height, mass)
    assert not form.dirty


def test_a_loaded_subject_that_is_no_preset_shows_custom():
    session = paper_reproduction()
    odd = session.with_changes(subject={**session.subject.model_dump(mode="json"),
                                        "mass_kg": 70.5})
    form = Form(odd)
    assert form.value("subject.preset") == CUSTOM_SUBJECT
    assert form.value("subject.mass_kg") == "70.5"
    assert not form.dirty


def test_severity_is_shown_as_text_and_kept_across_condition_kinds(form):
    form.set_value("condition.kind", "spastic")
    form.set_value("condition.severity", "1,5")
    assert form.validate().session.condition.severity == 1.5
    form.set_value("condition.kind", "relaxed")
    assert form.validate().valid
    form.set_value("condition.kind", "spastic")
    assert form.value("condition.severity") == "1,5"
    assert math.isclose(form.validate().session.condition.severity, 1.5)
