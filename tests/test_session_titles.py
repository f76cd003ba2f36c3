"""Session titles: the name as a therapist typed it, beside the safe file name made from it.

A session's ``title`` is shown (dashboard, run list, report); its ``name`` is the file
name, made from the title by ``sanitize_name``. Saving from the dashboard also writes a
description made from the values saved, never the one the session was loaded with.
"""

from __future__ import annotations

import html
import json
import unicodedata

import pytest

from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.state import DashboardState
from rehab_app.dashboard.text import loaded_note
from rehab_app.engine.runner import run_session
from rehab_app.errors import InvalidInputError
from rehab_app.files import sanitize_name
from rehab_app.protocols import MAX_TITLE_LENGTH, Session, describe, paper_reproduction
from rehab_app.recording import read_run
from rehab_app.report import write_report
from rehab_app.session_files import load_session, session_from_data, session_to_json_data
from tests import dashboard_helpers
from tests.conftest import short_session
from tests.dashboard_helpers import SESSIONS, sessions_folder

TYPED = "Mme Dupont coude séance 1"

two_tabs = dashboard_helpers.two_tabs  # the fixture (pytest finds it in this module)


@pytest.fixture
def state(tmp_path):
    state = DashboardState(sessions_folder(tmp_path), tmp_path / "runs", patient=DEMO)
    yield state
    state.close("test teardown", wait_s=30)


def titled(title: str) -> Session:
    return paper_reproduction().with_changes(title=title)


# -- file names from typed text ------------------------------------------------------------------


@pytest.mark.parametrize(("text", "name"), [
    (TYPED, "Mme-Dupont-coude-seance-1"),
    ("séance", "seance"),
    ("Müller", "Muller"),
    ("Straße", "Strasse"),
    ("Ærøskøbing Łódź", "AEroskobing-Lodz"),
    ("Ｅｌｂｏｗ ﬁrst", "Elbow-first"),  # full-width letters, a ligature
    ("e\u0301paule", "epaule"),  # an accent typed as a combining mark
    ("École — bras", "Ecole-bras"),
    ("cön", "session"),  # "con" once plain: a name Windows reserves
    ("日本語", "session"),
    ("nul\x00byte", "nulbyte"),
    ("é" * 100, "e" * 64),
])
def test_sanitize_name_drops_accents_before_replacing(text, name):
    assert sanitize_name(text) == name


# -- the title field -----------------------------------------------------------------------------


def test_session_files_without_a_title_load_and_are_written_as_before():
    for path in sorted(SESSIONS.glob("*.json")):
        session = load_session(path)
        assert session.title == "" and session.display_name == session.name
        assert "title" not in session_to_json_data(session)
    assert session_to_json_data(titled(TYPED))["title"] == TYPED


def test_a_title_is_kept_as_typed_nfc_and_stripped():
    session = titled("  Épaule 肩 séance 2 ")
    assert session.title == "Épaule 肩 séance 2" and session.display_name == session.title
    decomposed = unicodedata.normalize("NFD", "Épaule")
    assert titled(decomposed).title == "Épaule"
    assert titled("x" * MAX_TITLE_LENGTH).title == "x" * MAX_TITLE_LENGTH


@pytest.mark.parametrize("title", ["line\nbreak", "tab\there", "nul\x00", "bell\x07",
                                   "\x1b[31mred", "zero\u200bwidth", "right\u202eleft"])
def test_a_title_with_a_control_character_is_refused_naming_the_field(title):
    data = {**session_to_json_data(paper_reproduction()), "title": title}
    with pytest.raises(InvalidInputError) as caught:
        session_from_data(data)
    [problem] = caught.value.problems
    assert problem.field == "title"
    assert "printable" in problem.allowed and "character" in problem.allowed


def test_a_title_too_long_or_not_text_is_refused_naming_the_field():
    base = session_to_json_data(paper_reproduction())
    for title, says in (("x" * (MAX_TITLE_LENGTH + 1), f"at most {MAX_TITLE_LENGTH}"),
                        (12, "string")):
        with pytest.raises(InvalidInputError) as caught:
            session_from_data({**base, "title": title})
        [problem] = caught.value.problems
        assert problem.field == "title" and says in problem.allowed


