"""The constants of an arm for the kernels, built from its session (pydantic) and arm.

:func:`arm_record` fills one :data:`rehab_app.engine.kernels.batch.ARM` record: the
protocol's reference, the device's limits and sensors, the patient, the external
torques, the controller with its gains and nominal model, the supervisor's limits and
the safe stop. Units become SI and radians here; derived values the kernels need every
step (``Γ·dt``, the soft range's centre) are computed once here.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin

from rehab_app.arm import Arm
from rehab_app.controllers import AitsmcGains, ControllerBase, Gains, gains_of
from rehab_app.controllers.base import per_joint
from rehab_app.controllers.nominal import nominal_model
from rehab_app.device import limits_of
from rehab_app.engine.kernels import human as hk
from rehab_app.engine.kernels import plant as pk
from rehab_app.engine.kernels.batch import ARM
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import (
    ANATOMICAL_ROM_DEG,
    CONDITION_KINDS,
    ExternalTorque,
    Pulse,
    Resisting,
    Rigid,
    Spastic,
)
from rehab_app.protocols import Session
from rehab_app.safety import required, torque_limits
from rehab_app.session_checks import soft_limits_rad
from rehab_app.trajectory import reference_record

_ESTIMATOR = {"low-pass": pk.LOW_PASS, "kalman": pk.KALMAN, "levant": pk.LEVANT}

SAFE_STOP_MISMATCH = 0.2
"""Mass error of the safe stop's gravity model: it must hold any patient."""


