"""The supervisor's checks and the safe stop, per step (see :mod:`rehab_app.safety` for
what each limit means and where it comes from).

:func:`supervise` runs between the controller and the plant. The common case is one pass
of comparisons: every entry of ``[q, q̇, q̈ estimate, e, u]`` inside its window, and the
torque's alternating part (:func:`alternating`) beyond its limit on at most half of the
recent steps, and its RMS over a window below its fault limit (:func:`buzz`). Only
when one is outside do the counters and the checks that name a fault run. A fault is
recorded as a code with the joint and the numbers that explain it
(:func:`rehab_app.safety.fault_message` words it); ``urgent`` faults (range of motion,
speed, sensors) get the emergency deceleration.

:func:`safe_stop_torque` brings the arm to rest and holds it: from the state ``(q₀, q̇₀)``
at the stop the target decelerates uniformly to rest in ``T``,
``q_ref = q₀ + q̇₀(τ − τ²/2T)``, ``q̇_ref = q̇₀(1 − τ/T)`` for ``τ ≤ T``, then holds, inside
the session's soft range of motion; ``u = Ḡ(q) + K_p(q_ref − q) + K_d(q̇_ref − q̇)``, clipped
to the torque limits.
"""

from __future__ import annotations

import math

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels import dynamics
from rehab_app.engine.kernels.maths import N_JOINTS

J = (N_JOINTS,)

ESTIMATE_CHECK_EVERY = 10
"""Steps between two checks of the adaptive estimates (they change slowly)."""

(NO_FAULT, NONFINITE_STATE, NONFINITE_TORQUE, NONFINITE_ESTIMATES, ESTIMATE_BOUND,
 RANGE_OF_MOTION, SPEED, ACCELERATION, TRACKING_ERROR, CHATTERING, SATURATION,
 STOP_REQUESTED, EMERGENCY_STOP_REQUESTED, EXTERNAL_FAULT, NOT_AT_REST,
 SIMULATION_UNSTABLE, DURATION_REACHED, PROTOCOL_ENDED_MOVING, REST_NOT_CONFIRMED,
 CHATTERING_RMS, PAUSE_TOO_LONG) = range(21)
"""Fault codes. ``STOP_REQUESTED`` and ``EMERGENCY_STOP_REQUESTED`` are the operator's;
``EXTERNAL_FAULT`` is a fault found outside the step (the loop fell behind a real-time
plant, a component failed): the runner holds its reason. ``NOT_AT_REST``: the safe stop
ran out of time with the arm still moving. ``SIMULATION_UNSTABLE``: the simulated state
diverged. ``DURATION_REACHED``: the run's duration ended it before its protocol did (a
safe stop, then ``stopped``). ``PROTOCOL_ENDED_MOVING``: the protocol ended with the arm
not at rest (a safe stop, then ``completed``). ``REST_NOT_CONFIRMED``: the safe stop read
the arm at rest from its sensors, but the simulated arm still moves (a sensor that
cannot be trusted). ``CHATTERING_RMS``: a sustained buzz, the RMS of the command's
alternating part above its fault limit (:func:`buzz`). ``PAUSE_TOO_LONG``: a pause held
longer than the limit (a safe stop to rest, then ``stopped``)."""

CHATTERING_SHARE = 0.5
"""Chattering: the torque's alternating part beyond its limit on more than this share
of the window's steps (weighted exponentially). One fast response — to a push, a pause —
lasts a few steps and passes; a drive that keeps buzzing does not."""

SPEED_WINDOW_STEPS = 20
"""Steps over which the speed is also measured as the angle's difference: a speed no
velocity filter can hide (a filter set to a near-zero cutoff would read 0)."""

UNSTABLE_SPEED_RAD_S = 1000.0
"""A simulated joint faster than this has diverged (no drive moves a limb this fast)."""

SUPERVISOR = struct(
    ("torque_limit", "f8", J),
    ("soft_lower", "f8", J),
    ("soft_upper", "f8", J),
    ("soft_centre", "f8", J),
    ("soft_half_width", "f8", J),
    ("velocity_limit", "f8", J),
    ("acceleration_limit", "f8"),  # rad/s²
    ("error_limit", "f8"),  # rad
    ("saturation_steps", "i8"),
    ("error_steps", "i8"),
    ("chattering_avg", "f8"),  # dt/window: weight of the moving share of steps above
    ("chattering_limit", "f8", J),  # N·m per joint
    ("buzz_avg", "f8"),  # dt/window of the alternating part's mean square
    ("buzz_warning", "f8", J),  # N·m RMS per joint
    ("buzz_fault", "f8", J),  # N·m RMS per joint
    ("estimate_norm_max", "f8"),
    ("max_pause_s", "f8"),  # a pause held longer ends the session at rest
)

