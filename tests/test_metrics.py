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


def test_the_first_cycles_max_error_is_measured_apart_from_the_steady_state():
    """Rows before ``steady_after_s`` give the first cycle's largest error, rows after it
    the steady-state RMSE; the whole-run RMSE and max error count both (one kernel)."""
    import numpy as np

    from rehab_app.engine.jit import records
    from rehab_app.engine.kernels import metrics as km
    from rehab_app.engine.layout import LAYOUT, MODE_RUNNING
    from rehab_app.recording import metrics_summary

    rows = np.zeros((2000, LAYOUT.width))
    rows[:, LAYOUT.index("t")] = np.arange(2000) * 0.001
    rows[:, LAYOUT.index("mode")] = MODE_RUNNING
    e = np.zeros((2000, 2))
    e[300] = (0.02, -0.01)  # first cycle: t < 1 s
    e[1000:] = (0.001, 0.002)  # steady state
    e[1500] = (-0.05, 0.0)
    rows[:, LAYOUT.span("q_d")] = e
    m = records(np.zeros(1, km.METRICS))[0]
    km.add_rows(m, rows, 0.001, 1.0)
    summary = metrics_summary(m, 0.001, 1.0)
    np.testing.assert_allclose(summary["first_cycle_max_error_deg"], np.degrees([0.02, 0.01]),
                               rtol=1e-5)
    np.testing.assert_allclose(summary["max_abs_error_deg"], np.degrees([0.05, 0.01]),
                               rtol=1e-5)
    steady = e[1000:]
    np.testing.assert_allclose(summary["rmse_steady_deg"],
                               np.degrees(np.sqrt((steady ** 2).mean(axis=0))), rtol=1e-5)
    np.testing.assert_allclose(summary["rmse_deg"], np.degrees(np.sqrt((e ** 2).mean(axis=0))),
                               rtol=1e-5)
    metrics = Metrics().with_summary(summary)
    assert metrics.first_cycle_max_error_deg == pytest.approx(tuple(np.degrees([0.02, 0.01])),
                                                              rel=1e-5)
