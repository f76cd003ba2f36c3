"""The dashboard's patient desk in-process: choosing a patient (or the demo) before
anything can start, New patient, the protocol checked against the patient's measured
range of motion at its field, the history table and progress data after a run, the
therapist's note, what viewers may do, several writers on one clinic, and the progress
report.

Dashboards here start with nobody chosen (unlike :func:`tests.dashboard_helpers.
dashboard_with_tabs`, which chooses the demo), on port 0, without a UI tick thread (the
tests call ``dashboard.tick()``), with a session of a few seconds
(:func:`tests.dashboard_helpers.quick_session`: elbow 20–60°, one repetition).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import html
import json
import pathlib
import re
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from rehab_app.cli import main as cli_main
from rehab_app.clinic import NOTE_FILE, Clinic
from rehab_app.dashboard import Dashboard
from rehab_app.dashboard.desk import DEMO, NO_PATIENT, PATIENT_LABELS
from rehab_app.dashboard.history import when_text
from rehab_app.dashboard.state import DashboardState
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.errors import InvalidInputError
from rehab_app.patients import prepare
from rehab_app.session_files import save_session
from tests.conftest import slow_except
from tests.dashboard_helpers import (
    QUICK,
    Tab,
    quick_session,
    sessions_folder,
    wait_until,
)

RUN_TIMEOUT_S = 90.0
"""How long a live session may take to start or to end (its own process, a small machine)."""

PATIENT: dict[str, Any] = {
    "code": "P-0001", "display_name": "Ann", "sex": "female", "height_m": 1.62,
    "mass_kg": 58.0, "affected_side": "left",
    "rom_shoulder": {"from_deg": -10.0, "to_deg": 100.0, "measured_on": "2024-03-01"},
    "rom_elbow": {"from_deg": 0.0, "to_deg": 120.0, "measured_on": "2024-03-01"},
}
"""A patient whose ranges hold the quick session (elbow 20–60°) with the 5° margin:
protocols within 5–115° at the elbow."""
LABEL = "P-0001 · Ann"
SUBJECT_INPUTS = ("subject.preset", "subject.height_m", "subject.mass_kg", "subject.sex",
                  "subject.anthropometry")


# -- helpers ----------------------------------------------------------------------------------


@contextlib.contextmanager
def patients_dashboard(root: pathlib.Path, tabs: int = 1,
                       **kwargs: Any) -> Iterator[tuple[Any, ...]]:
    """A dashboard with nobody chosen (unless ``patient=`` is given), its clinic in
    ``root/clinic``, showing the quick session, and ``tabs`` tabs (the first operates).
    Yields ``(dashboard, *tabs)``."""
    options = {"port": 0, "sessions_dir": sessions_folder(root), "runs_dir": root / "runs",
               "data_dir": root / "clinic", "tick_hz": 0, "session": quick_session(),
               **kwargs}
    dashboard = Dashboard(**options)
    opened: list[Tab] = []
    try:
        for _ in range(tabs):
            opened.append(Tab(dashboard))
        dashboard.tick()
        yield (dashboard, *opened)
    finally:
        for tab in opened:
            with contextlib.suppress(Exception):
                tab.close(timeout_s=30.0)
        dashboard.close()


def run_to_the_end(dashboard: Dashboard, tab: Tab) -> Any:
    """Press Start on ``tab``, wait for the session's end, tick (the run is indexed)."""
    assert dashboard.start(tab.handle), tab.notifications
    runner = dashboard.state.runner
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None, "the session did not end"
    dashboard.tick()
    return runner


def tick_until(dashboard: Dashboard, predicate, timeout_s: float = 15.0,
               what: str = "condition") -> Any:
    """Tick the dashboard (as its UI thread would) until ``predicate`` holds."""

    def ticked() -> Any:
        dashboard.tick()
        return predicate()

    return wait_until(ticked, timeout_s, what=what)


def field_error(handle: Any) -> tuple[str, str]:
    """The words of the message under an input and its tooltip (the technical line)."""
    found = re.search(r'title="([^"]*)"[^>]*>(.*)</div>', handle.content, re.DOTALL)
    assert found is not None, handle.content
    return html.unescape(found.group(2)), html.unescape(found.group(1))


