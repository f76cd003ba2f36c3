"""The engine reproduces its golden samples: v0.1's for the paper's law and the
baselines, 0.3's for the robust AITSMC (whose law changed then).

``tests/golden`` holds every 100th sample (and the last 200) of the shipped sessions, the
paper protocol with every controller, commands at fixed steps, a push that faults, a
noisy encoder and a large subject (see its README; each case names the ``engine`` that
recorded it). Each case is run again with the same commands at the same steps; the joint
angles agree to 1e-9 rad.

One case differs, and must: the paper's own adaptation law (``aitsmc-paper``) becomes
unstable in the 1 kHz loop at about 18 s and chatters; a sampled loop that diverges
amplifies rounding differences (operation order, FMA, libm) from 1e-16 to degrees
within a tenth of a second. Up to 18 s it agrees with v0.1 to 1e-9 rad, and both engines
stop it for chattering within a few milliseconds (worded by each one's check).

And a safe stop may end up to :data:`STOP_END_LATER_STEPS` later than v0.1's: "at rest"
now also needs the speed from the angle's difference (which no velocity filter can
hide) to have settled. Every sample up to v0.1's end still agrees.

Cases given a duration shorter than their protocol were recorded ending "completed"
at that duration, the arm still moving; a run now ends only at rest, so they go on
through the safe stop and end "stopped" ("duration reached"). Every sample up to the
recorded end agrees, the tracking metrics (over the protocol's rows) too, and the rows
after it are the safe stop's, ending at rest.

v0.1's samples have no ``t_protocol`` and no paused mode: only the columns it has are
compared; its mode 0 is our 0 or 2 (held paused), which appears in the pause case only;
and its tracking metrics counted the held pause, so in that case its RMSE is compared
with ours recomputed over the same rows.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rehab_app.bench.controllers import fault_kind
from rehab_app.engine.runner import SessionRunner
from rehab_app.metrics import DURATION_REACHED
from rehab_app.session_files import session_from_data
from tests.conftest import REPO, slow_except

GOLDEN = REPO / "tests" / "golden"
CASES = json.loads((GOLDEN / "golden.json").read_text())
CHAOTIC = {"paper-aitsmc-paper": 18.0}
"""Cases whose loop goes unstable: compared up to this time (s)."""
PAUSED = {"paper-pause-resume-stop"}
"""Cases held paused for a while (mode 2, which v0.1 recorded as 0)."""

STOP_END_LATER_STEPS = 40
ANGLE_TOL_RAD = 1e-9
TORQUE_TOL_NM = 1e-6


def _cut_short(case: dict) -> bool:
    """Whether the case's duration ends it before its protocol does."""
    session = session_from_data(case["session"])
    return session.run_duration_s < session.protocol.duration_s


def _run(case: dict):
    runner = SessionRunner(session_from_data(case["session"]), runs_dir=None)
    commands = {
        "pause": lambda: runner.pause(),
        "resume": lambda: runner.resume(),
        "stop": lambda: runner.stop("golden stop"),
        "estop": lambda: runner.emergency_stop("golden emergency stop"),
    }
    for step, command in case["commands"]:
        runner.call_at(step, commands[command])
    return runner.run()


@pytest.mark.parametrize("name", slow_except(
    {"large-spastic-deleva", "paper-aitsmc-paper", "paper-computed-torque",
     "paper-emergency-stop", "paper-itsm", "paper-noisy-encoder", "paper-pause-resume-stop",
     "paper-push-fault", "paper-reproduction"},
    [(n,) for n in sorted(CASES)], sorted(CASES)))
def test_the_engine_reproduces_the_golden_samples(name):
    case = CASES[name]
    v01 = case["engine"] == "0.1"
    result = _run(case)
    golden = np.load(GOLDEN / f"{name}.npz")
    columns = [str(c) for c in golden["columns"]]
    cut = _cut_short(case)
    if cut:
        assert case["status"] == "completed"
        assert result.status.value == "stopped" and result.reason == DURATION_REACHED
        tail = slice(case["steps"], None)
        assert (result.samples["mode"][tail] == 1.0).all()
        speed = np.abs(result.joint("dq")[-1])
        assert np.degrees(speed).max() < 2.0, "the safe stop ended with the arm moving"
        assert result.ran_as_planned
    else:
        assert result.status.value == case["status"]
    if name in CHAOTIC:  # the same fault, worded by today's chattering check
        assert fault_kind(result.reason) == fault_kind(case["reason"])
    elif not cut:
        assert result.reason == case["reason"]
    ours = np.column_stack([result.samples[c] for c in columns])
    rows = golden["rows"]
    until = CHAOTIC.get(name)
    if until is None:
        extra = result.metrics.steps - case["steps"]
        ended_by_a_safe_stop = case["status"] != "completed"
        assert (extra == 0 or (v01 and ended_by_a_safe_stop and 0 < extra <= STOP_END_LATER_STEPS)
                or (cut and extra > 0))
        keep = np.ones(len(rows), dtype=bool)  # up to v0.1's last step, every sample agrees
    else:
        assert abs(result.metrics.stopped_at_s - case["metrics"]["stopped_at_s"]) < 0.1
        keep = golden["samples"][:, columns.index("t")] <= until
        rows = rows[keep]
    theirs = golden["samples"][keep]
    ours = ours[rows]
    angles = [columns.index(f"{p}_{j}") for p in ("q", "q_d") for j in ("shoulder", "elbow")]
    torques = [columns.index(f"u_{j}") for j in ("shoulder", "elbow")]
    np.testing.assert_allclose(ours[:, angles], theirs[:, angles], rtol=0, atol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(ours[:, torques], theirs[:, torques], rtol=0, atol=TORQUE_TOL_NM)
    mode = ours[:, columns.index("mode")]
    np.testing.assert_array_equal(np.where(mode == 2.0, 0.0, mode) if v01 else mode,
                                  theirs[:, columns.index("mode")])
    assert (result.samples["mode"] == 2.0).any() == (name in PAUSED)
    if cut:  # the tracking metrics are over the protocol's rows, which agree
        np.testing.assert_allclose(result.metrics.rmse_deg, case["metrics"]["rmse_deg"],
                                   rtol=1e-5, atol=2e-6)
    if until is None and result.metrics.steps == case["steps"]:
        for key in ("peak_torque_nm", "energy_j"):
            np.testing.assert_allclose(getattr(result.metrics, key), case["metrics"][key],
                                       rtol=1e-5, atol=2e-6)
        rmse = result.metrics.rmse_deg
        if v01 and name in PAUSED:  # v0.1's rows of tracking: all but the safe stop's
            e = result.joint("q_d") - result.joint("q")
            v01_rows = result.samples["mode"] != 1.0
            rmse = np.degrees(np.sqrt(np.mean(e[v01_rows] ** 2, axis=0)))
        np.testing.assert_allclose(rmse, case["metrics"]["rmse_deg"], rtol=1e-5, atol=2e-6)
