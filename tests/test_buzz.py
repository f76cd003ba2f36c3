"""A sustained buzz: the RMS of the command's alternating part over a window, a warning
above the device's warning limit and a fault above its fault limit."""

from __future__ import annotations

import numpy as np
import pytest

from rehab_app.arm import Arm
from rehab_app.controllers import AitsmcConfig, AitsmcGains
from rehab_app.device import limits_of
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import safety as ks
from rehab_app.engine.model import arm_record
from rehab_app.engine.runner import Runner, Status
from rehab_app.plant import Encoder
from rehab_app.safety import SafetyConfig, fault_message
from rehab_app.session_files import load_session
from tests.conftest import SESSIONS, short_session


def _feed(session, amplitude_nm: float, steps: int = 1500) -> tuple[int | None, np.void,
                                                                     np.void]:
    """A 500 Hz buzz of ``amplitude_nm`` (its RMS: a ±A square wave) on the elbow's
    command, around 3 N·m, the arm at rest mid-range: the step of the first fault (or
    None), the fault and the supervisor's state."""
    sup = arm_record(session, Arm())[0]["supervisor"]
    state = records(np.zeros(1, ks.SUPERVISOR_STATE))[0]
    state["buzz_warning_t"][:] = np.nan
    fault = records(np.zeros(1, ks.FAULT))[0]
    q, zeros, u_safe = np.array(sup["soft_centre"]), np.zeros(2), np.zeros(2)
    for k in range(steps):
        u = np.array([2.0, 3.0 + amplitude_nm * (-1.0) ** k])
        if ks.supervise(sup, state, fault, k * 0.001, 0.001, q, zeros, zeros, zeros, u,
                        0.0, u_safe):
            return k, fault, state
    return None, fault, state


def test_a_buzz_of_0_3_nm_rms_warns_and_goes_on():
    """Elbow warning limit 0.2 N·m RMS over 0.5 s: warned once the RMS passes it (after
    0.5·ln(1/(1 − (0.2/0.3)²)) ≈ 0.29 s), no fault; the shoulder, steady, is not."""
    step, _, state = _feed(short_session(), 0.3)
    assert step is None
    assert state["buzz_warned"][1] == 1 and state["buzz_warned"][0] == 0
    assert 0.27 <= state["buzz_warning_t"][1] <= 0.31
    assert 0.29 <= state["buzz_warning_rms"][1] <= 0.3
    assert np.isnan(state["buzz_warning_t"][0])


def test_a_buzz_below_the_warning_limit_is_not_noticed():
    step, _, state = _feed(short_session(), 0.15)
    assert step is None and not state["buzz_warned"].any()


def test_a_larger_buzz_is_a_fault_that_names_joint_rms_and_window():
    """±1 N·m (1 N·m RMS, below the 1.5 N·m amplitude the count check looks for): a fault
    once the RMS passes 0.75 N·m, after 0.5·ln(1/(1 − 0.75²)) ≈ 0.41 s."""
    session = short_session()
    step, fault, _ = _feed(session, 1.0)
    assert step is not None and 400 <= step <= 420, step
    assert fault["code"] == ks.CHATTERING_RMS and fault["joint"] == 1
    assert fault_message(fault, limits_of(session), 0.001) == (
        "torque chattering on elbow: the command's alternating part reached 0.75 N·m RMS "
        "over the last 0.5 s (limit 0.75 N·m RMS)")


def test_a_session_may_tighten_the_buzz_limits_but_not_loosen_them():
    tight = short_session().with_changes(safety=SafetyConfig(
        chattering_rms_warning_nm=(0.2, 0.1), chattering_rms_fault_nm=(1.0, 0.25)))
    step, fault, _ = _feed(tight, 0.3)
    assert step is not None and fault["code"] == ks.CHATTERING_RMS
    with pytest.raises(ValueError, match="chattering_rms_fault_nm"):
        short_session().with_changes(safety=SafetyConfig(chattering_rms_fault_nm=(2.0, 2.0)))


def _coarse_encoder_session(kappa: float):
    """The paper's protocol with a 14-bit magnetic encoder (0.022° steps, 0.01° noise),
    the robust law at sampling margin ``kappa``."""
    paper = load_session(SESSIONS / "paper-reproduction.json")
    encoder = Encoder(resolution_deg=0.022, noise_std_deg=0.01)
    return paper.with_changes(
        duration_s=12.0, plant=paper.plant.model_copy(update={"encoder": encoder}),
        controller=AitsmcConfig(gains=AitsmcGains(sampling_margin=kappa)))


@pytest.mark.slow
def test_the_robust_law_buzzing_on_a_coarse_encoder_warns_and_at_kappa_2_faults():
    """κ = 1.5: the elbow's command buzzes at ≈ 0.26 N·m RMS (measured), a warning, and
    the run goes on; κ = 2 (the sampled loop's limit) buzzes harder: the fault, ending
    at rest."""
    warned, faulted = Runner([_coarse_encoder_session(1.5), _coarse_encoder_session(2.0)],
                             keep_samples=True).run()
    assert warned.ran_as_planned, warned.reason
    assert any(w["message"].startswith("torque buzz on elbow")
               for w in warned.metrics.warnings), warned.metrics.warnings
    assert faulted.status == Status.FAULT
    assert faulted.reason.startswith("torque chattering on elbow: the command's alternating "
                                     "part reached"), faulted.reason
    assert np.degrees(np.abs(faulted.joint("dq")[-1])).max() < 2.0  # ended at rest


@pytest.mark.slow
def test_shipped_sessions_with_default_gains_do_not_buzz():
    sessions = [load_session(path) for path in sorted(SESSIONS.glob("*.json"))]
    for result in Runner(sessions).run():
        assert result.status == Status.COMPLETED, result.reason
        assert not result.metrics.warnings, result.metrics.warnings
