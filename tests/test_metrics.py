"""The typed metrics: what a run writes reads back equal, older files read, and a file that
is not a run's metrics is refused naming the field."""

from __future__ import annotations

import json

import pytest

from rehab_app.engine.runner import run_session
from rehab_app.metrics import Metrics, MetricsError
from rehab_app.recording import read_run


def test_a_recorded_run_reads_back_as_the_metrics_it_returned(short, tmp_path):
    result = run_session(short, runs_dir=tmp_path)
    on_disk = json.loads((result.run_dir / "metrics.json").read_text())
    assert Metrics.from_json(on_disk) == result.metrics
    assert read_run(result.run_dir).metrics == result.metrics
    assert result.metrics.to_json() == on_disk
    assert isinstance(result.metrics.rmse_deg, tuple) and len(result.metrics.rmse_deg) == 2


def test_fields_of_other_versions_are_kept_in_their_place():
    data = {"status": "completed", "duration_s": 2.0, "scheduling": "SCHED_OTHER",
            "made_by": {"tool": "a later version"}}
    metrics = Metrics.from_json(data)
    assert metrics.extra == {"scheduling": "SCHED_OTHER", "made_by": {"tool": "a later version"}}
    assert metrics.to_json()["made_by"] == {"tool": "a later version"}
    assert metrics.rmse_deg is None and metrics.events == ()


def test_an_older_file_without_the_newer_metrics_reads():
    metrics = Metrics.from_json({"status": "stopped", "stop_reason": "therapist pressed Stop",
                                 "rmse_deg": [0.1, 0.2]})
    assert metrics.reason == "therapist pressed Stop"
    assert metrics.rmse_deg == (0.1, 0.2) and metrics.chattering_rms_nm is None


def test_the_bus_timing_of_a_run_over_drives_is_its_own_field_and_written_back():
    bus = {"cycles": 10.0, "late_cycles": 0.0, "round_trip_median_s": 0.001}
    metrics = Metrics.from_json({"status": "completed", "bus": bus})
    assert metrics.bus == bus and "bus" not in metrics.extra
    assert metrics.to_json()["bus"] == bus
    assert "bus" not in Metrics(status="completed").to_json()


@pytest.mark.parametrize("data, field", [
    ([], "not an object"),
    ({"status": "finished"}, "status"),
    ({"rmse_deg": [0.1]}, "rmse_deg"),
    ({"rmse_deg": [0.1, "x"]}, "rmse_deg"),
    ({"steps": True}, "steps"),
    ({"fault_reason": 3}, "fault_reason"),
    ({"range_reached_deg": [[0, 1], [2]]}, "range_reached_deg"),
    ({"events": ["start"]}, "events"),
    ({"lag": [1, 2]}, "lag"),
    ({"bus": 0.001}, "bus"),
])
def test_what_is_not_a_runs_metrics_is_refused_by_field(data, field):
    with pytest.raises(MetricsError, match=field):
        Metrics.from_json(data)
