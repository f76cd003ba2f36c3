"""The velocity estimators (kernels/plant.py) on known signals, and what they change in
closed loop with real encoders.

The estimators are fed quantized, noisy angles of signals whose true speed is known; the
closed-loop tests run the paper's protocol with the realistic encoder (0.001° steps,
0.0005° noise) and a coarse one (0.01°).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rehab_app.engine.jit import records
from rehab_app.engine.kernels import plant as pk
from rehab_app.engine.model import kalman_gain
from rehab_app.engine.runner import Status, run_session
from rehab_app.plant import Encoder, PlantOptions

DT = 0.001
REALISTIC = Encoder(resolution_deg=0.001, noise_std_deg=0.0005)
COARSE = Encoder(resolution_deg=0.01)


def _estimate(method: int, y: np.ndarray, variance: float, a_u: np.ndarray | None = None,
              lipschitz: float = 1000.0, jerk_density: float = 10.0) -> np.ndarray:
    """Run one joint's estimator over the readings ``y``; the speed after each."""
    p = records(np.zeros(1, pk.PLANT))[0]
    p["velocity_estimator"] = method
    p["levant_l"] = lipschitz
    p["levant_l13"] = lipschitz ** (1.0 / 3.0)
    p["levant_l23"] = lipschitz ** (2.0 / 3.0)
    p["model_input"] = a_u is not None
    rc = 1.0 / (2.0 * math.pi * 50.0)
    p["velocity_alpha"] = DT / (rc + DT)
    p["kalman_gain"] = kalman_gain(DT, jerk_density, variance)
    z = np.zeros(pk.ESTIMATOR_STATE)
    pk.reset_estimator(z, 0, float(y[0]))
    out = np.empty(len(y))
    for k in range(len(y)):
        out[k] = pk._estimate_velocity(p, z, 0, float(y[k]), 0.0 if a_u is None else a_u[k],
                                       DT)
    return out


def _read(q: np.ndarray, encoder: Encoder, seed: int = 0) -> np.ndarray:
    step, noise = math.radians(encoder.resolution_deg), math.radians(encoder.noise_std_deg)
    y = np.round(q / step) * step if step > 0 else q.copy()
    return y + noise * np.random.default_rng(seed).standard_normal(len(q))


def _rms_deg_s(v: np.ndarray, true: np.ndarray, skip: int = 500) -> float:
    return float(np.degrees(np.sqrt(np.mean((v[skip:] - true[skip:]) ** 2))))


def test_the_kalman_gain_is_the_fixed_point_of_the_riccati_recursion():
    """The steady-state gain from :func:`kalman_gain`, checked by running the covariance
    recursion (Joseph form) with that fixed gain to its own steady state: the optimal gain
    of that covariance is the same gain."""
    variance, q = REALISTIC.variance_rad2, 10.0
    K = kalman_gain(DT, q, variance)
    F = np.array([[1.0, DT, 0.5 * DT**2], [0.0, 1.0, DT], [0.0, 0.0, 1.0]])
    Q = q * np.array([[DT**5 / 20, DT**4 / 8, DT**3 / 6], [DT**4 / 8, DT**3 / 3, DT**2 / 2],
                      [DT**3 / 6, DT**2 / 2, DT]])
    H = np.array([[1.0, 0.0, 0.0]])
    A = np.eye(3) - np.outer(K, H)
    P = np.eye(3)
    for _ in range(20000):
        predicted = F @ P @ F.T + Q
        P = A @ predicted @ A.T + variance * np.outer(K, K)
    predicted = F @ P @ F.T + Q
    optimal = predicted[:, 0] / (predicted[0, 0] + variance)
    np.testing.assert_allclose(K, optimal, rtol=1e-6)
    assert 0.0 < K[0] < 1.0 and K[1] > 0.0 and K[2] > 0.0
    # More measurement noise, less trust in each reading.
    assert kalman_gain(DT, q, COARSE.variance_rad2)[0] < K[0]


def test_the_kalman_filter_follows_a_constant_acceleration_exactly():
    """Its model: noise-free readings of q = a·t²/2 give q̇ = a·t once it has converged."""
    t = np.arange(0.0, 2.0, DT)
    a = 1.5
    v = _estimate(pk.KALMAN, 0.5 * a * t**2, variance=1e-12)
    np.testing.assert_allclose(v[1000:], a * t[1000:], atol=1e-9)