def table_rows(table_html: str) -> list[list[str]]:
    """The body rows of the history table, as the text of their cells."""
    body = re.search(r"<tbody>(.*)</tbody>", table_html, re.DOTALL)
    assert body is not None, table_html
    return [[html.unescape(cell) for cell in re.findall(r"<td>(.*?)</td>", row, re.DOTALL)]
            for row in re.findall(r"<tr>(.*?)</tr>", body.group(1), re.DOTALL)]


def patient_files(clinic: Clinic) -> list[str]:
    return sorted(p.name for p in clinic.patients_dir.glob("*.json"))


# -- nobody, or the demo ---------------------------------------------------------------------


@pytest.mark.slow
def test_a_fresh_dashboard_asks_for_a_patient_before_anything_can_start(tmp_path):
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        assert state.desk.choice == NO_PATIENT and not state.desk.chosen
        for view in (operator.view, viewer.view):
            assert "Choose a patient" in view.safety.status.content
            assert view.safety.start.disabled
            assert view.patient_panel.choice.value == NO_PATIENT
            assert view.patient_panel.choice.options[:2] == (NO_PATIENT, DEMO)
            assert "Choose a patient" in view.patient_panel.profile.content
            assert view.history.report.disabled
        operator.wait_for_prop(operator.view.safety.start, "disabled", True)
        with pytest.raises(InvalidInputError) as refused:
            state.start()
        (problem,) = refused.value.problems
        assert problem.field == "patient" and "choose a patient" in str(problem)
        assert DEMO in str(problem)
        assert not dashboard.start(operator.handle)  # a click that reaches the server
        assert operator.titles == ["Cannot start"]
        assert "choose a patient" in operator.notifications[0][1]
        assert state.runner is None and not state.runs_dir.exists()


@pytest.mark.slow
def test_the_demo_is_chosen_explicitly_and_its_run_is_in_no_patients_history(tmp_path):
    Clinic(tmp_path / "clinic").add_patient(PATIENT)  # a patient exists: not chosen
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        assert LABEL in operator.view.patient_panel.choice.options
        assert dashboard.select_patient(operator.handle, DEMO)
        dashboard.tick()
        assert state.desk.demo and state.desk.patient is None
        for view in (operator.view, viewer.view):
            assert view.patient_panel.choice.value == DEMO
            assert "Demo run" in view.patient_panel.profile.content
            assert "no patient" in view.patient_panel.profile.content
            assert "Ready" in view.safety.status.content
            assert view.history.report.disabled, "no patient: no progress report"
            assert view.history.table.content == ""
        assert not operator.view.safety.start.disabled
        assert viewer.view.safety.start.disabled, "a viewer never starts"
        runner = run_to_the_end(dashboard, operator)
        assert runner.result.status == Status.COMPLETED
        assert runner.session.patient == ""
        clinic = state.desk.clinic
        assert clinic.history("P-0001") == []
        (record,) = clinic.runs()
        assert record.patient is None and record.folder == runner.run_dir.resolve()
        for view in (operator.view, viewer.view):
            (title,) = view.results.runs.options
            assert title.startswith("demo · ") and title.endswith(f" · {QUICK}"), title
            assert view.results.runs.value == title
        session = json.loads((runner.run_dir / "session.json").read_text())
        assert not session["session"].get("patient")


# -- New patient ------------------------------------------------------------------------------


