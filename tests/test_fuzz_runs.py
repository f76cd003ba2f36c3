"""Fuzzed sessions that load are run: every shipped session with numbers changed at
random places (within what the files accept), cut short at a random time, with a random
Stop, pause or emergency stop. No run ends with a joint faster than the rest speed unless
its record says why (the arm could not be brought to rest, the simulation diverged)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rehab_app.device import limits_of
from rehab_app.engine.runner import SessionRunner
from rehab_app.errors import InvalidInputError
from rehab_app.session_files import session_from_data
from tests.test_fuzz import DOCUMENTS, changed, leaves

def _at(data: object, leaf: tuple) -> object:
    for part in leaf:
        data = data[part]  # type: ignore[index]
    return data


NUMBER_LEAVES = {  # the numbers of each document (not its format version)
    name: [leaf for leaf in leaves(data)
           if type(_at(data, leaf)) in (int, float) and leaf[0] != "format_version"]
    for name, data in DOCUMENTS.items()
}
ENDED_MOVING = ("not brought to rest", "simulation unstable")
"""What the record of a run that ended with the arm moving says (the only such ends)."""


@st.composite
def fuzzed_runs(draw):
    name = draw(st.sampled_from(sorted(DOCUMENTS)))
    data = copy.deepcopy(DOCUMENTS[name])
    for leaf in draw(st.lists(st.sampled_from(NUMBER_LEAVES[name]), max_size=3)):
        value = _at(data, leaf)
        factor = draw(st.sampled_from([0.0, 0.25, 0.5, 2.0, 4.0, -1.0]))
        new = value * factor
        data = changed(data, leaf, round(new) if isinstance(value, int) else new)
    data["duration_s"] = draw(st.sampled_from([0.2, 0.7, 1.5, 2.5]))
    command = draw(st.sampled_from([None, "stop", "pause", "emergency_stop"]))
    at_step = draw(st.integers(0, 2500))
    return name, data, command, at_step


@pytest.mark.slow
@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(fuzzed_runs())
def test_a_fuzzed_session_that_loads_ends_at_rest_or_says_why(run):
    name, data, command, at_step = run
    try:
        session = session_from_data(data, source=name)
    except InvalidInputError:
        event("refused")
        return  # test_fuzz checks how
    runner = SessionRunner(session, runs_dir=None)
    if command is not None:
        runner.call_at(at_step, getattr(runner, command))
    runner.call_at(at_step + 4000, runner.stop)  # a pause is held until a stop
    result = runner.run()
    event(f"ran: {result.status.value}")
    rest = math.radians(limits_of(session).safe_stop.rest_speed_deg_s)
    speed = float(np.abs(result.joint("dq")[-1]).max()) if len(result.t) else 0.0
    if speed >= rest:
        assert result.status.value == "fault" and result.reason.startswith(ENDED_MOVING), (
            f"{name}: {result.status.value} ({result.reason}) at "
            f"{math.degrees(speed):.2f} °/s")
