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

The encoder quantizes the angle and adds noise (drawn ahead by NumPy). The measured
velocity comes from one of three estimators (``velocity_estimator``), fed the encoder's
angle and, with ``model_input``, the acceleration ``a_u = M̄(q)⁻¹u`` the applied torque
gives on a model of the arm (the rest — gravity, friction, the patient — is estimated):

``LOW_PASS``
    The angle's finite difference through a first-order low-pass, as on a drive.
``KALMAN``
    A steady-state Kalman filter on a constant-acceleration model of each joint (white
    jerk of spectral density ``q_j``; measurement variance from the encoder's step and
    noise): with ``a = z₂ + a_u`` predict ``q̂ = z₀ + h z₁ + h²/2 a``, ``v̂ = z₁ + h a``,
    then correct ``z₀, z₁, z₂`` by the gain ``K`` times the innovation ``y − q̂``.
``LEVANT``
    Levant's robust exact differentiator of order 2 (Levant 2003, non-recursive form,
    coefficients 3, 1.5, 1.1) with Lipschitz constant ``L`` of ``q⃛``, explicit Euler:
    ``ż₀ = −3L^{1/3}|σ|^{2/3}sgn σ + z₁``, ``ż₁ = −1.5L^{2/3}|σ|^{1/3}sgn σ + z₂ + a_u``,
    ``ż₂ = −1.1L sgn σ`` with ``σ = z₀ − y``.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels import dynamics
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
    ("velocity_estimator", "i8"),  # LOW_PASS, KALMAN or LEVANT
    ("velocity_alpha", "f8"),  # low-pass: dt / (RC + dt)
    ("kalman_gain", "f8", (3,)),  # Kalman: steady-state gain on [q, q̇, q̈]
    ("levant_l", "f8"),  # Levant: Lipschitz constant of q⃛, rad/s³
    ("levant_l13", "f8"),  # L^(1/3), L^(2/3): computed once
    ("levant_l23", "f8"),
    ("model_input", "?"),  # Kalman, Levant: predict with the applied torque on a model
    ("sensor_delay", "i8"),  # steps from the sensors to the controller
    ("actuator_delay", "i8"),  # steps from the controller to the drives
)

LOW_PASS, KALMAN, LEVANT = 0, 1, 2
"""``velocity_estimator`` codes."""

ESTIMATOR_STATE = (N_JOINTS, 3)
"""Shape of an estimator's state per arm: ``z₀, z₁, z₂`` (angle, speed, acceleration) of
each joint (the low-pass keeps the last angle and speed only)."""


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
    """``q`` to the nearest multiple of ``resolution`` (0: unchanged). Rounded as a float
    (``np.rint``), never through an integer: a fine step makes ``q / resolution`` too large
    for one, and the reading would stick near zero."""
    return np.rint(q / resolution) * resolution if resolution > 0.0 else q


@kernel
def reset_estimator(z, j: int, q: float) -> None:
    """Joint ``j`` of the estimator state ``z`` at rest at angle ``q``."""
    z[j, 0] = q
    z[j, 1] = 0.0
    z[j, 2] = 0.0


@kernel
def _estimate_velocity(p, z, j: int, y: float, a_u: float, dt: float) -> float:
    """One step of the velocity estimator of joint ``j`` for the new reading ``y``;
    ``a_u``: the acceleration the torque applied over the step gives on the model."""
    if p.velocity_estimator == KALMAN:
        k = p.kalman_gain
        a = z[j, 2] + a_u
        q_pred = z[j, 0] + dt * z[j, 1] + 0.5 * dt * dt * a
        v_pred = z[j, 1] + dt * a
        innovation = y - q_pred
        z[j, 0] = q_pred + k[0] * innovation
        z[j, 1] = v_pred + k[1] * innovation
        z[j, 2] = z[j, 2] + k[2] * innovation
    elif p.velocity_estimator == LEVANT:
        sigma = z[j, 0] - y
        a = abs(sigma)
        sgn = math.copysign(1.0, sigma) if sigma != 0.0 else 0.0
        root = a ** (1.0 / 3.0)
        d0 = -3.0 * p.levant_l13 * root * root * sgn + z[j, 1]
        d1 = -1.5 * p.levant_l23 * root * sgn + z[j, 2] + a_u
        z[j, 0] += dt * d0
        z[j, 1] += dt * d1
        z[j, 2] += dt * (-1.1 * p.levant_l * sgn)
    else:
        raw_velocity = (y - z[j, 0]) / dt
        z[j, 0] = y
        z[j, 1] = z[j, 1] + p.velocity_alpha * (raw_velocity - z[j, 1])
    return z[j, 1]


@kernel
def encoder_update(p, model, x: np.ndarray, i: int, noise_row, z, u, q_m, dq_m,
                   dt: float) -> None:
    """The encoder reading after a step: quantized angle plus noise (``noise_row``: standard
    normal draws), and the velocity estimate from it (``z``: the estimator's state; ``u``:
    the torque the drives applied over the step; ``model``: the estimator's model of the
    arm, for the acceleration ``M̄(q)⁻¹u``)."""
    a_u0, a_u1 = 0.0, 0.0
    if p.velocity_estimator != LOW_PASS and p.model_input:
        m11, m12, m22 = dynamics.mass_matrix(model, z[1, 0])
        det = m11 * m22 - m12 * m12
        a_u0 = (m22 * u[0] - m12 * u[1]) / det
        a_u1 = (m11 * u[1] - m12 * u[0]) / det
    for j in range(N_JOINTS):
        q = quantize(x[Q, 2 * i + j], p.resolution)
        if p.noise > 0.0:
            q = q + p.noise * noise_row[j]
        dq_m[j] = _estimate_velocity(p, z, j, q, a_u0 if j == 0 else a_u1, dt)
        q_m[j] = q