def test_a_new_patient_is_selected_and_sets_the_arm_model(tmp_path):
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        assert operator.titles == ["Patient added"]
        assert LABEL in operator.notifications[0][1]
        assert state.desk.patient is not None and state.desk.patient.code == "P-0001"
        dashboard.tick()
        for view in (operator.view, viewer.view):
            pp = view.patient_panel
            assert pp.choice.value == LABEL and LABEL in pp.choice.options
            profile = pp.profile.content
            assert LABEL in profile and "female" in profile and "1.62 m" in profile
            assert "58 kg" in profile and "left side" in profile
            assert "Elbow: protocols within 5–115°" in profile
            assert "Shoulder: protocols within -5–95°" in profile
            inputs = view.inputs
            assert inputs["subject.height_m"].value == "1.62"
            assert inputs["subject.mass_kg"].value == "58"
            assert inputs["subject.sex"].value == "female"
            for key in SUBJECT_INPUTS:  # the record's body, not the form's
                assert inputs[key].disabled, key
            assert not view.history.report.disabled
            assert "No sessions yet" in view.history.table.content
        assert not operator.view.inputs["elbow.period_s"].disabled, "the protocol stays editable"
        assert not operator.view.safety.start.disabled
        operator.wait_for_prop(operator.view.inputs["subject.height_m"], "disabled", True)
        session = state.desk.prepare(state.valid_session())
        assert session.patient == "P-0001"
        assert session.subject == state.desk.patient.subject()
        record = json.loads((state.desk.clinic.patients_dir / "P-0001.json").read_text())
        assert record["patient"]["display_name"] == "Ann"


ROM = {"measured_on": "2024-03-01"}


BAD_PATIENTS = [
    ({"height_m": 3.0}, "Height", ("3 m", "2.1 m")),
    ({"mass_kg": "heavy"}, "Mass", ("heavy",)),
    ({"birth_year": 1800}, "Birth year", ("1800", "1900")),
    ({"rom_elbow": {**ROM, "from_deg": 90.0, "to_deg": 10.0}}, "Elbow passive range",
     ("90", "10")),
    ({"rom_elbow": {**ROM, "from_deg": None, "to_deg": 120.0}}, "Elbow passive range",
     ("from", "empty")),
    ({"rom_elbow": {**ROM, "from_deg": 0.0, "to_deg": 170.0}}, "Elbow passive range",
     ("170", "145")),
    ({"code": "P-0001"}, "Code", ("P-0001", "already")),
]


@pytest.mark.parametrize(("changes", "label", "words"), slow_except(
    {"born-1800"}, BAD_PATIENTS,
    ["height-3", "mass-not-a-number", "born-1800", "rom-from-above-to", "rom-from-empty",
     "rom-beyond-the-device", "duplicate-code"]))
def test_a_bad_new_patient_is_refused_in_plain_words_and_nothing_is_added(
        tmp_path, changes, label, words):
    """One problem, starting with the field as the New patient dialog labels it, with the
    value typed and what is allowed; no record's names (``rom_elbow``, ``from_deg``)."""
    with patients_dashboard(tmp_path, tabs=1) as (dashboard, operator):
        clinic = dashboard.state.desk.clinic
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        before, files = clinic.patients(), patient_files(clinic)
        problems = dashboard.add_patient(operator.handle,
                                         {**PATIENT, "code": "P-0002", **changes})
        assert len(problems) == 1, problems
        ((path, problem),) = problems
        assert path.split(".")[0] in PATIENT_LABELS, path  # the field it is shown at
        assert problem.startswith(label), problem
        assert all(word in problem for word in words), problem
        assert not re.search(r"\b[a-z]+_[a-z_]+\b", problem), f"identifiers in {problem!r}"
        assert "optional" not in problem, problem  # a label's qualifier is not a unit
        assert "Traceback" not in problem and "pydantic" not in problem
        assert clinic.patients() == before and patient_files(clinic) == files
        assert dashboard.state.desk.patient.code == "P-0001", "the selection stays"
        assert operator.titles == ["Patient added"], "no notification for a refusal"


@pytest.mark.slow
def test_a_dashboard_started_for_a_patient_shows_their_body(tmp_path):
    Clinic(tmp_path / "clinic").add_patient(PATIENT)
    with patients_dashboard(tmp_path, tabs=1, patient="P-0001") as (dashboard, operator):
        state, view = dashboard.state, operator.view
        assert state.desk.patient.code == "P-0001"
        assert view.patient_panel.choice.value == LABEL
        assert all(view.inputs[key].disabled for key in SUBJECT_INPUTS)
        assert state.value("subject.height_m") == "1.62", "the record's body, not the form's"
        assert view.inputs["subject.height_m"].value == "1.62"
        assert view.inputs["subject.mass_kg"].value == "58"
        assert view.inputs["subject.sex"].value == "female"