SUPERVISOR_STATE = struct(
    ("started", "?"),
    ("dq_prev", "f8", J),
    ("u_prev", "f8", J),
    ("counting", "?"),  # some window counter is running
    ("saturated_steps", "i8", J),
    ("error_steps", "i8", J),
    ("u_prev2", "f8", J),  # the command two steps ago
    ("hf_share", "f8", J),  # exponentially weighted share of steps with chattering above
    ("buzz_ms", "f8", J),  # exponentially weighted mean square of the alternating part
    ("buzz_warned", "i8", J),  # 1 while a buzz warning stands (cleared below half of it)
    ("buzz_warning_t", "f8", J),  # when the last buzz warning was given (NaN: never)
    ("buzz_warning_rms", "f8", J),  # the highest RMS since then, N·m
    ("steps", "i8"),
)

FAULT = struct(
    ("code", "i8"),
    ("joint", "i8"),
    ("value", "f8"),  # the offending value, SI units
    ("limit", "f8"),  # the limit it crossed, SI units
    ("count", "i8"),  # steps counted, for window checks
    ("t_s", "f8"),
    ("urgent", "?"),
)

SAFE_STOP = struct(
    ("decel_s", "f8"),
    ("emergency_decel_s", "f8"),
    ("hold_s", "f8"),
    ("kp", "f8", J),
    ("kd", "f8", J),
    ("rest_speed", "f8"),  # rad/s
    ("max_duration_s", "f8"),
    ("nominal", dynamics.TWO_LINK),  # for the gravity compensation
)

SAFE_STOP_STATE = struct(
    ("active", "?"),
    ("end_status", "i8"),  # what the session becomes once at rest
    ("q0", "f8", J),
    ("dq0", "f8", J),
    ("decel_s", "f8"),
    ("elapsed_s", "f8"),
    ("rest_s", "f8"),
    ("q_ref", "f8", J),
    ("dq_ref", "f8", J),
)


@kernel
def set_fault(f, code: int, joint: int, value: float, limit: float, count: int, t: float,
              urgent: bool) -> None:
    f.code = code
    f.joint = joint
    f.value = value
    f.limit = limit
    f.count = count
    f.t_s = t
    f.urgent = urgent


@kernel
def alternating(u: float, u_1: float, u_2: float) -> float:
    """The alternating part of a sampled torque, ``(u_k − 2u_{k−1} + u_{k−2})/4``: the
    amplitude of a buzz at half the loop's rate (the sampled loop's instability), half
    of it at a quarter, nothing of a ramp or a smooth motion."""
    return 0.25 * (u - 2.0 * u_1 + u_2)


@kernel
def buzz(sup, ss, j: int, alternating_nm: float, t: float) -> bool:
    """The sustained buzz of joint ``j``: the RMS of the command's alternating part over
    the window (exponentially weighted, ``ms ← ms + (dt/T)(a² − ms)``) against the
    warning limit (recorded in ``ss``: given once, again only after the RMS has fallen
    below half of it) and the fault limit; returns whether it is beyond the fault limit.
    The count check (:data:`CHATTERING_SHARE`) catches a loop going unstable within tens
    of milliseconds; this one a steady buzz below its amplitude, which the patient feels
    and the drives wear under."""
    ms = ss.buzz_ms[j] + sup.buzz_avg * (alternating_nm * alternating_nm - ss.buzz_ms[j])
    ss.buzz_ms[j] = ms
    warning = sup.buzz_warning[j]
    if ss.buzz_warned[j] == 0:
        if ms > warning * warning:
            ss.buzz_warned[j] = 1
            ss.buzz_warning_t[j] = t
            ss.buzz_warning_rms[j] = math.sqrt(ms)
    elif ms < 0.25 * warning * warning:
        ss.buzz_warned[j] = 0
    elif ms > ss.buzz_warning_rms[j] * ss.buzz_warning_rms[j]:
        ss.buzz_warning_rms[j] = math.sqrt(ms)
    return ms > sup.buzz_fault[j] * sup.buzz_fault[j]