@pytest.mark.parametrize("encoder", [REALISTIC, COARSE], ids=["realistic", "coarse"])
@pytest.mark.parametrize("omega", [0.63, 6.3])  # the protocols' 0.1 Hz, and 1 Hz
def test_the_kalman_filter_halves_the_speed_error_of_the_drive_low_pass(encoder, omega):
    """On a sinusoid read by the encoder: noise and lag together (the low-pass at 50 Hz
    has both: noise from differentiating, lag from filtering)."""
    t = np.arange(0.0, 5.0, DT)
    q, dq = 0.5 * np.sin(omega * t), 0.5 * omega * np.cos(omega * t)
    y = _read(q, encoder)
    kalman = _rms_deg_s(_estimate(pk.KALMAN, y, encoder.variance_rad2), dq)
    low_pass = _rms_deg_s(_estimate(pk.LOW_PASS, y, encoder.variance_rad2), dq)
    assert kalman < 0.5 * low_pass, (kalman, low_pass)
    assert kalman < 1.0  # °/s


def test_levants_differentiator_is_exact_only_within_its_lipschitz_bound():
    """Levant's differentiator assumes |q⃛| ≤ L: 0.5·sin(0.63 t) (|q⃛| = 0.13 rad/s³) is
    followed with L = 10; 0.5·sin(6.3 t) (|q⃛| = 125) is not — and is with L = 1000, the
    default."""
    t = np.arange(0.0, 5.0, DT)
    variance = REALISTIC.variance_rad2
    for omega, lipschitz, ok in ((0.63, 10.0, True), (6.3, 10.0, False), (6.3, 1000.0, True)):
        q, dq = 0.5 * np.sin(omega * t), 0.5 * omega * np.cos(omega * t)
        error = _rms_deg_s(_estimate(pk.LEVANT, _read(q, REALISTIC), variance,
                                     lipschitz=lipschitz), dq)
        assert (error < 2.0) == ok, (omega, lipschitz, error)


def test_the_applied_torque_removes_the_lag_after_an_acceleration_step():
    """A torque step changes the acceleration at once; given ``M̄⁻¹u`` (here exact), the
    Kalman filter's prediction follows it instead of catching up."""
    t = np.arange(0.0, 1.0, DT)
    acc = np.where(t >= 0.5, 20.0, 0.0)  # rad/s²
    dq = np.cumsum(acc) * DT
    q = np.cumsum(dq) * DT
    y = _read(q, REALISTIC)
    window = (t >= 0.5) & (t < 0.6)
    with_input = _estimate(pk.KALMAN, y, REALISTIC.variance_rad2, a_u=acc)
    without = _estimate(pk.KALMAN, y, REALISTIC.variance_rad2)
    err_with = np.degrees(np.abs(with_input - dq)[window]).max()
    err_without = np.degrees(np.abs(without - dq)[window]).max()
    assert err_with < 0.25 * err_without, (err_with, err_without)


def test_every_estimator_reads_the_true_state_with_ideal_sensors(paper_session):
    base = paper_session.with_changes(duration_s=3.0)
    results = [run_session(base.with_changes(plant=PlantOptions(
        encoder=Encoder(velocity_estimator=name))), runs_dir=None).samples["q_elbow"]
        for name in ("kalman", "levant", "low-pass")]
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[0], results[2])


def _run(session, encoder: Encoder, duration_s: float | None = None):
    changes = {"plant": PlantOptions(encoder=encoder)}
    if duration_s is not None:
        changes["duration_s"] = duration_s
    return run_session(session.with_changes(**changes), runs_dir=None, keep_samples=False)


def test_robust_aitsmc_tracks_with_the_realistic_encoder(paper_session):
    """The paper's protocol, default gains, 0.001° steps and 0.0005° noise: no fault,
    steady-state RMSE well inside 0.05° / 0.02° (measured 0.0009° / 0.0005°), the drives'
    buzz a small fraction of the 2 / 1.5 N·m chattering limits."""
    result = _run(paper_session, REALISTIC)
    m = result.metrics
    assert result.status == Status.COMPLETED, result.reason
    assert m.rmse_steady_deg[0] <= 0.01 and m.rmse_steady_deg[1] <= 0.005, m
    assert max(m.chattering_rms_nm) < 0.3


def test_robust_aitsmc_completes_with_a_coarse_encoder(paper_session):
    """0.01° steps: no fault (the first version stopped every setting for chattering)."""
    result = _run(paper_session, COARSE)
    assert result.status == Status.COMPLETED, result.reason
    assert max(result.metrics.rmse_steady_deg) <= 0.02
    assert max(result.metrics.chattering_rms_nm) < 0.5


def test_the_kalman_filter_buzzes_less_than_the_drive_low_pass_in_closed_loop(paper_session):
    """Same controller and encoder; only the speed estimate differs."""
    low_pass = REALISTIC.model_copy(update={"velocity_estimator": "low-pass"})
    kalman = _run(paper_session, REALISTIC, duration_s=15.0)
    drive = _run(paper_session, low_pass, duration_s=15.0)
    assert kalman.ran_as_planned, kalman.reason
    for joint in range(2):
        assert (kalman.metrics.chattering_rms_nm[joint]
                < 0.7 * drive.metrics.chattering_rms_nm[joint])