# -- the protocol against the patient's range ---------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("key", "typed", "other", "limit"), [
    ("elbow.to_deg", "118", "elbow.from_deg", "[5, 115]°"),
    ("elbow.from_deg", "2", "elbow.to_deg", "[5, 115]°"),
], ids=["to-beyond", "from-beyond"])
def test_a_protocol_beyond_the_patients_range_is_shown_at_its_field_and_blocks_start(
        tmp_path, key, typed, other, limit):
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        state.set_value("elbow.period_s", "12", by=operator.client_id)  # slow enough
        good = state.value(key)
        state.set_value(key, typed, by=operator.client_id)
        dashboard.tick()
        side = "To" if key.endswith("to_deg") else "From"
        for view in (operator.view, viewer.view):
            error = view.errors[key]
            assert error.visible
            shown, tooltip = field_error(error)
            assert shown.startswith(f"⚠ Elbow '{side}' is {typed}°"), shown
            assert "elbow" in shown and "0–120°" in shown and limit in shown, shown
            assert "P-0001" in shown
            assert tooltip.startswith(f"protocol.elbow.range_deg[{int(side == 'To')}] = "
                                      f"{float(typed)}"), tooltip
            assert [k for k, e in view.errors.items() if e.visible] == [key]
            assert not view.errors[other].visible
            assert view.safety.start.disabled
        assert state.validate().valid, "valid for the device: only the patient forbids it"
        with pytest.raises(InvalidInputError) as refused:
            state.start()
        assert [p.field for p in refused.value.problems] == [
            f"protocol.elbow.range_deg[{int(side == 'To')}]"]
        assert not dashboard.start(operator.handle) and state.runner is None
        assert operator.titles[-1] == "Cannot start"
        assert "beyond the patient's range" in operator.notifications[-1][1]
        state.set_value(key, good, by=operator.client_id)
        dashboard.tick()
        assert not operator.view.errors[key].visible
        assert not operator.view.safety.start.disabled
        operator.wait_for_prop(operator.view.safety.start, "disabled", False)


@pytest.mark.slow
def test_the_status_says_not_ready_when_the_protocol_leaves_the_patients_range(tmp_path):
    with patients_dashboard(tmp_path, tabs=1) as (dashboard, operator):
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        dashboard.state.set_value("elbow.period_s", "12", by=operator.client_id)
        dashboard.state.set_value("elbow.to_deg", "118", by=operator.client_id)
        dashboard.tick()
        assert operator.view.safety.start.disabled
        assert "Ready" not in operator.view.safety.status.content.replace("Not ready", "")


# -- a run for the patient: history, progress, note ---------------------------------------------


