"""Patients in a real browser: Debian's Chromium driven by Playwright.

Each test has its own in-process server (port 0, temporary sessions, runs and clinic
folders, nobody chosen at first) and its own tab; the browser is shared. Start waits for
a patient; a patient is created with the New patient dialog (a decimal comma, a Unicode
name) and is selected with its profile; a protocol beyond the patient's range of motion
is marked at its field and blocks Start; shortened, two runs are made and the History
tab shows them, in the table and the progress plot. The tests after the dialog's add the
same patient through the clinic's API and select it in the page. The screenshot
``test-artifacts/dashboard-history.png`` is the README's.
"""

from __future__ import annotations

import datetime

import pytest

from rehab_app import device
from rehab_app.clinic import Clinic
from rehab_app.dashboard import Dashboard
from rehab_app.dashboard.history import when_text
from rehab_app.engine.runner import Status, run_session
from rehab_app.patients import prepare
from rehab_app.protocols import JointMotion, Protocol, paper_reproduction
from tests.browser import (
    LAG_FAULT_S,
    button,
    expect,
    field,
    launch,
    open_page,
    playwright_api,
    screenshot,
    type_into,
)
from tests.dashboard_helpers import (
    sessions_folder,
    wait_until,
)
from tests.rigs import device_profile

pytestmark = pytest.mark.browser

VIEWPORT = {"width": 1440, "height": 900}
NAME = "Mme Dupont é"
LABEL = f"P-0001 · {NAME}"
RUN_TIMEOUT_S = 90.0
PROGRESS_PLOTS = (
    "() => Object.values(window.__viserTestpoints.uplots || {}).filter(p => "
    "/^(Range of motion reached|Resistance)/.test("
    "p.chart.root.querySelector('.u-title')?.textContent || ''))")
"""The uPlot charts of the History tab (a function for ``page.evaluate``)."""


TODAY = datetime.date.today().isoformat()
PATIENT = {
    "code": "P-0001", "display_name": NAME, "birth_year": 1950, "sex": "female",
    "height_m": 1.72, "mass_kg": 64.0, "affected_side": "right",
    "rom_shoulder": {"from_deg": -10.0, "to_deg": 100.0, "measured_on": TODAY},
    "rom_elbow": {"from_deg": 0.0, "to_deg": 120.0, "measured_on": TODAY},
}
"""The record the New patient dialog's test types in (protocols within 5–115° at the
elbow), for the tests that need a patient."""


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        browser = launch(p)
        yield browser
        browser.close()


@pytest.fixture
def clinic_dir(tmp_path):
    return tmp_path / "clinic"


@pytest.fixture
def live(tmp_path, clinic_dir, monkeypatch):
    """A dashboard of its own for each test: its clinic's patients, the selection and the
    histories are what the test makes them."""
    monkeypatch.setenv(device.ENV, str(device_profile(tmp_path, lag_fault_s=LAG_FAULT_S)))
    dashboard = Dashboard(port=0, sessions_dir=sessions_folder(tmp_path),
                          runs_dir=tmp_path / "runs", data_dir=clinic_dir)
    yield dashboard
    dashboard.close()


@pytest.fixture
def page(browser, live):
    page = open_page(browser, live.link, VIEWPORT)
    yield page
    page.close()


@pytest.fixture
def patient(clinic_dir):
    """:data:`PATIENT`, added through the clinic's API (as another dashboard or the
    command line would)."""
    return Clinic(clinic_dir).add_patient(PATIENT)


@pytest.fixture
def two_runs(live, clinic_dir, patient):
    """Two short runs of the patient (one 5 s repetition per joint; the elbow to 85°,
    then to 100°), run headless into the dashboard's runs folder and indexed."""
    clinic = Clinic(clinic_dir)
    for to_deg in (85.0, 100.0):
        protocol = Protocol(
            shoulder=JointMotion(range_deg=(0.0, 60.0), period_s=5.0, repetitions=1, ramp_s=1.0),
            elbow=JointMotion(range_deg=(5.0, to_deg), period_s=5.0, repetitions=1, ramp_s=1.0),
            settle_s=1.0)
        session = prepare(paper_reproduction().with_changes(protocol=protocol), patient)
        result = run_session(session, runs_dir=live.state.runs_dir, keep_samples=False)
        assert result.status == Status.COMPLETED, result.reason
        assert clinic.index_run(result.run_dir) is not None
    return clinic.history(patient.code)


@pytest.fixture
def chosen(page, live, patient):
    """The patient, selected in the page's patient picker."""
    wait_until(lambda: LABEL in live.state.desk.options(),  # the desk reads the clinic again
               what="the patient among the picker's entries")
    for attempt in range(3):  # a choice made as the page settles can be lost: choose again
        page.get_by_role("combobox", name="Patient", exact=True).click()
        page.get_by_role("option", name=LABEL, exact=True).click()
        try:
            wait_until(lambda: live.state.desk.patient is not None
                       and live.state.desk.patient.code == patient.code, 10.0,
                       what="the patient selected")
            break
        except AssertionError:
            if attempt == 2:
                raise
    expect(page.get_by_text(LABEL, exact=True).first).to_be_visible()
    expect(button(page, "Start")).to_be_enabled()
    return patient


