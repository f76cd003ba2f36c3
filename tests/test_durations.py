"""A run ends only at rest: a duration shorter than the protocol ends it through the safe
stop, as "stopped" with the reason "duration reached" — headless, in a batch (sweeps) and
live — and a safe stop that read the arm at rest from sensors that cannot be trusted is
checked against the simulated arm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rehab_app.engine.kernels import batch
from rehab_app.engine.kernels import safety as codes
from rehab_app.engine.plant import SimulatedArms
from rehab_app.engine.process import LiveSessions
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.engine.sweep import SweepRun, run_batch
from rehab_app.metrics import DURATION_REACHED, row_ran_as_planned
from rehab_app.human import Pulse
from rehab_app.plant import Encoder, PlantOptions
from rehab_app.recording import load_samples, read_run
from rehab_app.session_files import load_session
from tests.conftest import SESSIONS, short_session

REST_DEG_S = 2.0
"""The shipped device's rest speed (``safety.safe_stop.rest_speed_deg_s``)."""


def last_speed_deg_s(samples: dict[str, np.ndarray]) -> float:
    """The faster joint's true speed in the last row, °/s."""
    return float(np.degrees(np.abs([samples["dq_shoulder"][-1],
                                    samples["dq_elbow"][-1]])).max())


def test_a_duration_shorter_than_the_protocol_ends_at_rest_as_stopped(tmp_path):
    session = load_session(SESSIONS / "shoulder-elbow.json").with_changes(duration_s=2.0)
    result = SessionRunner(session, runs_dir=tmp_path).run()
    assert result.status == Status.STOPPED and result.reason == DURATION_REACHED
    assert result.ran_as_planned and not result.completed
    samples = result.samples
    assert samples["mode"][-1] == 1.0 and last_speed_deg_s(samples) < REST_DEG_S
    protocol = samples["mode"] == 0.0
    assert np.count_nonzero(protocol) == 2000 and (samples["mode"][2000:] == 1.0).all()
    # The arm was moving when the duration was reached: the safe stop had work to do.
    assert np.degrees(np.abs(result.joint("dq")[1999])).max() > 10.0
    info = read_run(result.run_dir)
    assert info.status == "stopped" and info.metrics.stop_reason == DURATION_REACHED
    assert info.metrics.stopped_at_s == pytest.approx(2.0)
    assert info.metrics.protocol_t_s == pytest.approx(2.0, abs=0.002)
    assert {"t_s": 2.0, "kind": "stop", "detail": DURATION_REACHED, "source": ""} in \
        info.metrics.events
    assert last_speed_deg_s(load_samples(result.run_dir)) < REST_DEG_S


def test_a_duration_as_long_as_the_protocol_completes_it():
    session = short_session(duration_s=4.0)
    assert session.protocol.duration_s == 4.0
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.COMPLETED and result.reason is None
    assert (result.samples["mode"] == 0.0).all() and len(result.t) == 4000


def test_a_protocol_that_ends_with_the_arm_moving_completes_after_a_safe_stop():
    """A push in the protocol's last 50 ms: the arm still moves when it ends, so the safe
    stop brings it to rest first; the protocol was done, so the run is completed."""
    push = Pulse(start_s=3.95, duration_s=0.05, torque_nm=(0.0, 10.0))
    session = short_session(duration_s=4.0).with_changes(plant=PlantOptions(external=(push,)))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.COMPLETED and result.reason is None
    assert np.degrees(np.abs(result.joint("dq")[3999])).max() > REST_DEG_S
    assert len(result.t) > 4000 and (result.samples["mode"][4000:] == 1.0).all()
    assert last_speed_deg_s(result.samples) < REST_DEG_S
    assert [e.kind for e in result.events] == ["stop", "end"]
    assert result.metrics.protocol_t_s == pytest.approx(4.0, abs=0.002)