@kernel
def supervise(sup, ss, fault, t: float, dt: float, q, dq, raw_speed, e, u,
              estimates: float, u_safe) -> bool:
    """Limit ``u`` into ``u_safe`` and look for a fault (recorded in ``fault``); returns
    whether there is one. ``estimates`` is the controller's estimate norm; ``raw_speed``
    the speed from the angle's difference (the speed check takes the larger)."""
    if not ss.started:
        ss.started = True
        for j in range(N_JOINTS):
            ss.dq_prev[j] = dq[j]
            ss.u_prev[j] = u[j]
            ss.u_prev2[j] = u[j]
    ddq = ((dq[0] - ss.dq_prev[0]) / dt, (dq[1] - ss.dq_prev[1]) / dt)
    ok_rms = (True, True)
    for j in range(N_JOINTS):
        # Chattering: the command's alternating part beyond its limit on most steps.
        a = alternating(u[j], ss.u_prev[j], ss.u_prev2[j])
        above = 1.0 if abs(a) > sup.chattering_limit[j] else 0.0
        ss.hf_share[j] += sup.chattering_avg * (above - ss.hf_share[j])
        if buzz(sup, ss, j, a, t):
            ok_rms = (False, ok_rms[1]) if j == 0 else (ok_rms[0], False)
        ss.dq_prev[j] = dq[j]
        ss.u_prev2[j] = ss.u_prev[j]
        ss.u_prev[j] = u[j]
    ss.steps += 1
    found = False
    if ss.steps % ESTIMATE_CHECK_EVERY == 0:
        if not math.isfinite(estimates):
            set_fault(fault, NONFINITE_ESTIMATES, -1, estimates, sup.estimate_norm_max, 0,
                      t, False)
            found = True
        elif estimates > sup.estimate_norm_max:
            set_fault(fault, ESTIMATE_BOUND, -1, estimates, sup.estimate_norm_max, 0, t,
                      False)
            found = True

    ok_q = (abs(q[0] - sup.soft_centre[0]) <= sup.soft_half_width[0],
            abs(q[1] - sup.soft_centre[1]) <= sup.soft_half_width[1])
    speed = (max(abs(dq[0]), raw_speed[0]), max(abs(dq[1]), raw_speed[1]))
    ok_dq = (speed[0] <= sup.velocity_limit[0], speed[1] <= sup.velocity_limit[1])
    ok_ddq = (abs(ddq[0]) <= sup.acceleration_limit, abs(ddq[1]) <= sup.acceleration_limit)
    ok_e = (abs(e[0]) <= sup.error_limit, abs(e[1]) <= sup.error_limit)
    ok_u = (abs(u[0]) <= sup.torque_limit[0], abs(u[1]) <= sup.torque_limit[1])
    ok_hf = (ss.hf_share[0] <= CHATTERING_SHARE, ss.hf_share[1] <= CHATTERING_SHARE)
    if (ok_q[0] and ok_q[1] and ok_dq[0] and ok_dq[1] and ok_ddq[0] and ok_ddq[1]
            and ok_e[0] and ok_e[1] and ok_u[0] and ok_u[1] and ok_hf[0] and ok_hf[1]
            and ok_rms[0] and ok_rms[1]):
        if ss.counting:
            for j in range(N_JOINTS):
                ss.saturated_steps[j] = 0
                ss.error_steps[j] = 0
            ss.counting = False
        u_safe[0] = u[0]
        u_safe[1] = u[1]
        return found

    # Something is outside its window: the detailed checks.
    ss.counting = True
    if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(dq[0])
            and math.isfinite(dq[1])):
        u_safe[0] = 0.0
        u_safe[1] = 0.0
        set_fault(fault, NONFINITE_STATE, -1, math.nan, math.nan, 0, t, True)
        return True
    if not (math.isfinite(u[0]) and math.isfinite(u[1])):
        u_safe[0] = 0.0
        u_safe[1] = 0.0
        set_fault(fault, NONFINITE_TORQUE, -1, math.nan, math.nan, 0, t, False)
        return True
    for j in range(N_JOINTS):
        u_safe[j] = min(max(u[j], -sup.torque_limit[j]), sup.torque_limit[j])
    if found:
        return True
    for j in range(N_JOINTS):
        if not ok_q[j]:
            limit = sup.soft_upper[j] if q[j] > sup.soft_upper[j] else sup.soft_lower[j]
            set_fault(fault, RANGE_OF_MOTION, j, q[j], limit, 0, t, True)
            return True
        if not ok_dq[j]:
            set_fault(fault, SPEED, j, speed[j], sup.velocity_limit[j], 0, t, True)
            return True
        if not ok_ddq[j]:
            set_fault(fault, ACCELERATION, j, abs(ddq[j]), sup.acceleration_limit, 0, t,
                      True)
            return True
    for j in range(N_JOINTS):
        ss.error_steps[j] = 0 if ok_e[j] else ss.error_steps[j] + 1
        ss.saturated_steps[j] = 0 if ok_u[j] else ss.saturated_steps[j] + 1
    for j in range(N_JOINTS):
        if ss.error_steps[j] >= sup.error_steps:
            set_fault(fault, TRACKING_ERROR, j, abs(e[j]), sup.error_limit, ss.error_steps[j],
                      t, False)
            return True
        if not ok_hf[j]:
            set_fault(fault, CHATTERING, j, ss.hf_share[j], sup.chattering_limit[j], 0, t,
                      False)
            return True
        if not ok_rms[j]:
            set_fault(fault, CHATTERING_RMS, j, math.sqrt(ss.buzz_ms[j]), sup.buzz_fault[j],
                      0, t, False)
            return True
        if ss.saturated_steps[j] >= sup.saturation_steps:
            set_fault(fault, SATURATION, j, abs(u[j]), sup.torque_limit[j],
                      ss.saturated_steps[j], t, False)
            return True
    return False