def open_dialog(page, label: str, first_input: str):
    """Click ``label`` and return the dialog once its first input shows (a click during
    the panel's opening animation can be lost: then it is clicked again)."""
    expect(button(page, label)).to_be_enabled(timeout=60_000)
    dialog = page.get_by_role("dialog")
    for attempt in range(2):
        button(page, label).click()
        try:
            expect(field(dialog, first_input)).to_be_visible(timeout=5_000)
            return dialog
        except AssertionError:
            if attempt:
                raise
    raise AssertionError("unreachable")


def edit(page, live, tab: str, label: str, key: str, text: str) -> None:
    """Type ``text`` into the input ``label`` of the protocol's ``tab`` until the
    dashboard has it as ``key`` (typed during the tab's switch, it can go to the tab
    leaving; an update can also be dropped by the page, see
    :func:`test_a_new_patient_is_created_in_the_dialog_and_selected`)."""
    for attempt in range(3):
        page.get_by_role("tab", name=tab).click()
        expect(page.get_by_role("tab", name=tab)).to_have_attribute("aria-selected", "true")
        page.wait_for_function("() => document.getAnimations().length === 0")
        if attempt:  # typed again: the input must change for the page to send it
            field(page, label).fill("")
        type_into(page, label, text)
        try:
            wait_until(lambda: live.state.value(key) == text, 5.0, what=f"{key} = {text}")
            return
        except AssertionError:
            if attempt == 2:
                raise


def server_has(live, values: dict[str, str]) -> bool:
    """The operator screen's inputs labelled so hold these values on the server (what
    a button's callback reads: the browser sends what is typed a moment later)."""
    gui = live.view_of(live.state.operator).client.gui
    # The dialog's inputs are its own (dialogs.new_patient) and viser lists a GUI's
    # inputs only privately.
    handles = list(gui._gui_input_handle_from_uuid.values())
    return all(any(getattr(h, "label", None) == label and h.value == text for h in handles)
               for label, text in values.items())


def run_once(page, live) -> None:
    """Press Start and wait for the session's end (and for its row in the history)."""
    rows = len(live.state.desk.history())
    before = live.state.runner
    button(page, "Start").click()
    runner = wait_until(lambda: live.state.runner is not before and live.state.runner,
                        RUN_TIMEOUT_S, what="the session to start")
    assert runner.wait(timeout=RUN_TIMEOUT_S) is not None, "the session did not end"
    assert runner.result.status == Status.COMPLETED, runner.result.reason
    wait_until(lambda: len(live.state.desk.history()) == rows + 1, RUN_TIMEOUT_S,
               what="the run in the patient's history")
    expect(button(page, "Start")).to_be_enabled()


# -- the tests --------------------------------------------------------------------------------


def test_start_waits_for_a_patient(page, live):
    expect(page.get_by_text("Choose a patient", exact=False).first).to_be_visible()
    expect(button(page, "Start")).to_be_disabled()


def test_a_new_patient_is_created_in_the_dialog_and_selected(page, live):
    dialog = open_dialog(page, "New patient", "Code")
    expect(field(dialog, "Code")).to_have_value("P-0001")
    typed = {
        "Display name (optional)": NAME, "Birth year (optional)": "1950",
        "Height (m)": "1,72",  # a decimal comma
        "Mass (kg)": "64",
        "Shoulder passive range from (°)": "-10", "Shoulder passive range to (°)": "100",
        "Elbow passive range from (°)": "0", "Elbow passive range to (°)": "120",
    }
    for label, text in typed.items():
        # one at a time: viser's page sends the inputs' updates through one sender
        # throttled to 50 ms that keeps only the latest, so a value typed less than
        # 50 ms before the next one (in another input) never reaches the server
        type_into(dialog, label, text)
        wait_until(lambda label=label, text=text: server_has(live, {label: text}), 10.0,
                   what=f"{label} = {text!r} on the server")
    dialog.get_by_label("Sex", exact=True).click()  # nothing is assumed
    page.get_by_role("option", name="female", exact=True).click()
    wait_until(lambda: server_has(live, {"Sex": "female"}), 10.0, what="Sex on the server")
    screenshot(page, "dashboard-new-patient.png")
    button(dialog, "Create").click()
    expect(dialog).to_be_hidden()
    patient = wait_until(lambda: live.state.desk.patient, what="the patient to be selected")
    assert patient.code == "P-0001" and patient.display_name == NAME
    assert patient.height_m == 1.72 and patient.mass_kg == 64.0 and patient.birth_year == 1950
    assert patient.rom("elbow").to_deg == 120.0
    expect(page.get_by_text(LABEL, exact=True).first).to_be_visible()
    expect(page.get_by_text("born 1950, female, 1.72 m, 64 kg, right side",
                            exact=False)).to_be_visible()
    expect(page.get_by_text("Elbow: protocols within 5–115°", exact=False)).to_be_visible()
    expect(page.get_by_text("Patient added", exact=False).first).to_be_visible()
    expect(field(page, "Height (m)")).to_have_value("1.72")  # the record's body...
    expect(field(page, "Height (m)")).to_be_disabled()  # ...not the form's
    expect(button(page, "Start")).to_be_enabled()


