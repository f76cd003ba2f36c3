"""What the panels say: problems under their folder, status lines, metrics tables."""

from __future__ import annotations

import pathlib

import numpy as np

from rehab_app.dashboard.text import (
    RED,
    escape,
    final_metrics,
    live_metrics,
    problem_sections,
    run_summary,
    status_text,
)
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import Problem
from rehab_app.recording import RunInfo


def snapshot(status: Status, reason: str | None = None, **metrics) -> Snapshot:
    return Snapshot(
        status=status, reason=reason, t_s=12.5, protocol_t_s=12.0, duration_s=31.0,
        repetition=(2, 3), samples=np.zeros((0, LAYOUT.width)), sample_count=0,
        metrics=metrics, lag_s=0.0004, steps_per_s=999.0, warnings=(),
        run_dir=pathlib.Path("runs/20250101-120000-paper"),
    )


def test_escape_leaves_no_markup():
    assert escape("<b>x</b> | *y*") == "&lt;b&gt;x&lt;/b&gt; &#124; &#42;y&#42;"


def test_problems_go_under_the_folder_of_their_input_and_name_it():
    problems = (
        Problem("protocol.elbow.period_s", 2.0, "gives a peak speed of 125.7°/s"),
        Problem("controller.gains.p", 8, "must be an odd integer"),
        Problem("subject.height_m", 3.0, "input should be less than or equal to 2.1"),
        Problem("seed", -1, "input should be greater than or equal to 0"),
    )
    sections = problem_sections(problems, "aitsmc")
    assert "Elbow · Period (s)" in sections["protocol"]
    assert "protocol.elbow.period_s = 2.0: gives a peak speed" in sections["protocol"]
    assert "p (odd, &gt; q)" in sections["controller"]
    assert "Height (m)" in sections["session"] and "seed = -1" in sections["session"]
    assert all(RED in text for text in sections.values())


def test_a_unions_not_a_number_is_dropped_beside_the_error_of_its_item():
    problems = (
        Problem("controller.gains.alpha", [0.0, 1.0], "input should be a valid number"),
        Problem("controller.gains.alpha[0]", 0.0, "input should be greater than 0"),
    )
    text = problem_sections(problems, "aitsmc")["controller"]
    assert "valid number" not in text and "alpha[0] = 0.0" in text


def test_no_problems_no_text():
    assert problem_sections((), "aitsmc") == {"session": "", "protocol": "", "controller": ""}


def test_status_lines():
    assert status_text(None, valid=True) == "**Status: ready**"
    assert "not ready" in status_text(None, valid=False)
    assert "**Status: running**" in status_text(snapshot(Status.RUNNING), True)
    assert "**Status: pausing**" in status_text(snapshot(Status.RUNNING), True, pausing=True)
    fault = status_text(snapshot(Status.FAULT, "tracking error <10°>"), True)
    assert "Status: fault" in fault and "tracking error &lt;10°&gt;" in fault and RED in fault
    assert "20250101-120000-paper" in fault


def test_metrics_tables_have_units_and_loop_health():
    live = live_metrics(snapshot(Status.RUNNING, rmse_deg=[0.1, 0.2],
                                 max_abs_error_deg=[0.5, None], peak_torque_nm=[3.0, 2.0]))
    assert "RMSE (deg)" in live and "| 0.10 | 0.20 |" in live and "| 0.50 | – |" in live
    assert "peak &#124;u&#124; (N·m)" in live
    assert "lag behind wall clock 0.4 ms" in live and "999 steps/s" in live
    final = final_metrics({"rmse_deg": [0.1, 0.2], "duration_s": 31.0, "wall_time_s": 31.2,
                           "steps": 31000, "lag": {"p50_s": 0.0, "p99_s": 0.0011,
                                                   "max_s": 0.004},
                           "warnings": [{"t_s": 1.0, "message": "loop is late"}]})
    assert "31.0 s simulated in 31.2 s wall time (994 steps/s)" in final
    assert "p99 1.1 ms" in final and "1 warning(s); last: loop is late" in final


def test_a_run_summary_names_its_status_and_reason():
    run = RunInfo(pathlib.Path("runs/x"), "gentle-elbow", "stopped",
                  {"status": "stopped", "stop_reason": "emergency stop", "rmse_deg": [0.1, 0.3]})
    text = run_summary(run)
    assert "**gentle-elbow**: stopped — emergency stop" in text and "| 0.10 | 0.30 |" in text