def test_describe_says_what_the_session_holds():
    text = describe(paper_reproduction())
    assert "\n" not in text
    for part in ("1.69 m", "73 kg", "male", "relaxed", "shoulder 0→60°", "elbow 5→85°",
                 "aitsmc"):
        assert part in text, part


# -- saving from the dashboard -------------------------------------------------------------------


def test_save_as_keeps_the_typed_name_as_the_title(state):
    path = state.save_as(f"  {TYPED} ")
    assert path.name == "Mme-Dupont-coude-seance-1.json"
    on_file = json.loads(path.read_text(encoding="utf-8"))
    assert on_file["title"] == TYPED and on_file["name"] == "Mme-Dupont-coude-seance-1"
    assert state.session_name == TYPED and not state.unsaved
    assert state.source == TYPED and TYPED in state.session_choices()
    assert f"Loaded: **{TYPED}**" == loaded_note(state.source, state.unsaved, ())


def test_a_saved_title_shows_when_the_file_is_loaded_again(state, tmp_path):
    state.save_as(TYPED)
    again = DashboardState(state.sessions_dir, tmp_path / "runs", patient=DEMO)
    try:
        session = again.load_choice(TYPED)
        assert session.title == TYPED and session.name == "Mme-Dupont-coude-seance-1"
        assert again.source == TYPED and again.session_name == TYPED
        assert "Mme Dupont coude séance 1" in loaded_note(again.source, again.unsaved, ())
        assert not again.unsaved
    finally:
        again.close("test teardown", wait_s=30)


def test_save_as_describes_the_values_edited_not_the_shipped_ones(state):
    assert "1.69 m" in state.valid_session().description
    state.set_value("subject.height_m", "1,82")
    state.set_value("subject.mass_kg", "88")
    path = state.save_as("Grand patient")
    description = load_session(path).description
    assert "1.82 m" in description and "88 kg" in description
    assert "1.69" not in description and "73 kg" not in description
    assert description == describe(load_session(path))
    assert not state.unsaved and state.valid_session() == load_session(path)


def test_save_as_with_a_control_character_writes_nothing(state):
    before = sorted(state.sessions_dir.iterdir())
    source = state.source
    with pytest.raises(InvalidInputError) as caught:
        state.save_as("nul\x00byte")
    assert [p.field for p in caught.value.problems] == ["title"]
    assert sorted(state.sessions_dir.iterdir()) == before
    assert state.source == source and state.session_name == "paper-reproduction"


def test_files_with_the_same_title_are_offered_under_their_file_names(state):
    first = state.save_as(TYPED)
    copy = first.with_name("copy.json")
    copy.write_bytes(first.read_bytes())
    state.refresh_session_files()
    choices = state.session_choices()
    assert TYPED in choices and "copy" in choices


def test_the_dashboard_shows_the_title_and_says_the_file_name(two_tabs):
    dashboard, operator, viewer = two_tabs
    path = dashboard.save_as(operator.handle, TYPED)
    assert path is not None and path.name == "Mme-Dupont-coude-seance-1.json"
    assert "Mme-Dupont-coude-seance-1.json" in operator.notifications[0][1]
    dashboard.tick()
    for view in (operator.view, viewer.view):
        panel = view.session_panel
        assert panel.choice.value == TYPED
        assert panel.save_name.value == TYPED
        assert f"Loaded: **{TYPED}**" in panel.loaded.content


@pytest.mark.slow
def test_the_dashboard_refuses_a_title_with_a_control_character(two_tabs):
    dashboard, operator, _ = two_tabs
    files = sorted(dashboard.state.sessions_dir.iterdir())
    assert dashboard.save_as(operator.handle, "tab\there") is None
    modal = operator.wait_for_modal("Not saved: the session has problems")
    assert "title" in html.unescape(modal.text)
    assert sorted(dashboard.state.sessions_dir.iterdir()) == files


# -- runs and reports ----------------------------------------------------------------------------


def test_runs_and_reports_are_named_by_the_title(tmp_path):
    session = short_session(1.0, title="Séance <1>")
    result = run_session(session, runs_dir=tmp_path, keep_samples=False)
    assert read_run(result.run_dir).name == "Séance <1>"
    page = write_report(result.run_dir).read_text(encoding="utf-8")
    assert "<h1>Session report: Séance &lt;1&gt;</h1>" in page
    assert "short.json" in page