@pytest.mark.slow
def test_a_run_for_the_patient_joins_the_history_the_progress_and_the_results(
        tmp_path, monkeypatch):
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        clinic = state.desk.clinic
        indexed: list[pathlib.Path] = []
        index_run = clinic.index_run

        def counting(folder):
            indexed.append(pathlib.Path(folder).resolve())
            return index_run(folder)

        monkeypatch.setattr(clinic, "index_run", counting)
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        runner = run_to_the_end(dashboard, operator)
        assert runner.result.status == Status.COMPLETED
        session = runner.session  # as run: the patient's body and code
        assert session.patient == "P-0001"
        assert session.subject == state.desk.patient.subject()
        assert session.protocol.start_posture_deg.elbow == 5.0, "moved into the range"
        for _ in range(3):
            dashboard.tick()
        assert indexed == [runner.run_dir.resolve()], "indexed once"

        (record,) = clinic.history("P-0001")
        assert record.status == "completed" and record.patient == "P-0001"
        shoulder, elbow = record.joints
        assert (elbow.repetitions, elbow.repetitions_planned) == (1, 1)
        assert shoulder.repetitions_planned is None
        lo, hi = elbow.range_deg
        # from the start posture (5°, inside the range) to the protocol's 60°
        assert 3.0 < lo < 25.0 and 55.0 < hi < 65.0, elbow.range_deg

        for view in (operator.view, viewer.view):
            (row,) = table_rows(view.history.table.content)
            when, protocol, status, reps, reach = row[:5]
            assert when == when_text(record.started_at)
            assert status == "completed" and reps == "– / 1/1", row
            s_lo, s_hi = shoulder.range_deg
            assert reach == f"{round(s_lo)}–{round(s_hi)} / {round(lo)}–{round(hi)}", row
            assert protocol == record.protocol
            assert view.progress.reach.visible and view.progress.resistance.visible
            assert not view.progress.empty.visible
            (title,) = view.results.runs.options
            assert title.startswith("P-0001 · ") and title.endswith(f" · {QUICK}"), title

        data = dashboard.frame.progress_data
        x, *reach = data["reach"]
        started = _dt.datetime.fromisoformat(record.started_at).timestamp()
        ((at,),) = [[i + 1 for i, t in enumerate(data["when"][0])  # x: a margin first
                     if t == pytest.approx(started)]]  # one session
        assert x[at] == 1.0, "the first session is session 1"
        points = [series for k, series in enumerate(reach) if k % 4 < 2]  # least, greatest
        assert all(not np.isfinite(series[i]) for series in points for i in range(len(x))
                   if i != at), "no point drawn anywhere else"
        # per joint: least, greatest, passive from, passive to (shoulder, then elbow)
        assert [series[at] for series in reach] == pytest.approx(
            [*shoulder.range_deg, -10.0, 100.0, lo, hi, 0.0, 120.0])
        _, *resistance = data["resistance"]
        assert [series[at] for series in resistance] == pytest.approx(
            [shoulder.resistance_nm, elbow.resistance_nm])
        assert list(operator.view.progress.reach.data[0]) == pytest.approx(list(x))

        # the therapist's note, from the operator's tab; a viewer's is refused
        title = operator.view.results.runs.value
        note = "Good range, no pain — « très bien »"
        assert dashboard.save_note(operator.handle, title, note)
        assert operator.titles[-1] == "Note saved"
        assert clinic.history("P-0001")[-1].note == note
        kept = json.loads((runner.run_dir / NOTE_FILE).read_text(encoding="utf-8"))
        assert kept["note"] == note
        assert not dashboard.save_note(viewer.handle, title, "a viewer's note")
        assert viewer.titles == ["Note not saved"]
        assert "only the operator" in viewer.notifications[0][1]
        assert clinic.history("P-0001")[-1].note == note
        assert json.loads((runner.run_dir / NOTE_FILE).read_text())["note"] == note
        dashboard.tick()
        assert operator.view.results.note.value == note
        assert viewer.view.results.note.value == note


# -- viewers ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_viewers_cannot_choose_or_add_patients_but_see_the_choice(tmp_path):
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        clinic = state.desk.clinic
        pp = viewer.view.patient_panel
        assert pp.choice.disabled and pp.new.disabled
        assert not operator.view.patient_panel.choice.disabled
        assert not dashboard.select_patient(viewer.handle, DEMO)
        assert viewer.titles == ["Patient not chosen"]
        assert "only the operator" in viewer.notifications[0][1]
        assert state.desk.choice == NO_PATIENT
        problems = dashboard.add_patient(viewer.handle, PATIENT)
        assert len(problems) == 1 and "only the operator" in problems[0][1], problems
        assert clinic.patients() == [] and patient_files(clinic) == []
        # a choice sent over the viewer's websocket is refused and put back
        viewer.enter(pp.choice, DEMO)
        wait_until(lambda: len(viewer.titles) == 2, what="the refusal")
        assert viewer.titles[-1] == "Patient not chosen" and state.desk.choice == NO_PATIENT
        dashboard.tick()
        assert pp.choice.value == NO_PATIENT
        viewer.wait_for_prop(pp.choice, "value", NO_PATIENT)
        # the operator's choice shows on the viewer's screen
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        dashboard.tick()
        assert pp.choice.value == LABEL and LABEL in pp.profile.content
        assert "No sessions yet" in viewer.view.history.table.content
        assert viewer.view.inputs["subject.height_m"].value == "1.62"
        viewer.wait_for_prop(pp.choice, "value", LABEL)
        assert not dashboard.select_patient(viewer.handle, DEMO)
        assert state.desk.patient.code == "P-0001"
        assert operator.notifications == [("Patient added", f"{LABEL} is selected")]


