r"""The desired trajectory of each joint: the protocol's cycles inside a smooth envelope.

For one joint moving between ``a`` and ``b`` (rad) from the start posture ``q₀``:

- the **cycle** goes from ``a`` to ``b`` and back in ``period_s``. Without holds it is the
  sinusoid ``a + (b−a)(1 − cos 2πt/T)/2``; with holds of ``hold_s`` at both ends each
  half-cycle move is cycloidal (``x = σ − sin(2πσ)/2π``: sinusoidal velocity, zero
  acceleration at its ends), so the acceleration stays continuous into and out of a hold;
- the **envelope** ``w(t) = S(t/r)·S((t_a − t)/r)`` (``S`` the quintic smoothstep, ``r`` the
  ramp, ``t_a`` the active time) gives ``q_d = q₀ + w·(cycle − q₀)``: ``q_d``, ``q̇_d`` and
  ``q̈_d`` are continuous and start and end at rest at ``q₀`` (the paper's Assumption 5).

A joint without a motion (``moves`` false), and every joint after its active time, holds
``q₀``.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels.maths import N_JOINTS, smoothstep5

J = (N_JOINTS,)

REFERENCE = struct(
    ("moves", "u1", J),  # 1 if the joint moves (numba has no boolean sub-arrays)
    ("q0", "f8", J),  # start posture, rad
    ("a", "f8", J),  # range_deg[0], rad
    ("b", "f8", J),  # range_deg[1], rad
    ("period_s", "f8", J),
    ("hold_s", "f8", J),
    ("active_s", "f8", J),  # repetitions × (period + 2 hold)
    ("ramp_s", "f8", J),
)
"""A protocol as the kernels read it (built by :func:`rehab_app.trajectory.reference_record`)."""

TWO_PI = 2.0 * math.pi


@kernel
def cycle(a: float, b: float, period: float, hold: float, t: float):
    """The un-ramped cycle at time ``t`` and its first two derivatives."""
    if hold == 0.0:
        w = TWO_PI / period
        c = math.cos(w * t)
        s = math.sin(w * t)
        amp = 0.5 * (b - a)
        return a + amp * (1.0 - c), amp * w * s, amp * w * w * c
    tau = t % (period + 2.0 * hold)
    half = 0.5 * period
    # Segments: move a→b, hold b, move b→a, hold a.
    moving_down = tau >= half + hold
    if moving_down:
        sigma = min(max((tau - half - hold) / half, 0.0), 1.0)
        start, delta = b, a - b
        moving = tau < period + hold
    else:
        sigma = min(max(tau / half, 0.0), 1.0)
        start, delta = a, b - a
        moving = tau < half
    two_pi_sigma = TWO_PI * sigma
    x = sigma - math.sin(two_pi_sigma) / TWO_PI
    q = start + delta * x
    if not moving:
        return q, 0.0, 0.0
    dx = (1.0 - math.cos(two_pi_sigma)) / half
    ddx = TWO_PI * math.sin(two_pi_sigma) / (half * half)
    return q, delta * dx, delta * ddx


@kernel
def joint_reference(ref, j: int, t: float):
    """``(q_d, q̇_d, q̈_d)`` of joint ``j`` at protocol time ``t`` (see the module docstring)."""
    q0 = ref.q0[j]
    if not ref.moves[j] or t >= ref.active_s[j]:
        return q0, 0.0, 0.0
    r = ref.ramp_s[j]
    raw, draw, ddraw = cycle(ref.a[j], ref.b[j], ref.period_s[j], ref.hold_s[j], t)
    up, dup, ddup = smoothstep5(t / r)
    down, ddown, dddown = smoothstep5((ref.active_s[j] - t) / r)
    w = up * down
    dw = dup / r * down - up * ddown / r
    r2 = r * r
    ddw = ddup / r2 * down - 2.0 * dup * ddown / r2 + up * dddown / r2
    rel = raw - q0
    return q0 + w * rel, dw * rel + w * draw, ddw * rel + 2.0 * dw * draw + w * ddraw


@kernel
def sample_reference(ref, times: np.ndarray, out: np.ndarray) -> None:
    """The reference at each of ``times``: ``out[k, 0|1|2, j]`` = ``q_d, q̇_d, q̈_d``."""
    for k in range(times.shape[0]):
        for j in range(N_JOINTS):
            q, dq, ddq = joint_reference(ref, j, times[k])
            out[k, 0, j] = q
            out[k, 1, j] = dq
            out[k, 2, j] = ddq
