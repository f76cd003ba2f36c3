"""Finite-time convergence on the sliding surface (Lemma 2), on a double integrator."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from rehab_app.controllers import ItsmConfig
from rehab_app.engine.controller import ControlLaw
from rehab_app.engine.kernels import controllers as ck

ALPHA, BETA = 3.0, 1.0  # the paper's gains
DT = 1e-4


@functools.lru_cache
def _settle_time(x0: float, gamma: float, ball: float, t_max: float = 30.0) -> float:
    """Time for system (8), ẍ = −α·sig(ẋ)^γ − β·sig(x)^(γ/(2−γ)), to enter |x|,|ẋ| < ball
    (RK4 with plain floats: this is a scalar ODE)."""
    g2 = gamma / (2 - gamma)

    def acc(x: float, v: float) -> float:
        return -ALPHA * math.copysign(abs(v) ** gamma, v) - BETA * math.copysign(abs(x) ** g2, x)

    x, v, t = x0, 0.0, 0.0
    h = DT
    while t < t_max:
        if abs(x) < ball and abs(v) < ball:
            return t
        a1 = acc(x, v)
        a2 = acc(x + 0.5 * h * v, v + 0.5 * h * a1)
        a3 = acc(x + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2)
        a4 = acc(x + h * (v + 0.5 * h * a2), v + h * a3)
        x += h / 6 * (v + 2 * (v + 0.5 * h * a1) + 2 * (v + 0.5 * h * a2) + (v + h * a3))
        v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        t += h
    return math.inf


@pytest.mark.slow
def test_error_dynamics_reach_a_small_ball_in_bounded_time():
    gamma = 7 / 9  # q/p with p = 9, q = 7 (erratum E1)
    t_small = _settle_time(0.1, gamma, ball=1e-5)
    t_large = _settle_time(1.0, gamma, ball=1e-5)
    assert t_small < 15.0 and t_large < 25.0  # measured: 11.9 s and 19.2 s
    # Finite-time: shrinking the ball 100× adds little time (exponential decay would add
    # a fixed ln(100)/rate each time, see below).
    t_tiny = _settle_time(1.0, gamma, ball=1e-7)
    assert t_tiny - t_large < 0.15 * t_large


@pytest.mark.slow
def test_linear_surface_converges_only_exponentially_slower():
    gamma_linear = 1.0  # the conventional linear sliding surface
    t_terminal = _settle_time(1.0, 7 / 9, ball=1e-7)
    t_linear = _settle_time(1.0, gamma_linear, ball=1e-7, t_max=80.0)
    assert t_linear > 1.5 * t_terminal  # measured: 42.6 s against 20.6 s
    extra_linear = t_linear - _settle_time(1.0, gamma_linear, ball=1e-5, t_max=80.0)
    extra_terminal = t_terminal - _settle_time(1.0, 7 / 9, ball=1e-5)
    assert extra_linear > 5 * extra_terminal


def test_itsm_on_a_double_integrator_keeps_s_zero_and_tracks_in_finite_time():
    """q̈ = u with the exact model: u = q̈_r keeps s ≡ 0 (η = −ė(0)), and then e obeys
    eq. (33), so the error reaches a small ball in bounded time. The surface is the
    compiled one (kernels/controllers.py), on two decoupled joints."""
    dt = 1e-3
    law = ControlLaw(ItsmConfig(), dt_s=dt)
    c, state = law.constants, law.state
    q, dq = np.array([0.3, -0.1]), np.zeros(2)  # off the (constant) target
    zeros = np.zeros(2)
    law.reset(q, dq, zeros, zeros)
    s, dq_r, ddq_r = np.zeros(2), np.zeros(2), np.zeros(2)
    t_in_ball = None
    max_s = 0.0
    for k in range(20_000):
        ck.surface(c, state, zeros - q, zeros - dq, dq, zeros, s, dq_r, ddq_r)
        max_s = max(max_s, np.abs(s).max())
        u = ddq_r.copy()  # M = I, C = H = 0: the ideal equivalent control
        dq = dq + dt * u
        q = q + dt * dq
        if t_in_ball is None and np.abs(q).max() < 1e-4 and np.abs(dq).max() < 1e-4:
            t_in_ball = k * dt
    assert max_s < 1e-3  # on the surface from the start (Remark 2)
    assert t_in_ball is not None and t_in_ball < 20.0  # measured: 13.5 s
    assert np.abs(q).max() < 1e-4