@pytest.mark.slow
def test_the_patient_cannot_be_changed_while_a_session_runs(tmp_path):
    long = quick_session().with_changes(protocol={
        "elbow": {"range_deg": [20.0, 60.0], "period_s": 4.0, "repetitions": 10,
                  "ramp_s": 1.0}})
    with patients_dashboard(tmp_path, tabs=1, session=long) as (dashboard, operator):
        state = dashboard.state
        assert dashboard.add_patient(operator.handle, PATIENT) == []
        assert dashboard.start(operator.handle)
        runner = state.runner
        dashboard.tick()
        pp = operator.view.patient_panel
        assert pp.choice.disabled and pp.new.disabled
        assert not dashboard.select_patient(operator.handle, DEMO)
        assert operator.titles[-1] == "Patient not chosen"
        assert "while a session is running" in operator.notifications[-1][1]
        problems = dashboard.add_patient(operator.handle, {**PATIENT, "code": "P-0002"})
        assert problems and "while a session is running" in problems[0][1]
        assert [p.code for p in state.desk.clinic.patients()] == ["P-0001"]
        assert state.desk.patient.code == "P-0001"
        dashboard.stop(operator.handle)
        assert runner.wait(timeout=RUN_TIMEOUT_S) is not None
        dashboard.tick()
        (record,) = state.desk.clinic.history("P-0001")
        assert record.status == "stopped" and "stopped from the dashboard" in record.reason
        (row,) = table_rows(operator.view.history.table.content)
        assert row[2].startswith("stopped: ") and row[3] == "– / 0/10", row


# -- several writers on one clinic -----------------------------------------------------------


@pytest.mark.slow
def test_two_dashboards_and_a_command_line_run_for_one_patient_at_once(tmp_path):
    """Two dashboard states on one clinic run live sessions for the same patient while
    the command line runs one for them too and a third workstation adds patients: every
    run is indexed once, in the patient's history, and no patient is lost."""
    data = tmp_path / "clinic"
    Clinic(data).add_patient(PATIENT)
    sessions = sessions_folder(tmp_path)
    states = [DashboardState(sessions, tmp_path / f"runs-{i}", session=quick_session(),
                             data_dir=data, patient="P-0001") for i in range(2)]
    counts: list[dict[pathlib.Path, int]] = [{}, {}]
    for state, seen in zip(states, counts, strict=True):
        index_run = state.desk.clinic.index_run

        def counting(folder, index_run=index_run, seen=seen):
            folder = pathlib.Path(folder).resolve()
            seen[folder] = seen.get(folder, 0) + 1
            return index_run(folder)

        state.desk.clinic.index_run = counting
    added: list[str] = []
    errors: list[BaseException] = []
    done = threading.Event()

    def add_patients() -> None:
        try:
            clinic = Clinic(data)  # another workstation
            while not done.is_set() or len(added) < 10:
                added.append(clinic.add_patient({"sex": "male", "height_m": 1.80,
                                                 "mass_kg": 80.0}).code)
        except BaseException as exc:
            errors.append(exc)

    def supervise(state: DashboardState, runner) -> None:
        try:
            while not runner.status.finished or state.live.indexed is not runner:
                state.supervise()  # what the UI tick does
                done.wait(0.01)
            for _ in range(5):
                state.supervise()
        except BaseException as exc:
            errors.append(exc)

    adder = threading.Thread(target=add_patients)
    adder.start()
    try:
        runners = [state.start() for state in states]
        watchers = [threading.Thread(target=supervise, args=(state, runner))
                    for state, runner in zip(states, runners, strict=True)]
        for watcher in watchers:
            watcher.start()
        session_file = save_session(quick_session(name="cli-elbow"), tmp_path)
        code = cli_main(["run", str(session_file), "--patient", "P-0001", "--data", str(data),
                         "--out", str(tmp_path / "runs-cli"), "--quiet"])
        assert code == 0
        for watcher in watchers:
            watcher.join(RUN_TIMEOUT_S)
            assert not watcher.is_alive(), "a dashboard's run did not end"
    finally:
        done.set()
        adder.join(60)
        for state in states:
            state.close("test over", 15.0)
    assert errors == []
    assert all(runner.result.status == Status.COMPLETED for runner in runners)
    (cli_run,) = (tmp_path / "runs-cli").iterdir()
    folders = {runner.run_dir.resolve() for runner in runners} | {cli_run.resolve()}
    clinic = Clinic(data)
    history = clinic.history("P-0001")
    assert sorted(r.folder for r in history) == sorted(folders)
    assert {r.session_name for r in history} == {QUICK, "cli-elbow"}
    assert len(clinic.runs()) == 3
    for runner, seen in zip(runners, counts, strict=True):
        assert seen == {runner.run_dir.resolve(): 1}, "each dashboard indexed its run once"
    codes = [p.code for p in clinic.patients()]
    assert len(added) >= 10 and len(set(added)) == len(added)
    assert sorted(codes) == sorted(["P-0001", *added]), "no patient lost"
    assert sorted(patient_files(clinic)) == sorted(f"{c}.json" for c in codes)


