"""One step of a batch of arms, between the ``pinocchio.aba`` calls of the plant.

For each arm that is still running, a step is

    control (:mod:`rehab_app.engine.kernels.control`: commands → reference → controller
    or safe stop → supervisor) → plant: saturation, patient, external torques, end stops
    → sample row

in :func:`begin` (which also loads RK4's first stage), then three :func:`rk4_stage` and
four ``aba`` calls in Python (:mod:`rehab_app.engine.plant`), then :func:`finish`: RK4's
result, the encoder, protocol time, and the end of the session. :func:`finish_and_begin`
is both for consecutive steps (one call instead of two).

Each arm has its own model (constants, :data:`rehab_app.engine.kernels.batch.ARM`) and
state (``ARM_STATE``); one arm's fault safe-stops that arm only. An arm that has ended is
frozen: it records nothing and its state no longer changes.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine import layout
from rehab_app.engine.jit import kernel
from rehab_app.engine.kernels import (
    controllers,
    delay,
    human,
    metrics,
    plant,
    reference,
    safety,
)
from rehab_app.engine.kernels.batch import (
    COMPLETED,
    FAULT,
    IDLE,
    NO_REQUEST,
    NOISE_ROWS,
    RUNNING,
    STOPPED,
    STOPPING,
)
from rehab_app.engine.kernels.control import advance_protocol_time, control
from rehab_app.engine.kernels.maths import N_JOINTS


@kernel
def reset(model, data, x: np.ndarray) -> None:
    """Every arm at rest at its start posture, time 0, running."""
    for i in range(model.shape[0]):
        arm, st = model[i], data[i]
        st.k = 0
        st.status = RUNNING
        st.ending = 0
        st.stop_request = NO_REQUEST
        st.pause_request = NO_REQUEST
        st.tau_steps = 0.0
        st.rate = st.rate_from = st.rate_to = 1.0
        st.rate_t0 = 0.0
        for j in range(N_JOINTS):
            c = 2 * i + j
            q0 = arm.reference.q0[j]
            x[plant.Q, c] = q0
            x[plant.DQ, c] = 0.0
            st.q_m[j] = plant.quantize(q0, arm.plant.resolution)
            st.dq_m[j] = 0.0
            plant.reset_estimator(st.estimator, j, st.q_m[j])
            for r in range(delay.SLOTS):  # at rest before the start, no torque
                st.delay_q[r, j] = st.q_m[j]
                st.delay_dq[r, j] = 0.0
                st.delay_u[r, j] = 0.0
        human.start_bursts(st.human)
        # η = −ė(0) from the first measurement and reference.
        de0 = np.empty(N_JOINTS)
        for j in range(N_JOINTS):
            _, dq_d, _ = reference.joint_reference(arm.reference, j, 0.0)
            de0[j] = dq_d - st.dq_m[j]
        controllers.reset(arm.controller, st.controller, de0)
        for j in range(N_JOINTS):
            st.q_mark[j] = st.q_m[j]
            st.raw_speed[j] = 0.0
        st.k_mark = 0
        st.supervisor.started = False
        st.supervisor.counting = False
        st.supervisor.steps = 0
        for j in range(N_JOINTS):
            st.supervisor.saturated_steps[j] = 0
            st.supervisor.error_steps[j] = 0
            st.supervisor.hf_share[j] = 0.0
            st.supervisor.buzz_ms[j] = 0.0
            st.supervisor.buzz_warned[j] = 0
            st.supervisor.buzz_warning_t[j] = math.nan
            st.supervisor.buzz_warning_rms[j] = 0.0
        st.safe_stop.active = False
        st.fault.code = safety.NO_FAULT



@kernel
def _simulate(arm, st, x: np.ndarray, i: int, t: float) -> None:
    """The plant's side of the step: saturation, the patient's and external torques and
    the end stops (from the true state), held over the step as RK4's first stage."""
    q, dq, tau = st.q, st.dq, st.tau
    for j in range(N_JOINTS):
        q[j] = x[plant.Q, 2 * i + j]
        dq[j] = x[plant.DQ, 2 * i + j]
        st.u_applied[j] = st.u_safe[j]
    delay.delay(st.delay_u, st.k, arm.plant.actuator_delay, st.u_applied)
    for j in range(N_JOINTS):
        limit = arm.plant.effort[j]
        st.u_applied[j] = min(max(st.u_applied[j], -limit), limit)
    human.patient_torque(arm.human, st.human, t, q, dq, st.tau_hum)
    human.external_torque(arm.external, t, st.tau_ext)
    for j in range(N_JOINTS):
        stop = human.end_stop_torque(q[j], dq[j], arm.plant.lower[j], arm.plant.upper[j])
        if stop != 0.0:
            st.tau_ext[j] = st.tau_ext[j] + stop
        tau[j] = st.u_applied[j] + st.tau_hum[j] + st.tau_ext[j]
    plant.load_step(x, i, tau)


