"""A patient's sessions in a real browser: what the page shows before Start is what runs;
a note on a run; the New patient dialog's problems, each at its field; the progress plots
(a session per place, dates day first).

The fixtures are those of :mod:`tests.test_patients_browser` (a dashboard of its own per
test, the patient :data:`~tests.test_patients_browser.PATIENT` chosen in the page).
"""

from __future__ import annotations

import datetime
import pathlib

import pytest

from rehab_app.run_records import read_note

from rehab_app.dashboard.dialogs import SEX_UNCHOSEN
from tests.browser import button, expect, field, open_page, screenshot, type_into
from tests.dashboard_helpers import wait_until
from tests.test_patients_browser import (
    PROGRESS_PLOTS,
    browser,
    chosen,
    clinic_dir,
    live,
    open_dialog,
    page,
    patient,
    two_runs,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

__all__ = ["browser", "chosen", "clinic_dir", "live", "page", "patient",
           "two_runs"]  # fixtures


def test_a_session_file_chosen_for_a_patient_shows_the_patients_body(page, live, chosen):
    page.get_by_label("Session file", exact=True).click()
    page.get_by_role("option", name="shoulder-elbow", exact=True).click()
    wait_until(lambda: live.state.source == "shoulder-elbow", what="the session to load")
    expect(page.get_by_text("Loaded: shoulder-elbow", exact=False)).to_be_visible()
    expect(field(page, "Height (m)")).to_have_value("1.72")
    expect(field(page, "Mass (kg)")).to_have_value("64")
    expect(field(page, "Height (m)")).to_be_disabled()
    expect(page.get_by_label("Subject", exact=True)).to_have_value("Custom")
    screenshot(page, "dashboard-patient-session-subject.png")
    session = live.state.valid_session()
    assert (session.subject.height_m, session.subject.mass_kg) == (1.72, 64.0)


def test_a_note_typed_on_a_run_is_saved_kept_through_a_refresh_and_in_its_report(
    page, live, two_runs
):
    page.get_by_text("Results", exact=True).click()
    button(page, "Refresh list").click()
    expect(button(page, "Report (HTML)")).to_be_enabled()
    save = button(page, "Save note")
    expect(save).to_be_disabled()  # nothing typed yet
    note = page.get_by_role("textbox", name="Therapist note", exact=True)
    note.fill("Tolerated well; less tone at the elbow.")
    expect(save).to_be_enabled()
    button(page, "Refresh list").click()  # the list read again keeps what is typed
    wait_until(lambda: live.view_of(live.state.operator).results.note.value
               == "Tolerated well; less tone at the elbow.", what="the note on the server")
    expect(note).to_have_value("Tolerated well; less tone at the elbow.")
    save.click()
    expect(page.get_by_text("Note saved", exact=True).first).to_be_visible()
    expect(save).to_be_disabled()  # saved: nothing new to save
    expect(note).to_have_value("Tolerated well; less tone at the elbow.")
    run = live.state.recent_runs()[0]
    assert read_note(run.path) == "Tolerated well; less tone at the elbow."
    with page.expect_download() as download:
        button(page, "Report (HTML)").click()
    report = pathlib.Path(download.value.path()).read_text(encoding="utf-8")
    assert "Tolerated well; less tone at the elbow." in report and "No note" not in report
    screenshot(page, "dashboard-note-saved.png")


def test_the_new_patient_dialog_starts_empty_and_marks_each_problem_at_its_field(page, live):
    dialog = open_dialog(page, "New patient", "Code")
    for label in ("Height (m)", "Mass (kg)"):
        expect(field(dialog, label)).to_have_value("")
    expect(dialog.get_by_label("Sex", exact=True)).to_have_value(SEX_UNCHOSEN)
    button(dialog, "Create").click()
    height, mass = field(dialog, "Height (m)"), field(dialog, "Mass (kg)")
    for box in (height, mass):
        expect(box).to_have_attribute("aria-invalid", "true")  # red, at the field
    errors = dialog.locator(".rehab-field-error")
    expect(errors.filter(has_text="Height")).to_have_count(1)
    expect(errors.filter(has_text="Sex")).to_have_count(1)
    below_height = height.bounding_box()["y"] + height.bounding_box()["height"]
    message = errors.filter(has_text="Height").bounding_box()
    assert 0 <= message["y"] - below_height < 40, "the message is under its input"
    screenshot(page, "dashboard-new-patient-errors.png")
    type_into(dialog, "Height (m)", "1,72")  # corrected: its message goes
    expect(errors.filter(has_text="Height")).to_have_count(0)
    expect(height).not_to_have_attribute("aria-invalid", "true")
    expect(mass).to_have_attribute("aria-invalid", "true")
    assert live.state.desk.patient is None, "nothing was added"
    button(dialog, "Cancel").click()
    expect(dialog).to_be_hidden()


def test_same_day_sessions_get_their_own_places_and_dates_are_day_first(page, two_runs,
                                                                        chosen):
    page.get_by_role("tab", name="History").click()
    plots = PROGRESS_PLOTS + (".map(p => ({x: Array.from(p.chart.data[0]), "
                              "finite: Array.from(p.chart.data[1]).map(Number.isFinite), "
                              "label: p.chart.axes[0].label}))")
    drawn = wait_until(lambda: (found := page.evaluate(plots)) and all(
        sum(p["finite"]) == 2 for p in found) and len(found) == 2 and found, 60.0,
        what="both sessions in both plots")
    day = datetime.date.fromisoformat(two_runs[-1].started_at[:10]).strftime("%d.%m.%Y")
    for plot in drawn:
        places = [x for x, shown in zip(plot["x"], plot["finite"], strict=True) if shown]
        assert places == [1.0, 2.0], plot  # a minute apart, yet a session's width apart
        assert plot["label"] == f"session ({day})", plot
    screenshot(page, "dashboard-progress-same-day.png")


def test_a_refused_value_on_a_tab_not_shown_marks_its_tab(page, live, chosen):
    page.get_by_role("tab", name="Shoulder").click()
    elbow = page.get_by_role("tab", name="Elbow")
    mark = "svg.icon-tabler-alert-triangle"  # ⚠ beside the tab's name
    expect(elbow.locator(mark)).to_have_count(0)
    live.state.set_value("elbow.to_deg", "118")  # beyond the patient's range less 5°
    expect(elbow.locator(mark)).to_have_count(1)
    expect(page.get_by_role("tab", name="Shoulder").locator(mark)).to_have_count(0)
    screenshot(page, "dashboard-refused-on-another-tab.png")
    live.state.set_value("elbow.to_deg", "85")
    expect(elbow.locator(mark)).to_have_count(0)


def test_the_new_patient_dialogs_create_is_in_view_in_a_small_window(browser, live):
    viewport = {"width": 1366, "height": 768}
    page = open_page(browser, live.link, viewport)
    try:
        dialog = open_dialog(page, "New patient", "Code")
        button(dialog, "Create").click()  # refused: messages under the fields lengthen it
        expect(dialog.locator(".rehab-field-error").first).to_be_visible()
        type_into(dialog, "Notes (optional)", "Left-handed.\nWears glasses.\nHearing aid.")
        field(dialog, "Code").scroll_into_view_if_needed()  # back to the form's top
        expect(field(dialog, "Code")).to_be_in_viewport()
        for name in ("Create", "Cancel"):
            expect(button(dialog, name)).to_be_visible()
            box = button(dialog, name).bounding_box()
            assert box["y"] >= 0 and box["y"] + box["height"] <= viewport["height"], name
            centre = [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2]
            assert page.evaluate("([x, y, name]) => document.elementFromPoint(x, y)"
                                 "?.closest('button')?.textContent.trim() === name",
                                 [*centre, name]), f"{name} is covered"
        screenshot(page, "dashboard-new-patient-1366x768.png")
        button(dialog, "Cancel").click()
        expect(dialog).to_be_hidden()
    finally:
        page.close()
