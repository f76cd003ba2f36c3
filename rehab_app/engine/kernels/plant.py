r"""The simulated plant between two ``pinocchio.aba`` calls: friction, RK4 and sensors.

The plant integrates eq. (1),

.. math::
    M(q)\ddot q + C(q,\dot q)\dot q + G(q) + F(\dot q) = u_{applied} + τ_{hum} + τ_{ext},

with classic RK4 at the control step, the torque held over the step (zero-order hold, as
a drive does). ``pinocchio.aba`` gives ``q̈`` for the joint torque minus friction at each of
the four stages; these kernels prepare its inputs and combine its results. ``F`` is the
drive friction, viscous plus smooth Coulomb ``F_c·tanh(q̇/v_s)``; it is stiff in velocity,
so it is evaluated at every stage.

The state of all arms of a batch lives in one array ``x`` of shape ``(ROWS, 2N)``
(arm ``i``'s joints at columns ``2i, 2i + 1``, Pinocchio's order), so that the rows
``Q_IN, V_IN, TAU_IN`` are the contiguous vectors ``aba`` reads:

=============== ==============================================================
row             content
=============== ==============================================================
``Q, DQ``       true state at the start of the step
``TAU``         torque held over the step (applied + patient + external)
``Q_IN..TAU_IN``  ``aba``'s inputs for the current stage
``A1..A3``      accelerations of stages 1–3
``V2, V3``      velocities of stages 2–3
``VISCOUS, COULOMB, INV_VS, H``  friction constants and the step (per joint)
=============== ==============================================================

The encoder quantizes the angle and adds noise (drawn ahead by NumPy); the measured
velocity is its finite difference through a first-order low-pass filter, as on a drive.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels.maths import N_JOINTS

J = (N_JOINTS,)

Q, DQ, TAU, Q_IN, V_IN, TAU_IN, A1, A2, A3, V2, V3, VISCOUS, COULOMB, INV_VS, H = range(15)
ROWS = 15

PLANT = struct(
    ("effort", "f8", J),  # actuator saturation, N·m
    ("lower", "f8", J),  # hard limits (end stops), rad
    ("upper", "f8", J),
    ("ideal_sensors", "?"),
    ("resolution", "f8"),  # encoder step, rad (0: none)
    ("noise", "f8"),  # encoder noise standard deviation, rad
    ("velocity_alpha", "f8"),  # dt / (RC + dt) of the velocity low-pass
)


@kernel
def friction(x: np.ndarray, c: int, v: float) -> float:
    """Drive friction of column ``c`` at speed ``v``: viscous plus smooth Coulomb."""
    return x[VISCOUS, c] * v + x[COULOMB, c] * math.tanh(v * x[INV_VS, c])


@kernel
def load_step(x: np.ndarray, i: int, tau) -> None:
    """Hold ``tau`` (shape ``(2,)``) on arm ``i`` over the step; set the first stage."""
    for j in range(N_JOINTS):
        c = 2 * i + j
        v = x[DQ, c]
        x[TAU, c] = tau[j]
        x[Q_IN, c] = x[Q, c]
        x[V_IN, c] = v
        x[TAU_IN, c] = tau[j] - friction(x, c, v)


@kernel
def rk4_stage(x: np.ndarray, a: np.ndarray, stage: int) -> None:
    """After stage ``stage`` (1, 2 or 3) gave ``q̈ = a``: the next stage's ``aba`` inputs.

    ``v₂ = q̇ + h/2·a₁ at q + h/2·q̇``; ``v₃ = q̇ + h/2·a₂ at q + h/2·v₂``;
    ``v₄ = q̇ + h·a₃ at q + h·v₃``.
    """
    for c in range(x.shape[1]):
        h = x[H, c]
        half = 0.5 * h
        if stage == 1:
            x[A1, c] = a[c]
            v = x[DQ, c] + half * a[c]
            x[Q_IN, c] = x[Q, c] + half * x[DQ, c]
            x[V2, c] = v
        elif stage == 2:
            x[A2, c] = a[c]
            v = x[DQ, c] + half * a[c]
            x[Q_IN, c] = x[Q, c] + half * x[V2, c]
            x[V3, c] = v
        else:
            x[A3, c] = a[c]
            v = x[DQ, c] + h * a[c]
            x[Q_IN, c] = x[Q, c] + h * x[V3, c]
        x[V_IN, c] = v
        x[TAU_IN, c] = x[TAU, c] - friction(x, c, v)


@kernel
def rk4_finish(x: np.ndarray, a: np.ndarray, i: int) -> None:
    """Arm ``i``'s state after the step, from the four stages (``a`` is stage 4's ``q̈``)."""
    for j in range(N_JOINTS):
        c = 2 * i + j
        sixth = x[H, c] / 6.0
        dq = x[DQ, c]
        x[Q, c] = x[Q, c] + sixth * (dq + 2.0 * (x[V2, c] + x[V3, c]) + x[V_IN, c])
        x[DQ, c] = dq + sixth * (x[A1, c] + 2.0 * (x[A2, c] + x[A3, c]) + a[c])


@kernel
def quantize(q: float, resolution: float) -> float:
    return round(q / resolution) * resolution if resolution > 0.0 else q


@kernel
def encoder_update(p, x: np.ndarray, i: int, noise_row, q_m, dq_m, dt: float) -> None:
    """The encoder reading after a step: quantized angle plus noise (``noise_row``: standard
    normal draws), and its filtered finite difference."""
    for j in range(N_JOINTS):
        q = quantize(x[Q, 2 * i + j], p.resolution)
        if p.noise > 0.0:
            q = q + p.noise * noise_row[j]
        raw_velocity = (q - q_m[j]) / dt
        dq_m[j] = dq_m[j] + p.velocity_alpha * (raw_velocity - dq_m[j])
        q_m[j] = q