@kernel
def record_sample(arm, st, x: np.ndarray, i: int, t: float, row) -> None:
    """Fill ``row``, arm ``i``'s sample of the step at session time ``t`` (s), in the
    layout of :data:`rehab_app.engine.layout.LAYOUT`: ``q, dq`` from the plant rows ``x``
    (:mod:`rehab_app.engine.kernels.plant`, column ``2 i + j``), the reference, ``u_applied``,
    ``tau_hum``, ``tau_ext`` and the controller's ``s`` from ``st``, the protocol time its
    reference was computed at and the mode: held paused while that reference's rate is 0
    (protocol time has not moved since the last row), running while the rate ramps down
    on a pause or up on a resume, safe stop (``s`` not a number) while it runs.

    Called once per step after :func:`rehab_app.engine.kernels.control.control` and the
    plant's torques; a plant outside the engine (servo drives) records its rows with it."""
    row[layout.T] = t
    row[layout.T_PROTOCOL] = st.tau_steps * arm.dt_s
    for j in range(N_JOINTS):
        row[layout.Q_D + j] = st.q_d[j]
        row[layout.Q + j] = x[plant.Q, 2 * i + j]
        row[layout.DQ_D + j] = st.dq_d[j]
        row[layout.DQ + j] = x[plant.DQ, 2 * i + j]
        row[layout.U + j] = st.u_applied[j]
        row[layout.TAU_HUM + j] = st.tau_hum[j]
        row[layout.TAU_EXT + j] = st.tau_ext[j]
    stopping = st.safe_stop.active
    for j in range(N_JOINTS):
        row[layout.S + j] = math.nan if stopping else st.controller.s[j]
    row[layout.SWITCHING_GAIN] = math.nan if stopping else st.controller.switching_gain
    if stopping:
        row[layout.MODE] = layout.MODE_SAFE_STOP
    elif st.rate == 0.0:
        row[layout.MODE] = layout.MODE_PAUSED
    else:
        row[layout.MODE] = layout.MODE_RUNNING


@kernel
def _delay_reading(arm, st) -> None:
    """What reaches the controller of the reading just taken: the one of
    ``sensor_delay`` steps ago."""
    delay.delay(st.delay_q, st.k, arm.plant.sensor_delay, st.q_m)
    delay.delay(st.delay_dq, st.k, arm.plant.sensor_delay, st.dq_m)


@kernel
def _begin_arm(arm, st, x: np.ndarray, i: int, row) -> None:
    t = st.k * arm.dt_s
    if arm.plant.ideal_sensors:
        for j in range(N_JOINTS):
            st.q_m[j] = x[plant.Q, 2 * i + j]
            st.dq_m[j] = x[plant.DQ, 2 * i + j]
    _delay_reading(arm, st)
    control(arm, st, t)
    _simulate(arm, st, x, i, t)
    record_sample(arm, st, x, i, t, row)


@kernel
def _hold_frozen(st, x: np.ndarray, i: int) -> None:
    """An arm that has ended: no torque, and its state is not advanced."""
    for j in range(N_JOINTS):
        st.tau[j] = 0.0
    plant.load_step(x, i, st.tau)


@kernel
def begin(model, data, x: np.ndarray, block: np.ndarray, r: int) -> None:
    """Start the step of every running arm; arm ``i``'s sample goes to ``block[r, i]``."""
    for i in range(model.shape[0]):
        if data[i].status >= COMPLETED or data[i].status == IDLE:
            _hold_frozen(data[i], x, i)
        else:
            _begin_arm(model[i], data[i], x, i, block[r, i])


@kernel
def rk4_stage(x: np.ndarray, a: np.ndarray, stage: int) -> None:
    """See :func:`rehab_app.engine.kernels.plant.rk4_stage`."""
    plant.rk4_stage(x, a, stage)


@kernel
def _finish_arm(arm, st, x: np.ndarray, i: int, a: np.ndarray, row) -> bool:
    """Complete the step (``row``: its sample); returns whether the arm has ended."""
    plant.rk4_finish(x, a, i)
    metrics.add_sample(st.metrics, row, arm.dt_s, arm.steady_after_s)
    for j in range(N_JOINTS):
        speed = abs(x[plant.DQ, 2 * i + j])
        if st.ending == 0 and not (speed < safety.UNSTABLE_SPEED_RAD_S
                                   and math.isfinite(x[plant.Q, 2 * i + j])):
            safety.set_fault(st.fault, safety.SIMULATION_UNSTABLE, j, speed,
                             safety.UNSTABLE_SPEED_RAD_S, 0, st.k * arm.dt_s, True)
            st.k += 1
            st.status = FAULT
            return True
    if not arm.plant.ideal_sensors:
        plant.encoder_update(arm.plant, arm.safe_stop.nominal, x, i,
                             st.noise[st.k % NOISE_ROWS], st.estimator, st.u_applied, st.q_m,
                             st.dq_m, arm.dt_s)
    st.k += 1
    advance_protocol_time(arm, st)
    return end_of_step(arm, st, x, i)


