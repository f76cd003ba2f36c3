"""The control half of a step: what runs on the device's side between reading the
sensors and driving the motors,

    commands → reference (protocol time, pause ramps) → controller or safe stop
    → supervisor → ``u_safe``

(:func:`control`), and protocol time's advance once the step is done
(:func:`advance_protocol_time`). A driver for a real exoskeleton calls these two around
its own sensors and motors; :mod:`rehab_app.engine.kernels.step` calls them around the
simulated plant.
"""

from __future__ import annotations

import math

from rehab_app.engine.jit import kernel
from rehab_app.engine.kernels import controllers, reference, safety
from rehab_app.engine.kernels.batch import (
    EMERGENCY_STOP,
    FAULT,
    FAULT_STOP,
    NO_REQUEST,
    PAUSE,
    PAUSED,
    RESUME,
    RUNNING,
    STOP,
    STOPPED,
    STOPPING,
)
from rehab_app.engine.kernels.maths import N_JOINTS, smoothstep5

PAUSE_RAMP_S = 0.5
"""Protocol time slows to a stop (or speeds back up) over this long on pause/resume."""


@kernel
def _apply_requests(arm, st, t: float) -> None:
    """The operator's commands, between two steps (as they arrive)."""
    stop = st.safe_stop
    if st.stop_request == FAULT_STOP:
        if not stop.active or stop.end_status != FAULT:
            safety.enter_safe_stop(arm.supervisor, arm.safe_stop, stop, st.q_m, st.dq_m,
                                   True, FAULT)
            safety.set_fault(st.fault, safety.EXTERNAL_FAULT, -1, math.nan, math.nan, 0, t,
                             True)
            st.status = STOPPING
    elif st.stop_request == EMERGENCY_STOP:
        # Always accepted, unless a fault's safe stop is already under way.
        if not stop.active or stop.end_status != FAULT:
            safety.enter_safe_stop(arm.supervisor, arm.safe_stop, stop, st.q_m, st.dq_m,
                                   True, STOPPED)
            safety.set_fault(st.fault, safety.EMERGENCY_STOP_REQUESTED, -1, math.nan,
                             math.nan, 0, t, True)
            st.status = STOPPING
    elif st.stop_request == STOP and not stop.active:
        safety.enter_safe_stop(arm.supervisor, arm.safe_stop, stop, st.q_m, st.dq_m, False,
                               STOPPED)
        safety.set_fault(st.fault, safety.STOP_REQUESTED, -1, math.nan, math.nan, 0, t, False)
        st.status = STOPPING
    st.stop_request = NO_REQUEST
    if st.pause_request != NO_REQUEST and not stop.active:
        if st.pause_request == PAUSE and st.rate_to == 1.0:
            st.rate_from, st.rate_to, st.rate_t0 = st.rate, 0.0, t
        elif st.pause_request == RESUME and st.rate_to == 0.0:
            st.rate_from, st.rate_to, st.rate_t0 = st.rate, 1.0, t
            st.status = RUNNING
    st.pause_request = NO_REQUEST


@kernel
def _end_a_long_pause(arm, st, t: float) -> None:
    """A pause held longer than ``max_pause_s`` (since it was asked for, ``rate_t0``)
    hands the arm to the safe stop: the session ends at rest, as stopped."""
    if st.status != PAUSED or st.safe_stop.active:
        return
    paused_s = t - st.rate_t0
    if paused_s > arm.supervisor.max_pause_s:
        safety.enter_safe_stop(arm.supervisor, arm.safe_stop, st.safe_stop, st.q_m, st.dq_m,
                               False, STOPPED)
        safety.set_fault(st.fault, safety.PAUSE_TOO_LONG, -1, paused_s,
                         arm.supervisor.max_pause_s, 0, t, False)
        st.status = STOPPING


