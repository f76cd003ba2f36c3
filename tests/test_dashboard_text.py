"""What the panels say: problems at their inputs, status lines, progress, metrics."""

from __future__ import annotations

import pathlib

import numpy as np

from rehab_app.dashboard.control import Latch, Takeover
from rehab_app.dashboard.text import (
    GREEN,
    ORANGE,
    RED,
    escape,
    field_problems,
    final_metrics,
    live_metrics,
    loaded_note,
    loop_text,
    progress_text,
    role_text,
    run_summary,
    status_text,
    upload_problems,
    watchdog_text,
)
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.runner import Snapshot, Status
from rehab_app.errors import Problem
from rehab_app.metrics import Metrics
from rehab_app.protocols import paper_reproduction
from rehab_app.recording import RunInfo


def snapshot(status: Status, reason: str | None = None, protocol_t_s: float = 12.0,
             **metrics) -> Snapshot:
    return Snapshot(
        status=status, reason=reason, t_s=12.5, protocol_t_s=protocol_t_s, duration_s=31.0,
        repetition=(2, 3), samples=np.zeros((0, LAYOUT.width)), sample_count=0,
        metrics=Metrics.from_json(metrics), lag_s=0.0004, steps_per_s=999.0, warnings=(),
        run_dir=pathlib.Path("runs/20250101-120000-paper"),
    )


def test_escape_leaves_no_markup():
    assert escape("<b>x</b> | *y*") == "&lt;b&gt;x&lt;/b&gt; &#124; &#42;y&#42;"


def test_problems_go_to_their_input_in_plain_words_with_the_technical_line_kept():
    problems = (
        Problem("protocol.elbow.range_deg[1]", 170.0,
                "must be within the elbow joint limits [-5, 145] deg", "joint_limits",
                {"joint": "elbow", "low_deg": -5.0, "high_deg": 145.0}),
        Problem("controller.gains.p", 8, "must be an odd integer", "odd_integer", {"value": 8}),
        Problem("seed", -1, "input should be greater than or equal to 0", "greater_than_equal",
                {"ge": 0}),
    )
    by_field, sections = field_problems(problems, "aitsmc")
    plain, technical = by_field["elbow.to_deg"]
    assert plain == "Elbow 'To' is 170°; this elbow moves between −5° and 145°"
    assert technical.startswith("protocol.elbow.range_deg[1] = 170.0")
    assert "aitsmc.p" in by_field
    assert "seed" not in by_field and "seed" in sections["session"] and RED in sections["session"]
    assert sections["protocol"] == "" and sections["controller"] == ""


def test_a_unions_not_a_number_is_dropped_beside_the_error_of_its_item():
    problems = (
        Problem("controller.gains.alpha", [0.0, 1.0], "input should be a valid number",
                "float_type"),
        Problem("controller.gains.alpha[0]", 0.0, "input should be greater than 0",
                "greater_than", {"gt": 0}),
    )
    by_field, _ = field_problems(problems, "aitsmc")
    plain, technical = by_field["aitsmc.alpha"]
    assert "valid number" not in plain and technical.startswith("controller.gains.alpha[0]")


def test_every_problem_of_an_upload_is_listed():
    problems = (Problem("seed", True, "input should be a valid integer"),
                Problem("protocol.elbow.period_s", 1.0, "gives a peak speed of 125.7°/s"),
                Problem("subject.height_m", 3.0, "input should be less than or equal to 2.1"))
    text = upload_problems(problems)
    assert text.count("\n- ") == 2 and text.startswith("- ")
    assert "protocol.elbow.period_s = 1.0" in text and "Height" in text


def test_status_lines():
    assert status_text(None, valid=True) == "**Ready**"
    assert "Not ready" in status_text(None, valid=False)
    assert "**Running**" in status_text(snapshot(Status.RUNNING), True)
    assert "**Pausing…**" in status_text(snapshot(Status.RUNNING), True, pausing=True)
    assert "Paused" in status_text(snapshot(Status.PAUSED), True)
    assert "Stopping safely" in status_text(snapshot(Status.STOPPING), True)
    reason = ("tracking error 12.3° on elbow for 0.25 s (limit 10° for 0.25 s) <b>")
    fault = status_text(snapshot(Status.FAULT, reason), True)
    assert "did not follow" in fault and RED in fault
    assert "<details>" in fault and "&lt;b&gt;" in fault and "<b>" not in fault.split("**")[0]
    assert "20250101-120000-paper" in fault
    # The duration the session was given was reached: the expected end, in green.
    finished = status_text(snapshot(Status.STOPPED, "duration reached"), True)
    assert "duration it was given was reached" in finished and GREEN in finished
    assert ORANGE in status_text(snapshot(Status.STOPPED, "stopped by the user"), True)


