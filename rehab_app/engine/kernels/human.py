r"""Torques on the arm that the robot does not make: the patient's (``τ_hum``), the
world's (``τ_ext``) and the exoskeleton's mechanical end stops.

The patient models (see :mod:`rehab_app.human` for the conditions and their parameters):

- passive tissue, every condition:
  ``τ = −k(q − q₀) − b q̇ + A e^{−B(q − q_lo)} − A e^{−B(q_hi − q)}`` (stiff end of range past
  the anatomical range ``[q_lo, q_hi]``, Riener & Edrich 1999); exponents are capped at 30
  so that a state far out of range (a fault) gives a large finite torque, not an overflow;
- ``spastic``: ``−g·(|q̇| − v_th)⁺`` against the stretched direction (Lance);
- ``rigid``: ``−τ_r·tanh(q̇/v_s)`` (lead-pipe rigidity);
- ``resisting``: bursts ``−A·w(t)·tanh(q̇/v_s)`` with a raised-cosine envelope ``w``; burst
  start times form a Poisson process. The random draws (interval, length, amplitude per
  joint) come from NumPy, ahead of time, into ``bursts`` (see :mod:`rehab_app.engine.model`).

External torques are rectangular pulses or constants from a start time. End stops are a
stiff spring-damper past the hard limits, damped only while moving further in.
All are evaluated once per control step, from the true state.
"""

from __future__ import annotations

import math

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels.maths import N_JOINTS

J = (N_JOINTS,)

RELAXED, SPASTIC, RIGID, RESISTING = 0, 1, 2, 3
"""``kind`` codes, in the order of :data:`rehab_app.human.CONDITION_KINDS`."""

BURSTS = 64
"""Random bursts drawn ahead per arm (the engine refills the buffer between chunks)."""

MAX_EXTERNAL = 16
"""External torques per arm (the session's ``plant.external`` is limited to this many)."""

RESISTING_V_S = math.radians(5.0)
"""Speed scale of the resisting patient's ``tanh``: full resistance once moving."""

END_STOP_STIFFNESS_NM_PER_RAD = 2000.0
END_STOP_DAMPING_NMS_PER_RAD = 20.0

HUMAN = struct(
    ("kind", "i8"),
    ("stiffness", "f8", J),
    ("damping", "f8", J),
    ("rest", "f8", J),  # rad
    ("end_torque", "f8", J),
    ("end_rate", "f8", J),  # 1/rad
    ("anatomical_lower", "f8", J),  # rad
    ("anatomical_upper", "f8", J),
    ("reflex_gain", "f8", J),  # spastic, severity included
    ("reflex_threshold", "f8", J),  # rad/s
    ("resists_flexion", "?"),
    ("resists_extension", "?"),
    ("rigidity", "f8", J),  # rigid τ_r, severity included
    ("rigidity_speed", "f8"),  # rad/s
    ("burst_peak", "f8", J),  # resisting, severity included
)

HUMAN_STATE = struct(
    ("burst_start", "f8"),
    ("burst_end", "f8"),
    ("burst_amplitude", "f8", J),
    ("next_burst", "i8"),
    # Drawn ahead: [interval, length, amplitude factor shoulder, elbow] per burst.
    ("bursts", "f8", (BURSTS, 2 + N_JOINTS)),
)

EXTERNAL = struct(
    ("count", "i8"),
    ("start", "f8", (MAX_EXTERNAL,)),
    ("end", "f8", (MAX_EXTERNAL,)),  # inf for a constant torque
    ("torque", "f8", (MAX_EXTERNAL, N_JOINTS)),
)


@kernel
def passive_torque(h, j: int, q: float, dq: float) -> float:
    """Passive moment of joint ``j`` (see the module docstring)."""
    rate = h.end_rate[j]
    end_range = h.end_torque[j] * (
        math.exp(min(-rate * (q - h.anatomical_lower[j]), 30.0))
        - math.exp(min(-rate * (h.anatomical_upper[j] - q), 30.0))
    )
    return -h.stiffness[j] * (q - h.rest[j]) - h.damping[j] * dq + end_range


@kernel
def start_bursts(hs) -> None:
    """Reset the burst schedule: the first burst is drawn at ``t = 0``."""
    hs.next_burst = 0
    hs.burst_end = 0.0
    hs.burst_start = 0.0


@kernel
def _schedule_burst(h, hs, t: float) -> None:
    draw = hs.bursts[hs.next_burst]
    hs.next_burst += 1
    hs.burst_start = t + draw[0]
    hs.burst_end = hs.burst_start + draw[1]
    for j in range(N_JOINTS):
        hs.burst_amplitude[j] = h.burst_peak[j] * draw[2 + j]


@kernel
def patient_torque(h, hs, t: float, q, dq, out) -> None:
    """``τ_hum`` of every joint at time ``t`` into ``out`` (shape ``(2,)``)."""
    for j in range(N_JOINTS):
        out[j] = passive_torque(h, j, q[j], dq[j])
    if h.kind == SPASTIC:
        for j in range(N_JOINTS):
            v, threshold = dq[j], h.reflex_threshold[j]
            if h.resists_flexion and v > threshold:
                out[j] -= h.reflex_gain[j] * (v - threshold)
            if h.resists_extension and -v > threshold:
                out[j] += h.reflex_gain[j] * (-v - threshold)
    elif h.kind == RIGID:
        for j in range(N_JOINTS):
            out[j] = out[j] - h.rigidity[j] * math.tanh(dq[j] / h.rigidity_speed)
    elif h.kind == RESISTING:
        if t >= hs.burst_end:
            _schedule_burst(h, hs, t)
        if t >= hs.burst_start:
            phase = (t - hs.burst_start) / (hs.burst_end - hs.burst_start)
            w = 0.5 - 0.5 * math.cos(2.0 * math.pi * phase)
            for j in range(N_JOINTS):
                out[j] = out[j] - w * hs.burst_amplitude[j] * math.tanh(dq[j] / RESISTING_V_S)


@kernel
def external_torque(ext, t: float, out) -> None:
    """Sum of the external torques acting at ``t`` into ``out``."""
    for j in range(N_JOINTS):
        out[j] = 0.0
    for k in range(ext.count):
        if ext.start[k] <= t < ext.end[k]:
            for j in range(N_JOINTS):
                out[j] = out[j] + ext.torque[k, j]


@kernel
def end_stop_torque(q: float, dq: float, lower: float, upper: float) -> float:
    """Spring-damper torque past a hard limit (0 inside the limits)."""
    if q < lower:
        past = q - lower
    elif q > upper:
        past = q - upper
    else:
        return 0.0
    pushing = dq if past * dq > 0.0 else 0.0
    return -END_STOP_STIFFNESS_NM_PER_RAD * past - END_STOP_DAMPING_NMS_PER_RAD * pushing
