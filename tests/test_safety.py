"""The supervisor: injected faults end in a safe, explained stop with a complete record."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from rehab_app.controllers import AitsmcPaperConfig
from rehab_app.engine.plant import SimulatedArms
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.human import Pulse
from rehab_app.plant import PlantOptions
from rehab_app.protocols import JointMotion, Protocol
from rehab_app.recording import load_samples, read_run
from rehab_app.safety import SafetyConfig
from rehab_app.trajectory import reference_record
from tests.conftest import short_session

TORQUE_LIMIT_NM = np.array([40.0, 25.0])
REST_DEG_S = 2.0


def _check_safe_stop(result, status: Status, reason_part: str) -> None:
    """The session ended as ``status`` for the expected reason, the safe stop kept the
    torques inside the limits and left the arm at rest, and the record is complete."""
    assert result.status == status, result.reason
    assert reason_part in result.reason
    assert (result.samples["mode"] == 1).any(), "a safe stop ran"
    u = result.joint("u")
    assert (np.abs(u) <= TORQUE_LIMIT_NM + 1e-9).all()
    assert np.degrees(np.abs(result.joint("dq")[-1])).max() < REST_DEG_S
    if result.run_dir is not None:
        run = read_run(result.run_dir)
        assert run.status == status.value
        key = "fault_reason" if status == Status.FAULT else "stop_reason"
        assert reason_part in getattr(run.metrics, key)
        samples = load_samples(result.run_dir)
        assert len(samples["t"]) == len(result.t)  # every sample up to the end is on disk


def test_nan_torque_from_the_controller_is_a_fault_with_a_safe_stop(tmp_path):
    runner = SessionRunner(short_session(duration_s=4.0), runs_dir=tmp_path)
    # The adaptive estimates go NaN (as a numerical failure of the law would make them).
    runner.call_at(1501, lambda: runner.arm_state()["controller"]["theta_hat"].fill(np.nan))
    result = runner.run()
    _check_safe_stop(result, Status.FAULT, "non-finite commanded torque")
    assert result.metrics.stopped_at_s == pytest.approx(1.501, abs=1e-9)
    assert np.isfinite(result.joint("u")).all()


def test_a_non_finite_joint_state_ends_the_session_at_once(tmp_path):
    runner = SessionRunner(short_session(duration_s=4.0), runs_dir=tmp_path)
    runner.call_at(1000, lambda: runner.plant.set_state(np.full((1, 2), np.nan)))
    result = runner.run()
    assert result.status == Status.FAULT and "non-finite value in the joint state" in result.reason
    assert result.metrics.duration_s == pytest.approx(1.001)
    assert read_run(result.run_dir).status == "fault"
    assert result.joint("u")[-1].tolist() == [0.0, 0.0]  # nothing to hold: no torque


def test_diverging_adaptation_is_caught_by_the_estimate_bound(paper_session):
    """The paper's law on the default arm: θ̂ drifts without bound (CONTROL-NOTES §3)."""
    session = paper_session.with_changes(
        controller=AitsmcPaperConfig(), safety=SafetyConfig(estimate_norm_max=15.0)
    )
    result = SessionRunner(session, runs_dir=None).run()
    _check_safe_stop(result, Status.FAULT, "adaptive estimates norm")
    assert "exceeds the bound 15" in result.reason
    assert 8.0 < result.metrics.stopped_at_s < 18.0  # before it starts to chatter


def test_an_external_torque_pulse_that_saturates_the_actuators_is_a_fault(rig):
    # Someone leans on the arm harder than the shoulder drive can resist (on a test rig
    # whose tracking and range limits are wide, so that saturation is what trips).
    rig(tracking_error_deg=45.0, soft_limit_margin_deg=45.0)
    push = Pulse(start_s=1.0, duration_s=3.0, torque_nm=(-40.0, 0.0))
    session = short_session(duration_s=6.0).with_changes(
        plant=PlantOptions(external=(push,)), safety=SafetyConfig(saturation_fault_s=0.3))
    result = SessionRunner(session, runs_dir=None).run()
    _check_safe_stop(result, Status.FAULT, "torque saturated on shoulder")
    t_fault = result.metrics.stopped_at_s
    assert 1.3 <= t_fault < 2.0  # 0.3 s of sustained saturation after the push starts


