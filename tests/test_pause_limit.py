"""A pause has a limit (``safety.max_pause_s``, the device's; a session may only shorten
it): held longer, the supervisor brings the arm to rest and the session ends as stopped,
saying why, headless as live (the check is in the loop)."""

from __future__ import annotations

import pytest

from rehab_app.device import limits_of
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.errors import InvalidInputError
from rehab_app.safety import SafetyConfig
from tests.conftest import short_session


def test_the_shipped_device_limits_a_pause_to_60_s():
    assert limits_of(short_session()).max_pause_s == 60.0


def test_a_pause_longer_than_the_limit_ends_the_session_at_rest():
    session = short_session(duration_s=3.0, safety=SafetyConfig(max_pause_s=5.0))
    runner = SessionRunner(session, runs_dir=None)
    runner.call_at(1000, runner.pause)  # never resumed
    result = runner.run()
    assert result.status == Status.STOPPED
    assert result.reason == "paused longer than the 5 s allowed: the arm was brought to " \
                            "rest and the session ended"
    assert 6.0 < result.t[-1] < 8.0  # paused at 1 s, stopped 5 s later, then at rest
    stops = [e for e in result.events if e.kind == "stop"]
    assert stops and stops[-1].detail == result.reason


def test_a_pause_within_the_limit_goes_on():
    session = short_session(duration_s=3.0, safety=SafetyConfig(max_pause_s=5.0))
    runner = SessionRunner(session, runs_dir=None)
    runner.call_at(1000, runner.pause)
    runner.call_at(4000, runner.resume)
    result = runner.run()
    assert result.ran_as_planned


def test_a_session_may_not_lengthen_the_devices_pause_limit():
    with pytest.raises(InvalidInputError) as refused:
        short_session(safety=SafetyConfig(max_pause_s=120.0))
    (problem,) = refused.value.problems
    assert problem.field == "safety.max_pause_s" and "the device's 60.0" in problem.allowed
