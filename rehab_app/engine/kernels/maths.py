"""Small maths shared by several kernels."""

from __future__ import annotations

import math

from rehab_app.engine.jit import kernel

N_JOINTS = 2
"""Joints per arm (shoulder, elbow): every per-joint loop of the kernels."""


@kernel
def sig(x: float, a: float) -> float:
    """Signed power ``sig(x)^a = sign(x)·|x|^a``.

    For odd integers ``p > q > 0`` and ``a = q/p`` this is the real ``x^(q/p)`` of the paper.
    """
    return math.copysign(abs(x) ** a, x)


@kernel
def smoothstep5(x: float) -> tuple[float, float, float]:
    """Quintic ``S(x) = 10x³ − 15x⁴ + 6x⁵`` on ``[0, 1]`` (clamped), with ``dS/dx`` and
    ``d²S/dx²``: both derivatives are zero at 0 and 1."""
    x = min(max(x, 0.0), 1.0)
    x2 = x * x
    s = x2 * x * (10.0 - 15.0 * x + 6.0 * x2)
    ds = 30.0 * x2 * (1.0 - x) ** 2
    dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return s, ds, dds


@kernel
def clamp(x: float, lower: float, upper: float) -> float:
    return min(max(x, lower), upper)


@kernel
def norm2(x0: float, x1: float) -> float:
    """Euclidean norm of a 2-vector."""
    return math.sqrt(x0 * x0 + x1 * x1)