REFRESH_WITHIN_S = 15.0
"""How soon a change made elsewhere must show (a few UI ticks on a small machine)."""


@pytest.mark.slow
def test_a_patient_added_elsewhere_is_offered_within_seconds(tmp_path):
    with patients_dashboard(tmp_path, tabs=1) as (dashboard, operator):
        other = Clinic(tmp_path / "clinic").add_patient(PATIENT)  # another workstation
        tick_until(dashboard, lambda: other.label in operator.view.patient_panel.choice.options,
                   REFRESH_WITHIN_S, what="the new patient in the picker")
        assert dashboard.select_patient(operator.handle, other.label)


@pytest.mark.slow
def test_a_run_recorded_elsewhere_shows_in_the_history_within_seconds(tmp_path):
    data = tmp_path / "clinic"
    Clinic(data).add_patient(PATIENT)
    with patients_dashboard(tmp_path, tabs=1, patient="P-0001") as (dashboard, operator):
        view = operator.view
        assert "No sessions yet" in view.history.table.content
        assert not view.progress.reach.visible
        elsewhere = Clinic(data)
        result = SessionRunner(prepare(quick_session(), elsewhere.patient("P-0001")),
                               runs_dir=tmp_path / "runs-elsewhere", keep_samples=False).run()
        assert elsewhere.index_run(result.run_dir) is not None
        tick_until(dashboard, lambda: "No sessions yet" not in view.history.table.content,
                   REFRESH_WITHIN_S, what="the run in the history")
        assert len(table_rows(view.history.table.content)) == 1
        assert view.progress.reach.visible


@pytest.mark.slow
def test_a_range_narrowed_elsewhere_is_enforced_at_once(tmp_path):
    """Start checks the record as it is now; the screens show it within seconds."""
    data = tmp_path / "clinic"
    Clinic(data).add_patient(PATIENT)
    with patients_dashboard(tmp_path, tabs=1, patient="P-0001") as (dashboard, operator):
        view = operator.view
        assert not view.safety.start.disabled
        Clinic(data).update_patient("P-0001", {"rom_elbow": {
            "from_deg": 0.0, "to_deg": 50.0, "measured_on": _dt.date.today().isoformat()}})
        try:
            with pytest.raises(InvalidInputError) as refused:
                dashboard.state.start()  # at once, before any tick
            assert [p.field for p in refused.value.problems] == ["protocol.elbow.range_deg[1]"]
            assert "0–50°" in str(refused.value)
        finally:
            dashboard.state.stop_all("test over", 15.0)
        assert dashboard.state.runner is None
        tick_until(dashboard, lambda: view.errors["elbow.to_deg"].visible, REFRESH_WITHIN_S,
                   what="the narrowed range at its field")
        assert "[5, 45]°" in field_error(view.errors["elbow.to_deg"])[0]
        assert view.safety.start.disabled
        assert "0–50°" in view.patient_panel.profile.content


