r"""Closed-form dynamics of the planar 2-link arm, independent of Pinocchio.

Each link ``i`` is one rigid body (human segment + exoskeleton link, merged as Pinocchio
merges them): mass ``m_i``, centre of mass ``c_i = (c_ix, c_iz)`` in the link frame, inertia
``I_i`` about its centre of mass and the joint axis, and the reflected motor inertia ``J_i``
on the joint. ``l = (l_x, l_z)`` is the elbow's position in the upper-arm frame. With
``h(q_2) = a cos q_2 + b sin q_2``, ``a = l·c_2``, ``b = l_z c_{2x} − l_x c_{2z}``:

.. math::
    M = \begin{bmatrix}
        J_1 + I_1 + I_2 + m_1|c_1|^2 + m_2(|l|^2 + |c_2|^2 + 2h) & I_2 + m_2(|c_2|^2 + h) \\
        I_2 + m_2(|c_2|^2 + h) & J_2 + I_2 + m_2|c_2|^2 \end{bmatrix}

    C = m_2 h'(q_2) \begin{bmatrix} \dot q_2 & \dot q_1 + \dot q_2 \\ -\dot q_1 & 0
        \end{bmatrix}, \quad h' = -a \sin q_2 + b \cos q_2 \quad
        (\text{Christoffel form: } \dot M - 2C \text{ is skew-symmetric})

    G_2 = g\,m_2 (c_{2x}\cos q_{12} - c_{2z}\sin q_{12}), \quad
    G_1 = g\,m_1 (c_{1x}\cos q_1 - c_{1z}\sin q_1) + g\,m_2 (l_x\cos q_1 - l_z\sin q_1) + G_2

These are the controllers' nominal models (the true arm with deliberate mass errors) and
the safe stop's gravity compensation; the tests check them against Pinocchio, and the
engine's plant against them. ``viscous`` is the drive's viscous friction known to the
controller (``F̄(q̇) = viscous·q̇``).
"""

from __future__ import annotations

import math

from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels.maths import N_JOINTS

TWO_LINK = struct(
    ("m11", "f8"),  # constant part of M₁₁
    ("m12", "f8"),  # constant part of M₁₂
    ("m22", "f8"),
    ("m2", "f8"),  # mass of link 2
    ("a", "f8"),  # h = a cos q₂ + b sin q₂
    ("b", "f8"),
    ("g1x", "f8"),  # gravity terms (g times first moments of mass)
    ("g1z", "f8"),
    ("g2x", "f8"),
    ("g2z", "f8"),
    ("viscous", "f8", (N_JOINTS,)),
)
"""Parameters of the closed form (built by :func:`rehab_app.engine.model.two_link`)."""


@kernel
def mass_matrix(p, q2: float) -> tuple[float, float, float]:
    """``(M₁₁, M₁₂, M₂₂)`` of the symmetric ``M(q)`` (depends on ``q₂`` only)."""
    h = p.a * math.cos(q2) + p.b * math.sin(q2)
    return p.m11 + 2.0 * p.m2 * h, p.m12 + p.m2 * h, p.m22


@kernel
def coriolis_factor(p, q2: float) -> float:
    """``k = m₂h'(q₂)``: ``C = k [[q̇₂, q̇₁ + q̇₂], [−q̇₁, 0]]``."""
    return p.m2 * (-p.a * math.sin(q2) + p.b * math.cos(q2))


@kernel
def gravity(p, q1: float, q2: float) -> tuple[float, float]:
    """``G(q)``, N·m."""
    q12 = q1 + q2
    g2 = p.g2x * math.cos(q12) - p.g2z * math.sin(q12)
    return p.g1x * math.cos(q1) - p.g1z * math.sin(q1) + g2, g2


@kernel
def inverse_dynamics(p, q, dq, ddq, out) -> None:
    """``out = M(q) q̈ + C(q, q̇) q̇ + G(q) + F̄(q̇)`` (arrays of shape ``(2,)``)."""
    m11, m12, m22 = mass_matrix(p, q[1])
    k = coriolis_factor(p, q[1])
    g1, g2 = gravity(p, q[0], q[1])
    out[0] = (m11 * ddq[0] + m12 * ddq[1] + k * dq[1] * dq[0] + k * (dq[0] + dq[1]) * dq[1]
              + g1 + p.viscous[0] * dq[0])
    out[1] = m12 * ddq[0] + m22 * ddq[1] - k * dq[0] * dq[0] + g2 + p.viscous[1] * dq[1]


@kernel
def forward_dynamics(p, q1: float, q2: float, dq1: float, dq2: float, t1: float, t2: float):
    """``q̈ = M⁻¹(τ − C q̇ − G)`` for joint torque ``(t1, t2)`` (friction not included)."""
    m11, m12, m22 = mass_matrix(p, q2)
    k = coriolis_factor(p, q2)
    g1, g2 = gravity(p, q1, q2)
    r1 = t1 - k * (dq2 * dq1 + (dq1 + dq2) * dq2) - g1
    r2 = t2 + k * dq1 * dq1 - g2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det