@kernel
def _reference_now(arm, st, t: float) -> None:
    """The reference at protocol time τ; while its rate ρ changes (pause and resume
    ramps), ``q̇_d = q'(τ)ρ`` and ``q̈_d = q''(τ)ρ² + q'(τ)ρ̇``."""
    tau = st.tau_steps * arm.dt_s
    rho = st.rate
    rho_dot = 0.0
    if st.rate_from != st.rate_to:
        _, ds, _ = smoothstep5((t - st.rate_t0) / PAUSE_RAMP_S)
        rho_dot = (st.rate_to - st.rate_from) * ds / PAUSE_RAMP_S
    for j in range(N_JOINTS):
        q, dq, ddq = reference.joint_reference(arm.reference, j, tau)
        st.q_d[j] = q
        if rho == 1.0:
            st.dq_d[j] = dq
            st.ddq_d[j] = ddq
        else:
            st.dq_d[j] = dq * rho
            st.ddq_d[j] = ddq * rho * rho + dq * rho_dot


@kernel
def _difference_speed(arm, st) -> None:
    """Every :data:`SPEED_WINDOW_STEPS`, the speed from the measured angle's difference."""
    steps = st.k - st.k_mark
    if steps >= safety.SPEED_WINDOW_STEPS:
        for j in range(N_JOINTS):
            st.raw_speed[j] = abs(st.q_m[j] - st.q_mark[j]) / (steps * arm.dt_s)
            st.q_mark[j] = st.q_m[j]
        st.k_mark = st.k


@kernel
def control(arm, st, t: float) -> None:
    """Reference, controller or safe stop, and supervisor: ``st.u_safe`` for this step
    from the measurement ``st.q_m, st.dq_m``. May start a safe stop, or end the arm."""
    _apply_requests(arm, st, t)
    _end_a_long_pause(arm, st, t)
    _reference_now(arm, st, t)
    _difference_speed(arm, st)
    stop = st.safe_stop
    if not stop.active:
        e = st.e
        for j in range(N_JOINTS):
            e[j] = st.q_d[j] - st.q_m[j]
        controllers.control(arm.controller, st.controller, arm.nominal, st.q_m, st.dq_m,
                            st.q_d, st.dq_d, st.ddq_d, st.u)
        estimates = controllers.estimate_norm(arm.controller, st.controller)
        if safety.supervise(arm.supervisor, st.supervisor, st.fault, t, arm.dt_s, st.q_m,
                            st.dq_m, st.raw_speed, e, st.u, estimates, st.u_safe):
            safety.enter_safe_stop(arm.supervisor, arm.safe_stop, stop, st.q_m, st.dq_m,
                                   st.fault.urgent, FAULT)
            st.status = STOPPING
    if stop.active:
        finite = True
        for j in range(N_JOINTS):
            if not (math.isfinite(st.q_m[j]) and math.isfinite(st.dq_m[j])):
                finite = False
        if finite:
            outcome = safety.safe_stop_torque(arm.supervisor, arm.safe_stop, stop, st.q_m,
                                              st.dq_m, st.raw_speed, arm.dt_s, st.u_safe)
            if outcome == safety.AT_REST:
                st.ending = stop.end_status
            elif outcome == safety.OUT_OF_TIME:
                j = 0 if abs(st.dq_m[0]) >= abs(st.dq_m[1]) else 1
                moving = max(abs(st.dq_m[j]), st.raw_speed[j])
                safety.set_fault(st.fault, safety.NOT_AT_REST, j, moving,
                                 arm.safe_stop.rest_speed, 0, t, True)
                st.ending = FAULT
            for j in range(N_JOINTS):  # what the arm is asked to do now
                st.q_d[j] = stop.q_ref[j]
                st.dq_d[j] = stop.dq_ref[j]
        else:  # nothing can be held: end at once
            st.u_safe[0] = 0.0
            st.u_safe[1] = 0.0
            st.ending = FAULT


@kernel
def advance_protocol_time(arm, st) -> None:
    """Protocol time after a step: it advances at its rate ρ, which ramps smoothly to 0
    on a pause (the arm is then paused) and back to 1 on a resume. It stands still once
    the safe stop has taken over: the record says how far into the protocol the run got."""
    if st.safe_stop.active:
        return
    if st.rate_from == st.rate_to:
        st.tau_steps += st.rate
        return
    x = (st.k * arm.dt_s - st.rate_t0) / PAUSE_RAMP_S
    if x >= 1.0:
        st.rate = st.rate_from = st.rate_to
        if st.rate == 0.0 and not st.safe_stop.active:
            st.status = PAUSED
    else:
        s, _, _ = smoothstep5(x)
        st.rate = st.rate_from + (st.rate_to - st.rate_from) * s
    st.tau_steps += st.rate