@pytest.mark.slow
def test_a_body_changed_elsewhere_shows_in_the_subject_inputs(tmp_path):
    """The subject inputs show the selected patient's record: changed on another
    workstation, they follow (the run uses the record's body either way)."""
    data = tmp_path / "clinic"
    Clinic(data).add_patient(PATIENT)
    with patients_dashboard(tmp_path, tabs=1) as (dashboard, operator):
        assert dashboard.select_patient(operator.handle, LABEL)
        dashboard.tick()
        view = operator.view
        assert view.inputs["subject.height_m"].value == "1.62"
        Clinic(data).update_patient("P-0001", {"height_m": 1.66, "mass_kg": 61.0})
        tick_until(dashboard, lambda: "1.66 m" in view.patient_panel.profile.content,
                   REFRESH_WITHIN_S, what="the new height in the profile")
        assert dashboard.state.desk.prepare(dashboard.state.valid_session()).subject \
            .height_m == 1.66
        dashboard.tick()
        assert view.inputs["subject.height_m"].value == "1.66"
        assert view.inputs["subject.mass_kg"].value == "61"


# -- the progress report ----------------------------------------------------------------------


def _with_one_run(root: pathlib.Path) -> pathlib.Path:
    """A clinic with PATIENT and one headless run of theirs, indexed."""
    data = root / "clinic"
    clinic = Clinic(data)
    patient = clinic.add_patient(PATIENT)
    result = SessionRunner(prepare(quick_session(), patient), runs_dir=root / "runs",
                           keep_samples=False).run()
    assert clinic.index_run(result.run_dir) is not None
    return data


@pytest.mark.slow
def test_the_progress_report_is_downloaded_as_an_html_page(tmp_path):
    _with_one_run(tmp_path)
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        assert operator.view.history.report.disabled, "nobody chosen"
        assert not dashboard.download_progress_report(operator.handle)
        assert operator.titles == ["No report"] and operator.downloads == []
        assert dashboard.select_patient(operator.handle, LABEL)
        dashboard.tick()
        assert not operator.view.history.report.disabled
        assert not viewer.view.history.report.disabled
        assert len(table_rows(operator.view.history.table.content)) == 1
        assert dashboard.download_progress_report(viewer.handle)  # any screen may
        ((name, content),) = viewer.downloads
        assert name == "P-0001-progress.html"
        page = content.decode("utf-8")
        assert page.lstrip().lower().startswith("<!doctype html")
        assert "P-0001" in page and "Ann" in page
        assert QUICK in page or "Elbow" in page
        sent = wait_until(lambda: viewer.received("FileTransferStartDownload"),
                          what="the file over the websocket")
        assert sent[0]["filename"] == name and sent[0]["size_bytes"] == len(content)


@pytest.mark.slow
def test_the_downloaded_progress_report_is_self_contained(tmp_path):
    _with_one_run(tmp_path)
    with patients_dashboard(tmp_path, tabs=1, patient="P-0001") as (dashboard, operator):
        assert dashboard.download_progress_report(operator.handle)
        ((_, content),) = operator.downloads
        page = content.decode("utf-8")
        assert "data:image/png;base64," in page
        assert not re.search(r"src=['\"][^'\"]+\.png['\"]", page), "a figure left as a file"


def test_history_dates_are_day_first_with_a_24_hour_clock():
    assert when_text("2026-12-22T14:05:33") == "22.12.2026 14:05"
    assert when_text("2026-03-01T09:00:00+01:00") == "01.03.2026 09:00"
    assert when_text("not a time") == "not a time"