@kernel
def safe_stop_target(sup, st, tau: float) -> None:
    """The decelerating target at ``tau`` into ``st.q_ref``, ``st.dq_ref``."""
    T = st.decel_s
    tau = min(tau, T)
    for j in range(N_JOINTS):
        q_ref = st.q0[j] + st.dq0[j] * (tau - tau * tau / (2.0 * T))
        st.q_ref[j] = min(max(q_ref, sup.soft_lower[j]), sup.soft_upper[j])
        st.dq_ref[j] = st.dq0[j] * (1.0 - tau / T)


@kernel
def enter_safe_stop(sup, stop, st, q, dq, emergency: bool, end_status: int) -> None:
    """Hand the arm to the safe stop from the measured state (zero if not finite)."""
    finite = True
    for j in range(N_JOINTS):
        if not (math.isfinite(q[j]) and math.isfinite(dq[j])):
            finite = False
    for j in range(N_JOINTS):
        st.q0[j] = q[j] if finite else 0.0
        st.dq0[j] = dq[j] if finite else 0.0
    st.active = True
    st.end_status = end_status
    st.decel_s = stop.emergency_decel_s if emergency else stop.decel_s
    st.elapsed_s = 0.0
    st.rest_s = 0.0
    safe_stop_target(sup, st, 0.0)


STOPPING_ON, AT_REST, OUT_OF_TIME = 0, 1, 2
"""What :func:`safe_stop_torque` says of the safe stop."""


@kernel
def safe_stop_torque(sup, stop, st, q, dq, raw_speed, dt: float, u) -> int:
    """The safe stop's torque now into ``u`` (clipped to the limits); advances its clock.

    Returns ``AT_REST`` once the arm has been at rest for ``hold_s`` — measured speed and
    the angle's difference both below ``rest_speed`` — or ``OUT_OF_TIME`` if
    ``max_duration_s`` passes first (the arm was not brought to rest), else
    ``STOPPING_ON``."""
    safe_stop_target(sup, st, st.elapsed_s)
    st.elapsed_s += dt
    moving = max(abs(dq[0]), abs(dq[1]), raw_speed[0], raw_speed[1])
    if st.elapsed_s >= st.decel_s and moving < stop.rest_speed:
        st.rest_s += dt
    else:
        st.rest_s = 0.0
    g1, g2 = dynamics.gravity(stop.nominal, q[0], q[1])
    u[0] = g1 + stop.kp[0] * (st.q_ref[0] - q[0]) + stop.kd[0] * (st.dq_ref[0] - dq[0])
    u[1] = g2 + stop.kp[1] * (st.q_ref[1] - q[1]) + stop.kd[1] * (st.dq_ref[1] - dq[1])
    for j in range(N_JOINTS):
        u[j] = min(max(u[j], -sup.torque_limit[j]), sup.torque_limit[j])
    if st.rest_s >= stop.hold_s:
        return AT_REST
    if st.elapsed_s >= stop.max_duration_s:
        return OUT_OF_TIME
    return STOPPING_ON
