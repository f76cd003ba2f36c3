"""Tracking and effort metrics, accumulated sample by sample.

The loop adds every row it records; the report adds the rows read back from
``samples.csv`` of an interrupted run: the same function, so the numbers agree.
Tracking (``e = q_d − q``) counts the rows where the protocol moves (``mode == 0``: not
while held paused, nor during a safe stop), and its steady state those from
``steady_after_s`` on, its largest error before then the first cycle's (where the
surface's integrals and the adaptive estimates are still learning); torque and energy
count every row. The rows held paused
(``mode == 2``) are counted, and so are the pauses: each run of such rows is one.
For the clinic: the range of motion the arm reached (the least and greatest ``q``, every
row), the patient's mean resistance (``|τ_hum|``, every row) and the protocol time
reached (how many repetitions were done). Chattering is the RMS of the torque's
alternating part (:func:`rehab_app.engine.kernels.safety.alternating`), every row, in N·m.
:func:`rehab_app.recording.metrics_summary` turns the sums into the reported values.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels.maths import N_JOINTS
from rehab_app.engine.kernels.safety import alternating
from rehab_app.engine.layout import (
    DQ,
    MODE,
    MODE_PAUSED,
    MODE_RUNNING,
    Q_D,
    T_PROTOCOL,
    TAU_HUM,
    Q,
    T,
    U,
)

J = (N_JOINTS,)

METRICS = struct(
    ("steps", "i8"),  # rows of the protocol moving (mode 0)
    ("steady_steps", "i8"),
    ("all_steps", "i8"),
    ("paused_steps", "i8"),  # rows held paused (mode 2)
    ("pauses", "i8"),  # runs of rows held paused
    ("last_mode", "f8"),  # mode of the last row added (0 before the first)
    ("sq_error", "f8", J),
    ("sq_error_steady", "f8", J),
    ("max_abs_error", "f8", J),
    ("max_abs_error_first", "f8", J),  # over the first cycle's rows
    ("peak_torque", "f8", J),
    ("sq_torque", "f8", J),
    ("torque_variation", "f8", J),
    ("energy", "f8", J),
    ("u_last", "f8", J),
    ("u_last2", "f8", J),  # the torque two rows ago
    ("sq_alternating", "f8", J),
    ("q_min", "f8", J),
    ("q_max", "f8", J),
    ("abs_tau_hum", "f8", J),
    ("last_t", "f8"),
    ("last_t_protocol", "f8"),
)


@kernel
def _max(a: float, b: float) -> float:
    """``max`` that propagates NaN (a NaN sample makes the metric NaN, as it should)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@kernel
def _min(a: float, b: float) -> float:
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


@kernel
def add_sample(m, row, dt: float, steady_after_s: float) -> None:
    """Add one sample row (:data:`rehab_app.engine.layout.LAYOUT`) to the sums ``m``."""
    t = row[T]
    mode = row[MODE]
    if mode == MODE_PAUSED:
        m.paused_steps += 1
        if m.last_mode != MODE_PAUSED:
            m.pauses += 1
    m.last_mode = mode
    if mode == MODE_RUNNING:
        m.steps += 1
        steady = t >= steady_after_s
        if steady:
            m.steady_steps += 1
        for j in range(N_JOINTS):
            e = row[Q_D + j] - row[Q + j]
            m.sq_error[j] += e * e
            m.max_abs_error[j] = _max(m.max_abs_error[j], abs(e))
            if steady:
                m.sq_error_steady[j] += e * e
            else:
                m.max_abs_error_first[j] = _max(m.max_abs_error_first[j], abs(e))
    for j in range(N_JOINTS):
        u = row[U + j]
        m.peak_torque[j] = _max(m.peak_torque[j], abs(u))
        m.sq_torque[j] += u * u
        if m.all_steps > 0:
            m.torque_variation[j] += abs(u - m.u_last[j])
        if m.all_steps > 1:
            buzz = alternating(u, m.u_last[j], m.u_last2[j])
            m.sq_alternating[j] += buzz * buzz
        m.u_last2[j] = m.u_last[j]
        m.energy[j] += abs(u * row[DQ + j]) * dt
        m.u_last[j] = u
        q = row[Q + j]
        if m.all_steps == 0:
            m.q_min[j] = q
            m.q_max[j] = q
        else:
            m.q_min[j] = _min(m.q_min[j], q)
            m.q_max[j] = _max(m.q_max[j], q)
        m.abs_tau_hum[j] += abs(row[TAU_HUM + j])
    m.all_steps += 1
    m.last_t = t
    m.last_t_protocol = row[T_PROTOCOL]


@kernel
def add_rows(m, rows: np.ndarray, dt: float, steady_after_s: float) -> None:
    """Add every row of ``rows`` (shape ``(k, width)``)."""
    for r in range(rows.shape[0]):
        add_sample(m, rows[r], dt, steady_after_s)