def test_a_sweeps_batch_ends_every_cut_run_through_the_safe_stop():
    sessions = [short_session(duration_s=1.5, seed=k) for k in range(3)]
    rows = run_batch([SweepRun.make(k, s, {"run": k}) for k, s in enumerate(sessions)])
    for row in rows:
        assert row["status"] == "stopped" and row["fault_reason"] == DURATION_REACHED
        assert row["duration_s"] > 1.5 and row["stopped_at_s"] == pytest.approx(1.5)
        assert row_ran_as_planned(row)
    assert not row_ran_as_planned({"status": "stopped", "fault_reason": "stopped by the user"})
    assert not row_ran_as_planned({"status": "completed",
                                   "fault_reason": "completed; record incomplete: disk full"})


@pytest.mark.slow
def test_a_live_run_cut_by_its_duration_ends_at_rest(tmp_path):
    live = LiveSessions()
    try:
        session = load_session(SESSIONS / "shoulder-elbow.json").with_changes(duration_s=2.0)
        result = live.start(session, tmp_path).wait(timeout=120)
        assert result is not None and result.status == Status.STOPPED
        assert result.reason == DURATION_REACHED
        samples = load_samples(result.run_dir)
        assert samples["mode"][-1] == 1.0 and last_speed_deg_s(samples) < REST_DEG_S
    finally:
        live.close()


# -- the encoder, and sensors that cannot be trusted ------------------------------------------


def test_an_encoder_finer_than_any_encoder_is_refused_with_the_rule():
    for tiny in (1e-300, 1e-9, 5e-7):
        with pytest.raises(ValueError, match=r"must be 0 \(no quantization\) or from 1e-06"):
            Encoder(resolution_deg=tiny)
    for fine in (0.0, 1e-6, 0.5, 1.0):
        Encoder(resolution_deg=fine)


def test_the_quantizer_keeps_the_angle_for_any_step():
    from rehab_app.engine.kernels import plant as pk

    for q in (0.0, 0.5, -1.2, 3.0):
        assert pk.quantize(q, 1e-300) == pytest.approx(q, abs=1e-12)
        assert pk.quantize(q, math.radians(1e-6)) == pytest.approx(q, abs=1e-8)
    assert pk.quantize(0.5, math.radians(1.0)) == pytest.approx(math.radians(29.0))


def test_the_finest_encoder_still_sees_the_arm_stop(tmp_path):
    session = short_session(duration_s=1.5).with_changes(
        plant=PlantOptions(encoder=Encoder(resolution_deg=1e-6)))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.STOPPED and result.reason == DURATION_REACHED
    assert last_speed_deg_s(result.samples) < REST_DEG_S


class _StuckSensors(SimulatedArms):
    """The arms with sensors that stop changing at step ``stuck_at`` (a wire cut, a
    frozen bus): the safe stop reads the arm at rest whatever it does."""

    def __init__(self, sessions, stuck_at: int) -> None:
        super().__init__(sessions)
        self.stuck_at = stuck_at
        self.held: tuple[np.ndarray, ...] | None = None

    def advance(self, steps: int, block: np.ndarray) -> int:
        for r in range(steps):
            super().advance(1, block[r:r + 1])
            if int(self.data["k"][0]) >= self.stuck_at:
                d = self.data
                if self.held is None:
                    self.held = (d["q_m"].copy(), d["estimator"].copy())
                d["q_m"], d["estimator"] = self.held[0], self.held[1]
                d["dq_m"] = 0.0
                d["q_mark"] = self.held[0]
                d["raw_speed"] = 0.0
            if self.data["status"][0] >= batch.COMPLETED:  # ended with this step
                return r + 1
        return steps


def test_a_safe_stop_blind_to_a_moving_arm_ends_as_a_fault_that_says_so():
    session = short_session(duration_s=1.0).with_changes(
        plant=PlantOptions(encoder=Encoder(resolution_deg=0.001)))
    plant = _StuckSensors([session], stuck_at=900)
    result = SessionRunner(session, runs_dir=None, plant=plant).run()
    assert result.status == Status.FAULT, result.reason
    assert result.reason.startswith("not brought to rest: the simulated ")
    assert "while its sensors read it at rest" in result.reason
    assert result.reason.endswith("(safe stop after: duration reached)")
    assert last_speed_deg_s(result.samples) >= REST_DEG_S  # the record does not hide it
    assert int(plant.data["fault"]["code"][0]) == codes.REST_NOT_CONFIRMED
    assert [e.kind for e in result.events][-2:] == ["fault", "end"]