def test_a_protocol_beyond_the_patients_range_is_marked_and_blocks_start(page, live,
                                                                             chosen):
    edit(page, live, "Elbow", "To (deg)", "elbow.to_deg", "118")
    message = page.get_by_text("Elbow 'To' is 118°", exact=False)
    expect(message).to_be_visible()
    expect(message).to_contain_text("0–120°")
    expect(message).to_contain_text("[5, 115]°")
    assert "protocol.elbow.range_deg[1]" in message.get_attribute("title")
    expect(field(page, "To (deg)")).to_have_attribute("aria-invalid", "true")
    expect(button(page, "Start")).to_be_disabled()
    screenshot(page, "dashboard-beyond-rom.png")
    edit(page, live, "Elbow", "To (deg)", "elbow.to_deg", "85")
    expect(message).to_be_hidden()
    expect(field(page, "To (deg)")).not_to_have_attribute("aria-invalid", "true")
    expect(button(page, "Start")).to_be_enabled()


def test_two_short_runs_fill_the_history_and_the_progress_plot(page, live, chosen):
    for joint in ("Shoulder", "Elbow"):  # shorten: one 5 s repetition per joint
        for label, name, text in (("Period (s)", "period_s", "5"),
                                  ("Repetitions", "repetitions", "1"),
                                  ("Ramp (s)", "ramp_s", "1")):
            edit(page, live, joint, label, f"{joint.lower()}.{name}", text)
    wait_until(lambda: (s := live.state.validate().session) is not None
               and s.protocol.elbow.repetitions == 1 and s.protocol.shoulder.period_s == 5.0
               and s.protocol.shoulder.ramp_s == 1.0, what="the shortened protocol")
    expect(button(page, "Start")).to_be_enabled()
    run_once(page, live)
    edit(page, live, "Elbow", "To (deg)", "elbow.to_deg", "100")  # further this time
    expect(button(page, "Start")).to_be_enabled()
    run_once(page, live)
    records = live.state.desk.clinic.history("P-0001")
    assert len(records) == 2 and all(r.status == "completed" for r in records)
    assert all(r.patient == "P-0001" for r in records)

    page.get_by_role("tab", name="History").click()
    rows = page.locator("table.rehab-history tbody tr")
    expect(rows).to_have_count(2)
    newest = records[-1]
    expect(rows.first).to_contain_text(when_text(newest.started_at))
    expect(rows.first).to_contain_text("completed")
    expect(rows.first).to_contain_text("1/1 / 1/1")
    lo, hi = newest.joint("elbow").range_deg
    expect(rows.first).to_contain_text(f"{round(lo)}–{round(hi)}")
    plot = page.locator(".u-title", has_text="Range of motion reached").locator("..")
    expect(plot.locator("canvas").first).to_be_visible()
    expect(page.get_by_text("No sessions to plot yet.")).to_be_hidden()
    page.wait_for_function(  # both sessions sent to the plot
        PROGRESS_PLOTS + ".some(p => p.chart.series.length === 9 && p.chart.data[1]"
        ".filter(Number.isFinite).length === 2)")
    expect(button(page, "Progress report (HTML)")).to_be_enabled()
    profile = page.get_by_text(LABEL, exact=True).first  # who the history is of
    profile.scroll_into_view_if_needed()
    expect(profile).to_be_visible()
    expect(page.get_by_text("Patient added", exact=False)).to_have_count(0, timeout=15_000)
    screenshot(page, "dashboard-history.png")


def test_the_progress_plots_draw_the_sessions(page, two_runs, chosen):
    page.get_by_role("tab", name="History").click()
    page.wait_for_function(  # both plots have both sessions
        PROGRESS_PLOTS + ".filter(p => p.chart.data[1].filter(Number.isFinite).length === 2)"
        ".length === 2")
    finite = page.evaluate(
        PROGRESS_PLOTS + ".map(p => Number.isFinite(p.chart.scales.y.min)"
        " && Number.isFinite(p.chart.scales.y.max) && p.chart.scales.y.min"
        " < p.chart.scales.y.max)")
    assert finite == [True, True], "the y scales of the range and resistance plots"
