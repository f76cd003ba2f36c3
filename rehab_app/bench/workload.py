"""The session the speed benchmarks run: the paper's experiment, repeated to fill a length.

Both the headless part (:mod:`rehab_app.bench.speed`) and the live part
(:mod:`rehab_app.bench.live`) run it.
"""

from __future__ import annotations

import math

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.session_files import session_from_data, session_to_json_data


def speed_session(duration_s: float) -> Session:
    """The paper's experiment with its cycles repeated to last ``duration_s`` (s)."""
    data = session_to_json_data(paper_reproduction())
    motions = [data["protocol"][j] for j in JOINT_NAMES if data["protocol"].get(j)]
    cycle_s = max(m["period_s"] + 2.0 * m.get("hold_s", 0.0) for m in motions)
    # As many whole cycles as fit, then rest: the protocol itself lasts ``duration_s`` and
    # ends at rest (a duration that cut it short would add the safe stop's steps).
    repetitions = max(1, math.floor(duration_s / cycle_s))
    for motion in motions:
        motion["repetitions"] = repetitions
    settle_s = duration_s - repetitions * cycle_s
    if settle_s >= 0.0:
        data["protocol"]["settle_s"] = settle_s
    data.update(name="speed-benchmark", duration_s=None if settle_s >= 0.0 else duration_s,
                description="The paper's protocol repeated (speed benchmark).")
    return session_from_data(data)