def test_a_tracking_error_runaway_is_a_fault_that_names_joint_angle_and_duration(rig):
    # Drives limited to 1.5 N·m on the elbow: the arm cannot follow and falls behind (on a
    # rig that tolerates long saturation, so that the tracking error is what trips).
    rig(saturation_fault_s=10.0)
    session = short_session(duration_s=6.0).with_changes(
        safety=SafetyConfig(torque_limit_nm=(40.0, 1.5)))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.FAULT
    assert result.reason.startswith("tracking error ") and "on elbow for 0.25 s" in result.reason


def test_a_reference_pushed_past_the_soft_range_of_motion_is_stopped(tmp_path):
    """The protocol is validated, so corrupt the reference the loop follows (as a damaged
    trajectory would) and check the supervisor catches it in the loop."""
    session = short_session(duration_s=6.0)
    runner = SessionRunner(session, runs_dir=tmp_path)
    corrupted = reference_record(Protocol(
        shoulder=JointMotion(range_deg=(0.0, 30.0), period_s=4.0, repetitions=1, ramp_s=1.0),
        elbow=JointMotion(range_deg=(10.0, 120.0), period_s=4.0, repetitions=1, ramp_s=1.0),
        settle_s=0.0,
    ))[0]
    runner.call_at(0, lambda: runner.plant.model["reference"].__setitem__(0, corrupted))
    result = runner.run()
    _check_safe_stop(result, Status.FAULT, "range of motion: elbow at")
    assert "above the soft limit 60.0°" in result.reason  # 50° + 10° margin
    q_elbow = np.degrees(result.joint("q")[:, 1])
    assert q_elbow.max() < 60.0 + 10.0  # stopping distance of the emergency deceleration
    assert q_elbow[-1] < 62.0  # and brought back to the limit (the hold's gravity
    # compensation uses the nominal model, hence a fraction of a degree of sag)


def test_excessive_speed_is_a_fault():
    session = short_session(duration_s=4.0).with_changes(
        safety=SafetyConfig(velocity_limit_deg_s=15.0)
    )
    result = SessionRunner(session, runs_dir=None).run()
    _check_safe_stop(result, Status.FAULT, "speed")
    assert "exceeds the limit 15.0°/s" in result.reason


