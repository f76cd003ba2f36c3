"""No run of any kind ends with a joint faster than the rest speed: random durations,
random Stop, pause, resume and emergency-stop times, every controller, every shipped
session (a property, Hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.device import limits_of
from rehab_app.engine.runner import SessionRunner
from rehab_app.session_files import list_sessions
from tests.conftest import SESSIONS, short_session

SHIPPED = {e.session.name: e.session for e in list_sessions(SESSIONS)}
SESSIONS_TRIED = {"short": short_session(), **SHIPPED}
COMMANDS = ("pause", "resume", "stop", "emergency_stop")


def rest_speed_rad_s(session) -> float:
    return math.radians(limits_of(session).safe_stop.rest_speed_deg_s)


@st.composite
def runs(draw):
    name = draw(st.sampled_from(sorted(SESSIONS_TRIED)))
    controller = draw(st.sampled_from(CONTROLLER_NAMES))
    duration_s = draw(st.floats(0.05, 3.0))
    session = SESSIONS_TRIED[name].with_changes(controller=default_config(controller),
                                                duration_s=round(duration_s, 3))
    steps = round(duration_s * 1000)
    commands = draw(st.lists(st.tuples(st.integers(0, steps + 500), st.sampled_from(COMMANDS)),
                             max_size=5))
    # A pause holds the arm until someone resumes or stops: the operator stops at last.
    return session, [*sorted(commands), (steps + 3000, "stop")]


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(runs())
def test_no_run_ends_with_the_arm_moving(run):
    session, commands = run
    runner = SessionRunner(session, runs_dir=None)
    for step, command in commands:
        runner.call_at(step, getattr(runner, command))
    result = runner.run()
    speed = np.abs(result.joint("dq")[-1])
    assert result.status.finished
    assert speed.max() < rest_speed_rad_s(session), (
        f"{session.name}/{session.controller.name}: {result.status.value} "
        f"({result.reason}) at {np.degrees(speed).round(2)} °/s")
    if not result.ran_as_planned:
        assert result.reason, "a run that did not end as planned says why"
