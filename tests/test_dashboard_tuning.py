"""Tune for this patient, from the dashboard: the search runs in the background with its
progress, proposes gains next to the current ones with the trade-off plot, changes
nothing until applied, and a session started with the applied gains records that they
came from tuning."""

from __future__ import annotations

import json

import pytest

from rehab_app.clinic import Clinic
from rehab_app.dashboard.tune import TuningJob
from rehab_app.errors import SessionStateError
from tests.test_dashboard_patients import (
    LABEL,
    PATIENT,
    patients_dashboard,
    run_to_the_end,
    tick_until,
)

pytestmark = pytest.mark.slow  # live dashboards running a tuning search each


def test_tuning_for_a_patient_proposes_and_applies_only_when_accepted(tmp_path):
    Clinic(tmp_path / "clinic").add_patient(PATIENT)
    with patients_dashboard(tmp_path, tabs=2) as (dashboard, operator, viewer):
        state = dashboard.state
        assert dashboard.select_patient(operator.handle, LABEL)
        before = dict(state.values())
        panel = operator.view.gains_panel.tune
        assert not panel.start.disabled and viewer.view.gains_panel.tune.start.disabled
        assert not dashboard.start_tuning(viewer.handle), "a viewer does not tune"
        job = state.start_tuning(operator.view.id, budget=12, duration_s=4.0)
        assert isinstance(job, TuningJob)
        assert job.session.patient == "P-0001"  # the patient's model
        try:
            state.start(operator.view.id)
        except SessionStateError as exc:
            assert "tuning is running" in str(exc)
        else:
            raise AssertionError("a session started while tuning ran")
        dashboard.tick()
        assert panel.progress.visible or job.finished
        tick_until(dashboard, lambda: job.finished, timeout_s=120.0, what="the search")
        assert job.error is None, job.error
        dashboard.tick()
        assert "proposed" in panel.summary.content and "current" in panel.summary.content
        assert panel.apply.visible and panel.plot.visible
        assert panel.plot.image.shape[2] == 3 and panel.plot.image.shape[0] > 100
        assert state.values() == before, "nothing changes before Apply"
        proposed = job.proposed_gains
        assert dashboard.apply_tuning(operator.handle)
        dashboard.tick()
        gains = state.valid_session().controller.gains
        assert gains.model_dump(mode="json") == proposed
        assert not panel.apply.visible
        runner = run_to_the_end(dashboard, operator)
        events = json.loads((runner.run_dir / "metrics.json").read_text())["events"]
        tuned = [e for e in events if e["kind"] == "gains"]
        assert tuned and tuned[0]["detail"].startswith("gains from tuning for this patient")


def test_tuning_is_refused_while_a_session_runs(tmp_path):
    Clinic(tmp_path / "clinic").add_patient(PATIENT)
    with patients_dashboard(tmp_path) as (dashboard, operator):
        assert dashboard.select_patient(operator.handle, LABEL)
        assert dashboard.start(operator.handle)
        assert not dashboard.start_tuning(operator.handle)
        assert any("session is running" in str(n) for n in operator.notifications)
        dashboard.stop(operator.handle)
        assert dashboard.state.runner.wait(timeout=60) is not None


def test_tuning_is_refused_on_a_device_of_canopen_drives(tmp_path, monkeypatch):
    from rehab_app import device
    from tests.conftest import REPO

    monkeypatch.setenv(device.ENV, str(REPO / "urdf" / "canopen-sim.device.json"))
    Clinic(tmp_path / "clinic").add_patient(PATIENT)
    with patients_dashboard(tmp_path) as (dashboard, operator):
        assert dashboard.select_patient(operator.handle, LABEL)
        assert not dashboard.start_tuning(operator.handle)
        assert any("many simulated arms" in str(n) and "plant is canopen" in str(n)
                   for n in operator.notifications)
        assert dashboard.state.tuning is None
