"""A patient's sessions in a real browser: what the page shows before Start is what runs.

The fixtures are those of :mod:`tests.test_patients_browser` (a dashboard of its own per
test, the patient :data:`~tests.test_patients_browser.PATIENT` chosen in the page).
"""

from __future__ import annotations

import pytest

from tests.browser import expect, field, screenshot
from tests.dashboard_helpers import wait_until
from tests.test_patients_browser import (
    browser,
    chosen,
    clinic_dir,
    live,
    page,
    patient,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

__all__ = ["browser", "chosen", "clinic_dir", "live", "page", "patient"]  # fixtures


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