class _StallingArms(SimulatedArms):
    """Simulated arms whose loop stalls once (the process was suspended, a driver hung)."""

    def __init__(self, *args, stall_s: float, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.stall_s = stall_s
        self.stalled = False

    def advance(self, steps, block):
        if not self.stalled and self.data["k"][0] >= 500:
            self.stalled = True
            time.sleep(self.stall_s)
        return super().advance(steps, block)


def test_a_real_time_plant_that_falls_behind_faults(tmp_path):
    session = short_session(duration_s=4.0)
    plant = _StallingArms([session], realtime_critical=True, stall_s=0.8)
    runner = SessionRunner(session, runs_dir=tmp_path, plant=plant)
    result = runner.run(paced=True)
    _check_safe_stop(result, Status.FAULT, "loop overrun")
    assert "behind the wall clock (limit 0.5 s)" in result.reason
    assert read_run(result.run_dir).metrics.fault_reason == result.reason
    assert [e.kind for e in result.events].count("fault") == 1


def test_a_simulated_plant_that_falls_behind_warns_and_goes_on(rig):
    """The patient is simulated too: lag keeps simulated time consistent (the steps due
    are caught up) and is a warning, not a fault. The rig warns from 0.3 s behind (the
    device: 0.05 s), so that only the stall warns on a loaded machine."""
    rig(lag_warning_s=0.3)
    session = short_session(duration_s=2.0)
    plant = _StallingArms([session], stall_s=0.8)
    result = SessionRunner(session, runs_dir=None, plant=plant).run(paced=True)
    assert result.ran_as_planned
    (warning,) = result.metrics.warnings
    assert "behind the wall clock" in warning["message"] and warning["t_s"] > 0.49
    assert result.metrics.lag["max_s"] > 0.7
    protocol = result.samples["mode"] == 0.0  # then the safe stop, after the duration
    assert np.count_nonzero(protocol) == 2000 and np.allclose(np.diff(result.t), 0.001)


def test_emergency_stop_while_moving_fast_stays_within_the_torque_limits(tmp_path):
    session = short_session(duration_s=6.0).with_changes(protocol=Protocol(
        shoulder=JointMotion(range_deg=(0.0, 90.0), period_s=4.0, repetitions=2, ramp_s=0.5),
        elbow=JointMotion(range_deg=(0.0, 100.0), period_s=4.0, repetitions=2, ramp_s=0.5),
        settle_s=0.0,
    ))
    runner = SessionRunner(session, runs_dir=tmp_path)
    runner.call_at(1500, lambda: runner.emergency_stop("emergency stop (test)"))  # mid-swing
    result = runner.run()
    _check_safe_stop(result, Status.STOPPED, "emergency stop (test)")
    dq = np.degrees(np.abs(result.joint("dq")))
    t = result.t
    stopped_at = result.metrics.stopped_at_s
    assert dq[t < stopped_at].max() > 40.0  # it really was moving
    assert dq[t > stopped_at + 0.6].max() < 5.0  # and came to rest quickly


def test_soft_limits_are_the_protocol_range_plus_margin_inside_the_hard_limits():
    supervisor = SimulatedArms([short_session()]).model["supervisor"][0]
    np.testing.assert_allclose(np.degrees(supervisor["soft_lower"]), [-10.0, -5.0])  # hard −5°
    np.testing.assert_allclose(np.degrees(supervisor["soft_upper"]), [40.0, 60.0])
    assert math.isclose(supervisor["torque_limit"][0], 40.0)
    lower = SimulatedArms([short_session(safety=SafetyConfig(torque_limit_nm=(20, 25)))])
    np.testing.assert_allclose(lower.model["supervisor"]["torque_limit"][0], [20.0, 25.0])


@pytest.mark.parametrize(("field", "value", "device"), [
    ("torque_limit_nm", (20.0, 100.0), "[40.0, 25.0]"),
    ("velocity_limit_deg_s", 360.0, "120.0"),
    ("soft_limit_margin_deg", 45.0, "10.0"),
    ("tracking_error_window_s", 5.0, "0.25"),
    ("lag_fault_s", 60.0, "0.5"),
])
def test_a_session_cannot_loosen_the_devices_limits(field, value, device):
    from rehab_app.errors import InvalidInputError

    with pytest.raises(InvalidInputError) as refused:
        short_session(safety=SafetyConfig(**{field: value}))
    (problem,) = refused.value.problems
    assert problem.field == f"safety.{field}"
    assert f"the device's {device}" in problem.allowed
    short_session(safety=SafetyConfig(**{field: None}))  # leaving it out: the device's


@pytest.mark.parametrize("stop", [{"max_duration_s": 1.0}, {"kp_nm_per_rad": (1e-3, 1e-3)},
                                  {"rest_speed_deg_s": 9.0}, {"hold_s": 0.2},
                                  {"decel_s": 4.0}])
def test_a_session_cannot_weaken_the_safe_stop(stop):
    from rehab_app.errors import InvalidInputError
    from rehab_app.safety import SafeStopConfig

    with pytest.raises(InvalidInputError) as refused:
        short_session(safety=SafetyConfig(safe_stop=SafeStopConfig(**stop)))
    assert refused.value.problems[0].field == f"safety.safe_stop.{next(iter(stop))}"


def test_a_session_may_tighten_the_devices_limits():
    from rehab_app.device import limits_of
    from rehab_app.safety import SafeStopConfig

    session = short_session(safety=SafetyConfig(
        velocity_limit_deg_s=60.0, safe_stop=SafeStopConfig(emergency_decel_s=0.1, hold_s=1.0)))
    limits = limits_of(session)
    assert limits.velocity_limit_deg_s == 60.0 and limits.tracking_error_deg == 10.0
    assert limits.safe_stop.emergency_decel_s == 0.1 and limits.safe_stop.hold_s == 1.0
    assert limits.safe_stop.decel_s == 0.5


def test_a_safe_stop_that_cannot_bring_the_arm_to_rest_is_a_fault_that_says_so(rig):
    """Someone keeps shaking the arm harder than the drives can hold it: the safe stop runs
    out of time with the arm moving, and the record says so (it never ends 'stopped' on
    time alone)."""
    rig(tracking_error_deg=90.0, soft_limit_margin_deg=45.0)
    shake = tuple(Pulse(start_s=1.0 + 0.4 * k, duration_s=0.4,
                        torque_nm=(60.0 if k % 2 else -60.0, 0.0)) for k in range(16))
    session = short_session(duration_s=8.0).with_changes(plant=PlantOptions(external=shake))
    runner = SessionRunner(session, runs_dir=None)
    runner.call_at(1200, lambda: runner.stop("therapist pressed Stop"))
    result = runner.run()
    assert result.status == Status.FAULT, result.reason
    assert result.reason.startswith("not brought to rest: ")
    assert "after the safe stop's 5 s" in result.reason
    assert "safe stop after: " in result.reason  # and why the stop began
    assert result.metrics.duration_s == pytest.approx(
        result.metrics.stopped_at_s + 5.0, abs=0.01)


def test_the_speed_check_sees_through_a_slow_velocity_filter():
    """A 5 Hz velocity filter (the lowest allowed) lags the true speed by tens of ms; the
    speed from the angle's difference trips the limit anyway, within 20 ms of crossing it."""
    session = short_session(duration_s=4.0).with_changes(
        plant=PlantOptions(encoder={"resolution_deg": 0.001, "velocity_estimator": "low-pass",
                                    "velocity_cutoff_hz": 5.0}),
        safety=SafetyConfig(velocity_limit_deg_s=15.0))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.FAULT and "speed" in result.reason
    speed = np.degrees(np.abs(result.joint("dq"))).max(axis=1)
    crossed = result.t[np.argmax(speed > 15.0)]
    assert result.metrics.stopped_at_s - crossed < 0.03


def test_a_velocity_filter_that_would_blind_the_speed_check_is_refused():
    from rehab_app.errors import InvalidInputError

    with pytest.raises(InvalidInputError) as refused:
        short_session(plant={"encoder": {"velocity_cutoff_hz": 1e-300}})
    assert refused.value.problems[0].field == "plant.encoder.velocity_cutoff_hz"


def test_a_diverging_simulation_is_named_as_such():
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.call_at(1000, lambda: runner.plant.set_state(np.radians([[20.0, 30.0]]),
                                                        np.array([[0.0, 5000.0]])))
    result = runner.run()
    assert result.status == Status.FAULT
    assert result.reason.startswith("simulation unstable: the elbow diverged")


@pytest.mark.parametrize("condition", [
    {"kind": "spastic", "severity": 3.0, "gain_nms_per_rad": {"shoulder": 20.0, "elbow": 20.0},
     "passive": {"damping_nms_per_rad": {"shoulder": 20.0, "elbow": 20.0},
                 "stiffness_nm_per_rad": {"shoulder": 200.0, "elbow": 200.0}}},
    {"kind": "rigid", "severity": 3.0, "resistance_nm": {"shoulder": 20.0, "elbow": 20.0}},
])
def test_the_most_extreme_patient_allowed_stays_finite(condition):
    """The patient's bounds keep the simulation integrable (the session may fault: the
    point is that it says why, and never 'simulation unstable')."""
    session = short_session(duration_s=3.0, condition=condition,
                            plant=PlantOptions(dt_s=0.005))
    result = SessionRunner(session, runs_dir=None).run()
    assert np.isfinite(result.joint("q")).all()
    assert "simulation unstable" not in (result.reason or "")


def test_a_patient_beyond_what_the_simulation_can_integrate_is_refused():
    from rehab_app.errors import InvalidInputError

    for bad in ({"kind": "spastic", "gain_nms_per_rad": {"shoulder": 1e4, "elbow": 1}},
                {"kind": "relaxed", "passive": {"stiffness_nm_per_rad": {"shoulder": 1e4,
                                                                         "elbow": 1}}}):
        with pytest.raises(InvalidInputError) as refused:
            short_session(condition=bad)
        assert refused.value.problems[0].field.startswith("condition.")
        assert "less than or equal to" in refused.value.problems[0].allowed


# -- chattering, in N·m ----------------------------------------------------------------------


def _chattering_steps(session, torques: np.ndarray) -> tuple[int | None, np.void]:
    """Feed the supervisor the command sequence ``torques`` (shape ``(k, 2)``) with the arm
    at rest mid-range; the step of the first fault (or None) and the fault record."""
    from rehab_app.arm import Arm
    from rehab_app.engine.jit import records
    from rehab_app.engine.kernels import safety as ks
    from rehab_app.engine.model import arm_record

    sup = arm_record(session, Arm())[0]["supervisor"]
    state = records(np.zeros(1, ks.SUPERVISOR_STATE))[0]
    fault = records(np.zeros(1, ks.FAULT))[0]
    q, zeros, u_safe = np.array(sup["soft_centre"]), np.zeros(2), np.zeros(2)
    for k, u in enumerate(torques):
        if ks.supervise(sup, state, fault, k * 0.001, 0.001, q, zeros, zeros, zeros,
                        np.ascontiguousarray(u), 0.0, u_safe):
            return k, fault
    return None, fault


def test_a_sustained_buzz_above_the_limit_is_chattering_within_the_window():
    """±1.6 N·m alternating every step on the elbow (limit 1.5 N·m): a fault after about
    35 steps (the exponentially weighted share passes one half), naming joint and limit."""
    from rehab_app.device import limits_of
    from rehab_app.engine.kernels import safety as ks
    from rehab_app.safety import fault_message

    session = short_session()
    u = np.zeros((500, 2))
    u[:, 1] = 5.0 + 1.6 * (-1.0) ** np.arange(500)
    step, fault = _chattering_steps(session, u)
    assert step is not None and 25 <= step <= 50, step
    assert fault["code"] == ks.CHATTERING and fault["joint"] == 1
    assert fault_message(fault, limits_of(session), 0.001) == (
        "torque chattering on elbow: the command alternated by more than 1.5 N·m on 51% "
        "of the last 0.05 s")


@pytest.mark.parametrize("kind", ["below the limit", "a push", "a steep ramp", "noise"])
def test_what_is_not_chattering_is_not_stopped(kind):
    """What the first version's reversal count could not tell apart: a buzz below the
    limits (0.7 N·m on the elbow: below the amplitude of an unstable loop and, sustained,
    below the buzz's RMS fault limit, test_buzz.py), one fast response (a push: −28 N·m within a
    step, held), a fast monotonic ramp (0.15 N·m per step for 0.2 s), Gaussian noise of
    0.4 N·m on both joints."""
    k = np.arange(1000)
    u = np.full((1000, 2), 5.0)
    if kind == "below the limit":
        u[:, 1] += 0.7 * (-1.0) ** k
    elif kind == "a push":
        u[500:, 1] = -23.0
    elif kind == "a steep ramp":
        u[300:500, 0] += np.arange(200) * 0.15
        u[500:, 0] = u[499, 0]
    else:
        u += 0.4 * np.random.default_rng(0).standard_normal(u.shape)
    step, _ = _chattering_steps(short_session(), u)
    assert step is None