def test_a_latched_emergency_stop_comes_first_and_says_what_to_do():
    latch = Latch(0.0, 1)
    ready = status_text(None, True, latch=latch)
    assert ready.startswith('<span style="color:' + RED) and "screen 2" in ready
    assert "Acknowledge to continue" in ready and "Ready" not in ready
    stopped = status_text(snapshot(Status.STOPPED, "emergency stop pressed on the dashboard "
                                   "(screen 2)"), True, latch=latch)
    assert stopped.count("Emergency stop") == 1 and "<details>" in stopped


def test_the_watchdog_warning_counts_down():
    assert watchdog_text(None, 5.0) == ""
    assert "stops in 4 s" in watchdog_text(1.2, 5.0)
    assert "stops in 0 s" in watchdog_text(7.0, 5.0)


def test_a_silent_operator_screen_is_shown_as_not_responding_once_it_missed_heartbeats():
    assert watchdog_text(None, 5.0, silent_s=0.4) == "", "between two heartbeats"
    assert watchdog_text(None, 5.0, silent_s=1.4) == ""
    warning = watchdog_text(None, 5.0, silent_s=1.6)
    assert "Operator screen not responding" in warning and "stops in 4 s" in warning
    assert "No operator screen" in watchdog_text(1.0, 5.0, silent_s=3.0), "gone says gone"


def test_progress_names_each_joints_repetition_and_the_time_left():
    session = paper_reproduction()
    text = progress_text(snapshot(Status.RUNNING, protocol_t_s=12.0), session)
    assert text == "Shoulder 2/3 · Elbow 2/3 · 19 s left"
    done = progress_text(snapshot(Status.COMPLETED, protocol_t_s=31.0), session)
    assert done.endswith("31 s of 31 s") and "3/3" in done


def test_who_operates_as_each_screen_sees_it():
    assert role_text(0, 0, None) == "You operate this session from this screen."
    assert "screen 3 asks" in role_text(0, 0, Takeover(2, 0.0))
    assert role_text(1, 0, None) == "Viewing: screen 1 operates."
    assert "Waiting" in role_text(1, 0, Takeover(1, 0.0))
    assert "Nobody operates" in role_text(1, None, None)


def test_the_loaded_session_and_unsaved_changes_are_named():
    assert loaded_note("gentle-elbow", False, ()) == "Loaded: **gentle-elbow**"
    note = loaded_note("gentle<elbow>", True, ("bad.json",))
    assert "unsaved changes" in note and "gentle&lt;elbow&gt;" in note and "bad.json" in note


def test_metrics_tables_have_units_and_say_how_long_the_arm_was_paused():
    live = live_metrics(snapshot(Status.RUNNING, rmse_deg=[0.1, 0.2],
                                 max_abs_error_deg=[0.5, None], peak_torque_nm=[3.0, 2.0]))
    assert "RMSE (°)" in live and "| 0.10 | 0.20 |" in live and "| 0.50 | – |" in live
    assert "peak torque (N·m)" in live and "Paused" not in live
    final = final_metrics(Metrics.from_json({"rmse_deg": [0.1, 0.2], "paused_s": 4.25}))
    assert "Paused 4.2 s" in final or "Paused 4.3 s" in final


def test_the_loops_timing_is_for_the_engineer():
    assert "lag behind wall clock 0.4 ms" in loop_text(snapshot(Status.RUNNING))
    final = loop_text(None, Metrics.from_json({
        "duration_s": 31.0, "wall_time_s": 31.2, "steps": 31000,
        "lag": {"p50_s": 0.0, "p99_s": 0.0011, "max_s": 0.004},
        "warnings": [{"t_s": 1.0, "message": "loop is late"}]}))
    assert "31.0 s simulated in 31.2 s wall time (994 steps/s)" in final
    assert "p99 1.1 ms" in final and "1 warning(s); last: loop is late" in final
    assert "Bus" not in final  # the simulation has none


def test_the_loops_timing_over_a_devices_drives_has_the_bus_round_trip():
    final = loop_text(None, Metrics.from_json({
        "duration_s": 4.0, "wall_time_s": 4.1, "steps": 4000,
        "bus": {"cycles": 4000.0, "late_cycles": 2.0, "round_trip_median_s": 0.00102,
                "round_trip_p95_s": 0.0025, "round_trip_max_s": 0.0123}}))
    assert ("Bus (SYNC → TPDOs → RPDO): median 1.02 ms, p95 2.50 ms, max 12.30 ms; "
            "2 late of 4000 cycles") in final


def test_a_run_summary_says_how_it_ended_in_plain_words():
    run = RunInfo(pathlib.Path("runs/x"), "gentle-elbow", "stopped",
                  Metrics.from_json({"status": "stopped", "stop_reason": "emergency stop "
                                     "pressed on the dashboard (screen 1)",
                                     "rmse_deg": [0.1, 0.3]}))
    text = run_summary(run)
    assert text.startswith("**gentle-elbow**: Emergency stop") and "| 0.10 | 0.30 |" in text
    assert "<details>" in text
    damaged = run_summary(RunInfo(pathlib.Path("runs/y"), "y", "damaged", Metrics(),
                                  problem="metrics.json: <bad>", label="y"))
    assert "damaged" in damaged and "&lt;bad&gt;" in damaged