@functools.lru_cache(maxsize=64)
def kalman_gain(dt: float, jerk_density: float, variance: float) -> np.ndarray:
    """Steady-state Kalman gain ``K`` (shape ``(3,)``) of the constant-acceleration model
    of a joint sampled at ``dt``: state ``[q, q̇, q̈]``, white jerk of spectral density
    ``jerk_density`` (its exact discretization), angle readings of ``variance``.

    The gain is the fixed point of the Riccati recursion of the filter's covariance
    (iterated from a large prior until it no longer changes)."""
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = jerk_density * np.array([
        [dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
        [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
        [dt**3 / 6.0, dt**2 / 2.0, dt],
    ])
    P = np.diag([1.0, 1e2, 1e4])
    gain = np.zeros(3)
    for _ in range(1_000_000):
        predicted = F @ P @ F.T + Q
        new_gain = predicted[:, 0] / (predicted[0, 0] + variance)
        P = predicted - np.outer(new_gain, predicted[0, :])
        P = 0.5 * (P + P.T)
        if np.allclose(new_gain, gain, rtol=1e-12, atol=0.0):
            new_gain.setflags(write=False)  # cached: shared by every caller
            return new_gain
        gain = new_gain
    raise ArithmeticError("the Kalman filter's covariance did not converge")


def two_link(model: pin.Model, rec: np.void) -> None:
    """Fill a :data:`rehab_app.engine.kernels.dynamics.TWO_LINK` record from a 2-joint
    Pinocchio model (bodies as Pinocchio merged them, armature, gravity, damping)."""
    for j in (1, 2):
        if not np.allclose(np.asarray(model.jointPlacements[j].rotation), np.eye(3)):
            raise ValueError(f"joint {model.names[j]} has a rotated placement; "
                             "the closed-form arm assumes aligned joint frames")
    b1, b2 = model.inertias[1], model.inertias[2]
    m1, m2 = float(b1.mass), float(b2.mass)
    c1x, c1z = float(b1.lever[0]), float(b1.lever[2])
    c2x, c2z = float(b2.lever[0]), float(b2.lever[2])
    i1 = float(np.asarray(b1.inertia)[1, 1])  # the joints rotate about −y: I_yy
    i2 = float(np.asarray(b2.inertia)[1, 1])
    elbow = np.asarray(model.jointPlacements[2].translation)
    lx, lz = float(elbow[0]), float(elbow[2])
    j1, j2 = float(model.armature[0]), float(model.armature[1])
    g = -float(np.asarray(model.gravity.linear)[2])
    c1sq, c2sq, lsq = c1x * c1x + c1z * c1z, c2x * c2x + c2z * c2z, lx * lx + lz * lz
    rec["m11"] = j1 + i1 + i2 + m1 * c1sq + m2 * (lsq + c2sq)
    rec["m12"] = i2 + m2 * c2sq
    rec["m22"] = j2 + i2 + m2 * c2sq
    rec["m2"] = m2
    rec["a"] = lx * c2x + lz * c2z
    rec["b"] = lz * c2x - lx * c2z
    rec["g1x"] = g * (m1 * c1x + m2 * lx)
    rec["g1z"] = g * (m1 * c1z + m2 * lz)
    rec["g2x"] = g * m2 * c2x
    rec["g2z"] = g * m2 * c2z
    rec["viscous"] = np.asarray(model.damping, dtype=float)


def controller_gains(rec: np.void, controller: ControllerBase, gains: Gains,
                     dt_s: float) -> None:
    """Fill a :data:`~rehab_app.engine.kernels.controllers.CONTROLLER` record with
    ``gains`` for ``controller``'s law (also used for live gain changes: the controller's
    state is elsewhere): the law's code, then what the gains write."""
    expected = gains_of(controller)
    if not isinstance(gains, expected):
        raise TypeError(f"not the gains of controller {controller.name}: {gains!r}")
    rec["kind"] = controller.law
    rec["dt_s"] = dt_s
    gains.write_record(rec, dt_s)


def _human(rec: np.void, condition) -> None:
    p = condition.passive
    rec["kind"] = CONDITION_KINDS.index(condition.kind)
    rec["stiffness"] = p.stiffness_nm_per_rad.array()
    rec["damping"] = p.damping_nms_per_rad.array()
    rec["rest"] = np.radians(p.rest_angle_deg.array())
    rec["end_torque"] = p.end_range_torque_nm.array()
    rec["end_rate"] = p.end_range_rate_per_rad.array()
    rec["anatomical_lower"] = np.radians([ANATOMICAL_ROM_DEG[j][0] for j in JOINT_NAMES])
    rec["anatomical_upper"] = np.radians([ANATOMICAL_ROM_DEG[j][1] for j in JOINT_NAMES])
    if isinstance(condition, Spastic):
        rec["reflex_gain"] = condition.severity * condition.gain_nms_per_rad.array()
        rec["reflex_threshold"] = np.radians(condition.threshold_deg_s.array())
        rec["resists_flexion"] = condition.resists in ("flexion", "both")
        rec["resists_extension"] = condition.resists in ("extension", "both")
    elif isinstance(condition, Rigid):
        rec["rigidity"] = condition.severity * condition.resistance_nm.array()
        rec["rigidity_speed"] = math.radians(condition.smoothing_deg_s)
    elif isinstance(condition, Resisting):
        rec["burst_peak"] = condition.severity * condition.peak_torque_nm.array()


def _external(rec: np.void, items: tuple[ExternalTorque, ...]) -> None:
    if len(items) > hk.MAX_EXTERNAL:
        raise ValueError(f"at most {hk.MAX_EXTERNAL} external torques, got {len(items)}")
    rec["count"] = len(items)
    for k, item in enumerate(items):
        rec["start"][k] = item.start_s
        rec["end"][k] = item.start_s + item.duration_s if isinstance(item, Pulse) else math.inf
        rec["torque"][k] = [float(x) for x in item.torque_nm]


def _supervisor(rec: np.void, session: Session, arm: Arm) -> None:
    config, limits, dt = limits_of(session), arm.limits, session.plant.dt_s
    torque = torque_limits(config, limits.effort_nm)
    soft_lower, soft_upper = soft_limits_rad(session)
    lower = np.maximum(soft_lower, limits.lower_rad)
    upper = np.minimum(soft_upper, limits.upper_rad)
    rec["torque_limit"] = torque
    rec["soft_lower"] = lower
    rec["soft_upper"] = upper
    rec["soft_centre"] = 0.5 * (lower + upper)
    rec["soft_half_width"] = 0.5 * (upper - lower)
    velocity_deg_s = required(config.velocity_limit_deg_s, "velocity_limit_deg_s")
    rec["velocity_limit"] = np.minimum(np.full(len(JOINT_NAMES), math.radians(velocity_deg_s)),
                                       limits.velocity_rad_s)
    rec["acceleration_limit"] = math.radians(
        required(config.acceleration_limit_deg_s2, "acceleration_limit_deg_s2"))
    rec["error_limit"] = math.radians(required(config.tracking_error_deg, "tracking_error_deg"))
    rec["saturation_steps"] = round(
        required(config.saturation_fault_s, "saturation_fault_s") / dt)
    rec["error_steps"] = round(
        required(config.tracking_error_window_s, "tracking_error_window_s") / dt)
    rec["chattering_avg"] = min(
        1.0, dt / required(config.chattering_window_s, "chattering_window_s"))
    rec["chattering_limit"] = np.asarray(required(config.chattering_nm, "chattering_nm"),
                                         dtype=float)
    rec["buzz_avg"] = min(
        1.0, dt / required(config.chattering_rms_window_s, "chattering_rms_window_s"))
    rec["buzz_warning"] = np.asarray(
        required(config.chattering_rms_warning_nm, "chattering_rms_warning_nm"), dtype=float)
    rec["buzz_fault"] = np.asarray(
        required(config.chattering_rms_fault_nm, "chattering_rms_fault_nm"), dtype=float)
    rec["estimate_norm_max"] = required(config.estimate_norm_max, "estimate_norm_max")
    rec["max_pause_s"] = required(config.max_pause_s, "max_pause_s")


def _safe_stop(rec: np.void, session: Session, arm: Arm) -> None:
    config = limits_of(session).safe_stop
    rec["decel_s"] = required(config.decel_s, "safe_stop.decel_s")
    rec["emergency_decel_s"] = required(config.emergency_decel_s, "safe_stop.emergency_decel_s")
    rec["hold_s"] = required(config.hold_s, "safe_stop.hold_s")
    rec["kp"] = np.asarray(required(config.kp_nm_per_rad, "safe_stop.kp_nm_per_rad"), dtype=float)
    rec["kd"] = np.asarray(required(config.kd_nms_per_rad, "safe_stop.kd_nms_per_rad"), dtype=float)
    rec["rest_speed"] = math.radians(
        required(config.rest_speed_deg_s, "safe_stop.rest_speed_deg_s"))
    rec["max_duration_s"] = required(config.max_duration_s, "safe_stop.max_duration_s")
    two_link(nominal_model(arm, SAFE_STOP_MISMATCH, seed=session.seed), rec["nominal"])


def smallest_motor_inertia(gains, arm: Arm) -> float:
    """``m_min`` of the robust AITSMC's layer: the smallest reflected motor inertia, which
    must be positive for that law (it lower-bounds ``λ_min(M)``)."""
    m_min = float(min(arm.model.armature))
    if isinstance(gains, AitsmcGains) and gains.adaptation == "robust" and not m_min > 0.0:
        raise ValueError(
            f"the robust AITSMC sizes its boundary layer from the smallest reflected motor "
            f"inertia, which is {m_min:g} kg·m² on this device: give every drive its "
            "reflected inertia (ExoJoint.reflected_inertia_kgm2 > 0), or use aitsmc-paper")
    return m_min


def first_cycle_s(session: Session) -> float:
    """Length of the longest joint's cycle: steady-state metrics start after it."""
    return max((m.cycle_s for m in session.protocol.motions() if m is not None), default=0.0)


def arm_record(session: Session, arm: Arm) -> np.ndarray:
    """The constants of ``session`` on ``arm`` (a record array of one :data:`ARM`)."""
    dt = session.plant.dt_s
    rec = np.zeros(1, ARM)
    r = rec[0]
    r["dt_s"] = dt
    r["duration_s"] = session.run_duration_s
    r["protocol_s"] = session.protocol.duration_s
    r["steady_after_s"] = first_cycle_s(session)
    r["reference"] = reference_record(session.protocol)[0]
    plant, encoder, limits = r["plant"], session.plant.encoder, arm.limits
    plant["effort"] = limits.effort_nm
    plant["lower"] = limits.lower_rad
    plant["upper"] = limits.upper_rad
    plant["ideal_sensors"] = encoder.ideal
    plant["resolution"] = math.radians(encoder.resolution_deg)
    plant["noise"] = math.radians(encoder.noise_std_deg)
    rc = 1.0 / (2.0 * math.pi * encoder.velocity_cutoff_hz)
    plant["velocity_alpha"] = dt / (rc + dt)
    plant["velocity_estimator"] = _ESTIMATOR[encoder.velocity_estimator]
    if encoder.velocity_estimator == "kalman" and not encoder.ideal:
        plant["kalman_gain"] = kalman_gain(dt, encoder.kalman_jerk_density,
                                           encoder.variance_rad2)
    plant["levant_l"] = encoder.levant_lipschitz_rad_s3
    plant["levant_l13"] = encoder.levant_lipschitz_rad_s3 ** (1.0 / 3.0)
    plant["levant_l23"] = encoder.levant_lipschitz_rad_s3 ** (2.0 / 3.0)
    plant["model_input"] = encoder.model_input
    plant["sensor_delay"] = session.plant.sensor_delay_steps
    plant["actuator_delay"] = session.plant.actuator_delay_steps
    _human(r["human"], session.condition)
    _external(r["external"], session.plant.external)
    config = session.controller
    controller_gains(r["controller"], config, config.gains, dt)
    r["controller"]["m_min"] = smallest_motor_inertia(config.gains, arm)
    two_link(nominal_model(arm, config.mismatch, seed=session.seed), r["nominal"])
    _supervisor(r["supervisor"], session, arm)
    r["controller"]["u_max"] = r["supervisor"]["torque_limit"]  # what it will be given
    _safe_stop(r["safe_stop"], session, arm)
    return rec