@kernel
def end_of_step(arm, st, x: np.ndarray, i: int) -> bool:
    """After the step's protocol time has advanced: whether arm ``i`` ends here (its
    ``status`` set). A safe stop that has brought the arm to rest ends it as it asked
    (stopped, completed; a fault if the true state ``x`` disagrees with the sensors that
    read rest); a run whose protocol time has reached its duration ends only at rest
    (:func:`_end_of_run`). A plant outside the engine (servo drives) ends its steps
    with it, its ``x`` holding what the drives measured."""
    if st.ending != 0:
        if st.ending != FAULT:
            _confirm_rest(arm, st, x, i)
        st.status = st.ending
        return True
    if not st.safe_stop.active and st.tau_steps * arm.dt_s >= arm.duration_s - 1e-9:
        return _end_of_run(arm, st, x, i)
    return False


@kernel
def _fastest_true(x: np.ndarray, i: int) -> tuple[int, float]:
    """The simulated arm's faster joint and its speed (the true state)."""
    s0, s1 = abs(x[plant.DQ, 2 * i]), abs(x[plant.DQ, 2 * i + 1])
    return (0, s0) if s0 >= s1 else (1, s1)


@kernel
def _confirm_rest(arm, st, x: np.ndarray, i: int) -> None:
    """The safe stop read the arm at rest from its sensors: in simulation the true state
    must agree, else the arm ends as a fault (its sensors cannot be trusted)."""
    j, speed = _fastest_true(x, i)
    if not speed < arm.safe_stop.rest_speed:
        safety.set_fault(st.fault, safety.REST_NOT_CONFIRMED, j, speed,
                         arm.safe_stop.rest_speed, 0, st.k * arm.dt_s, True)
        st.ending = FAULT


@kernel
def _end_of_run(arm, st, x: np.ndarray, i: int) -> bool:
    """Protocol time has reached the run's duration: the run ends only at rest. Cut
    short of the protocol (a duration shorter than it), the safe stop brings the arm to
    rest and it ends as stopped; at the protocol's end (which settles at rest) it is
    completed at once if measured and true speeds are below the rest speed, else after
    a safe stop. Returns whether the arm has ended."""
    cut = arm.duration_s < arm.protocol_s - 1e-9
    _, true_speed = _fastest_true(x, i)
    moving = max(true_speed, abs(st.dq_m[0]), abs(st.dq_m[1]), st.raw_speed[0],
                 st.raw_speed[1])
    if not cut and moving < arm.safe_stop.rest_speed:
        st.status = COMPLETED
        return True
    safety.enter_safe_stop(arm.supervisor, arm.safe_stop, st.safe_stop, st.q_m, st.dq_m,
                           False, STOPPED if cut else COMPLETED)
    code = safety.DURATION_REACHED if cut else safety.PROTOCOL_ENDED_MOVING
    safety.set_fault(st.fault, code, -1, moving, arm.safe_stop.rest_speed, 0,
                     st.k * arm.dt_s, False)
    st.status = STOPPING
    return False


@kernel
def finish(model, data, x: np.ndarray, a: np.ndarray, block: np.ndarray, r: int) -> int:
    """Complete the step of every running arm (``a``: the fourth stage's ``q̈``; its
    samples are ``block[r]``); returns how many arms ended with it."""
    ended = 0
    for i in range(model.shape[0]):
        st = data[i]
        if RUNNING <= st.status <= STOPPING and _finish_arm(model[i], st, x, i, a,
                                                            block[r, i]):
            ended += 1
    return ended


@kernel
def finish_and_begin(model, data, x: np.ndarray, a: np.ndarray, block: np.ndarray,
                     r: int) -> int:
    """:func:`finish` the step of ``block[r]``, then :func:`begin` the next into
    ``block[r + 1]`` — unless an arm ended: the caller sees the count and decides."""
    ended = finish(model, data, x, a, block, r)
    if ended == 0:
        begin(model, data, x, block, r + 1)
    return ended


@kernel
def open_loop_begin(model, data, x: np.ndarray, u: np.ndarray) -> None:
    """Hold torque ``u[i]`` on each arm ``i`` over the next step, no controller
    (saturation, patient, external torques and end stops as in a session)."""
    for i in range(model.shape[0]):
        arm, st = model[i], data[i]
        for j in range(N_JOINTS):
            st.u_safe[j] = u[i, j]
        _simulate(arm, st, x, i, st.k * arm.dt_s)


@kernel
def open_loop_finish(model, data, x: np.ndarray, a: np.ndarray) -> None:
    """Complete an open-loop step: RK4's result and the encoder."""
    for i in range(model.shape[0]):
        arm, st = model[i], data[i]
        plant.rk4_finish(x, a, i)
        if arm.plant.ideal_sensors:
            for j in range(N_JOINTS):
                st.q_m[j] = x[plant.Q, 2 * i + j]
                st.dq_m[j] = x[plant.DQ, 2 * i + j]
        else:
            plant.encoder_update(arm.plant, arm.safe_stop.nominal, x, i,
                                 st.noise[st.k % NOISE_ROWS], st.estimator, st.u_applied,
                                 st.q_m, st.dq_m, arm.dt_s)
        _delay_reading(arm, st)
        st.k += 1
