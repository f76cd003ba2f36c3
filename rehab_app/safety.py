"""The safety supervisor: limits that hold whatever the controller asks, and a safe stop.

The supervisor (compiled: :mod:`rehab_app.engine.kernels.safety`) runs in the 1 kHz
loop between the controller and the plant:

- **torque**: the command is clipped to the torque limit of each joint (the URDF effort
  limit, or lower if configured); saturation sustained for ``saturation_fault_s`` is a fault;
- **range of motion**: soft limits around the protocol's range (and start posture),
  ``soft_limit_margin_deg`` outside it and never beyond the device's hard limits;
- **speed** and **acceleration** of the measured joints (acceleration as a sanity check
  of the sensors);
- **tracking error** above ``tracking_error_deg`` for longer than ``tracking_error_window_s``;
- **torque chattering**: the command's alternating part ``(u_k − 2u_{k−1} + u_{k−2})/4``
  beyond ``chattering_nm`` on a joint on more than half of the steps of a
  ``chattering_window_s`` window (weighted exponentially). It measures what hurts — the
  drives buzzing, a sampled loop going unstable while the tracking error stays small —
  in the torque's own units (a buzz at half the loop rate at its amplitude): sensor
  noise of a few tenths of a newton-metre passes however often it changes sign, a ramp
  or a smooth motion has no alternating part, and one fast response (to a push) lasts
  a few steps, not half the window;
- **a sustained buzz**: the RMS of that alternating part over ``chattering_rms_window_s``
  (weighted exponentially). Above ``chattering_rms_warning_nm`` on a joint it is a
  warning (given again once it has fallen below half of that), above
  ``chattering_rms_fault_nm`` a fault: a steady buzz a few tenths of a newton-metre
  strong — felt by the patient, wearing the drives — changes sign on every step
  but stays below ``chattering_nm``, which looks for a loop going unstable;
- **numbers**: NaN/inf in the state, the command or the adaptive estimates, and adaptive
  estimates whose norm exceeds ``estimate_norm_max`` (a diverging adaptation law);
- **loop timing** (live sessions, :mod:`rehab_app.engine.runner`): simulated time behind
  wall time beyond ``lag_warning_s`` gives a warning; for a plant that is real-time
  critical (hardware), beyond ``lag_fault_s`` a fault. A simulated patient waits for the
  simulation, so a simulated plant only warns;
- **an operator watching** (live sessions on the dashboard,
  :mod:`rehab_app.dashboard.state`): with no operator screen connected, or the operator
  screen's heartbeat silent, for ``operator_timeout_s``, the session is stopped;
- **a pause** held longer than ``max_pause_s`` (since Pause was pressed) brings the arm
  to rest and ends the session as stopped: an arm is never left raised indefinitely.

A fault, an emergency stop or a Stop hands the arm to the safe stop: decelerate to rest
within ``safe_stop.decel_s`` and hold the posture with a gravity-compensated PD, inside
the torque limits; the session then ends with the reason recorded.

The common case costs one pass of comparisons per step; the detailed checks that name
a fault run only when a bound is crossed. Faults are recorded as codes with the numbers
that explain them; :func:`fault_message` words them.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from pydantic.fields import FieldInfo

from rehab_app.engine.kernels import safety as codes
from rehab_app.errors import Problem
from rehab_app.exoskeleton import JOINT_NAMES

Gain = Annotated[float, Field(gt=0.0, le=1e4)]
T = TypeVar("T")

AT_MOST, AT_LEAST, EQUAL = "at_most", "at_least", "equal"
"""How a session may set a limit the device profile fixes: no higher, no lower, or only
to the device's own value."""


def _limit(direction: str, *, description: str = "", **bounds) -> Any:
    """A field of the safety settings: optional (``None``: the device's value), with its
    sanity bounds and the direction a session may move it."""
    return Field(None, description=description, json_schema_extra={"tighten": direction},
                 **bounds)


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class SafeStopConfig(_Frozen):
    """How the arm is brought to rest after a fault or a stop (the device's; a session may
    only make it stop sooner or hold longer)."""

    decel_s: float | None = _limit(AT_MOST, gt=0.05, le=5.0,
                                   description="Time to decelerate to rest")
    emergency_decel_s: float | None = _limit(AT_MOST, gt=0.05, le=5.0,
                                             description="Same, emergency stop")
    hold_s: float | None = _limit(AT_LEAST, ge=0.1, le=10.0,
                                  description="Hold at rest before ending")
    kp_nm_per_rad: tuple[Gain, Gain] | None = _limit(EQUAL)
    kd_nms_per_rad: tuple[Gain, Gain] | None = _limit(EQUAL)
    rest_speed_deg_s: float | None = _limit(AT_MOST, ge=0.1, le=10.0,
                                            description="At rest below this speed")
    max_duration_s: float | None = _limit(
        EQUAL, ge=1.0, le=60.0,
        description="Not at rest by then: the fault 'not brought to rest'")


class SafetyConfig(_Frozen):
    """Limits and thresholds of the supervisor (IEC 80601-2-78 sets no numbers).

    The device profile (:mod:`rehab_app.device`) sets every field; a session's ``safety``
    sets only those it tightens (each field says how: ``tighten`` in its schema), and
    every field it leaves out is the device's.

    The shipped profile's buzz limits (``chattering_rms_*``, measured on the paper's
    protocol, highest RMS over 0.5 s, shoulder / elbow): a realistic encoder (0.001°
    steps, 0.0005° noise) buzzes at 0.10 / 0.16 N·m, below the warning's 0.25 / 0.2; a
    14-bit magnetic encoder (0.022° steps, 0.01° noise) at 0.28 / 0.45 N·m, above it. The fault's 1 / 0.75 N·m is half the amplitude
    ``chattering_nm`` calls an unstable loop, held for the window.
    """

    torque_limit_nm: tuple[Gain, Gain] | None = _limit(
        AT_MOST, description="Per joint, at most the device's effort limit (the URDF's)")
    saturation_fault_s: float | None = _limit(AT_MOST, gt=0.0, le=60.0)
    soft_limit_margin_deg: float | None = _limit(AT_MOST, ge=0.0, le=45.0)
    velocity_limit_deg_s: float | None = _limit(AT_MOST, gt=0.0, le=360.0)
    acceleration_limit_deg_s2: float | None = _limit(AT_MOST, gt=0.0, le=1e6)
    tracking_error_deg: float | None = _limit(AT_MOST, gt=0.0, le=90.0)
    tracking_error_window_s: float | None = _limit(AT_MOST, gt=0.0, le=10.0)
    estimate_norm_max: float | None = _limit(AT_MOST, gt=0.0, le=1e9)
    chattering_nm: tuple[Gain, Gain] | None = _limit(
        AT_MOST, description="Per joint, the torque's alternating part that is chattering "
        "when exceeded on most steps")
    chattering_window_s: float | None = _limit(
        EQUAL, ge=0.005, le=10.0, description="Averaging time of the chattering RMS")
    chattering_rms_warning_nm: tuple[Gain, Gain] | None = _limit(
        AT_MOST, description="Per joint, the RMS of the torque's alternating part over "
        "chattering_rms_window_s that gives a warning")
    chattering_rms_fault_nm: tuple[Gain, Gain] | None = _limit(
        AT_MOST, description="Per joint, the RMS of the torque's alternating part over "
        "chattering_rms_window_s that is a fault")
    chattering_rms_window_s: float | None = _limit(
        EQUAL, ge=0.01, le=10.0, description="Window of that RMS")
    lag_warning_s: float | None = _limit(AT_MOST, gt=0.0, le=10.0)
    lag_fault_s: float | None = _limit(AT_MOST, gt=0.0, le=60.0)
    max_reference_speed_deg_s: float | None = _limit(
        AT_MOST, gt=0.0, le=360.0, description="Protocol check: peak reference speed")
    max_reference_accel_deg_s2: float | None = _limit(
        AT_MOST, gt=0.0, le=10_000.0, description="Protocol check: peak reference acceleration")
    operator_timeout_s: float | None = _limit(
        AT_MOST, ge=1.0, le=60.0,
        description="Dashboard watchdog: a live session with no operator screen connected, "
        "or whose operator screen sends no heartbeat, for this long is stopped safely")
    max_pause_s: float | None = _limit(
        AT_MOST, ge=5.0, le=600.0,
        description="A pause held longer than this brings the arm to rest and ends the "
        "session (the dashboard reminds the operator before)")
    safe_stop: SafeStopConfig = SafeStopConfig()

    def unset(self, prefix: str = "safety") -> list[str]:
        """Paths of the fields left to the device (all must be set in a device profile)."""
        out = [f"{prefix}.{name}" for name in type(self).model_fields
               if name != "safe_stop" and getattr(self, name) is None]
        return out + [f"{prefix}.safe_stop.{name}" for name in SafeStopConfig.model_fields
                      if getattr(self.safe_stop, name) is None]


def required(value: T | None, name: str) -> T:
    """The effective limit ``name`` (``safety.``-relative), which is set: the device
    profile sets every field (:func:`rehab_app.device.parse`), and
    :func:`rehab_app.device.limits_of` puts the session's on top of them."""
    if value is None:
        raise ValueError(f"safety.{name} is not set: the effective limits come from a device "
                         "profile, which sets every field")
    return value


def _direction(name: str, info: FieldInfo) -> str:
    """How a session may set the field (``tighten`` in its schema, from :func:`_limit`)."""
    extra = info.json_schema_extra
    direction = extra.get("tighten") if isinstance(extra, dict) else None
    if not isinstance(direction, str) or direction not in (AT_MOST, AT_LEAST, EQUAL):
        raise ValueError(f"safety field {name} declares no 'tighten' direction")
    return direction


def over(device: SafetyConfig, session: SafetyConfig) -> SafetyConfig:
    """The device's settings with the session's (tighter) values on top."""
    stop = device.safe_stop.model_copy(update={
        k: v for k, v in session.safe_stop.model_dump().items() if v is not None})
    values = {k: v for k, v in session.model_dump(exclude={"safe_stop"}).items()
              if v is not None}
    return device.model_copy(update={**values, "safe_stop": stop})


def loosening(device: SafetyConfig, session: SafetyConfig) -> list[Problem]:
    """Every value of ``session`` that loosens ``device`` (each naming the field, the value
    and the device's bound)."""
    problems: list[Problem] = []
    pairs: list[tuple[str, type[_Frozen], _Frozen, _Frozen]] = [
        ("safety", SafetyConfig, device, session),
        ("safety.safe_stop", SafeStopConfig, device.safe_stop, session.safe_stop)]
    for prefix, model, limits, wanted in pairs:
        for name, info in model.model_fields.items():
            if name == "safe_stop":
                continue
            value, bound = getattr(wanted, name), getattr(limits, name)
            if value is None or bound is None:
                continue
            direction = _direction(name, info)
            a, b = np.atleast_1d(np.asarray(value, float)), np.atleast_1d(np.asarray(bound, float))
            loose = {AT_MOST: (a > b).any(), AT_LEAST: (a < b).any(),
                     EQUAL: not np.array_equal(a, b)}[direction]
            if loose:
                shown = list(bound) if isinstance(bound, tuple) else bound
                rule = {AT_MOST: "at most", AT_LEAST: "at least", EQUAL: "exactly"}[direction]
                problems.append(Problem(
                    f"{prefix}.{name}", list(value) if isinstance(value, tuple) else value,
                    f"must be {rule} the device's {shown!r} (a session may only tighten the "
                    "device's limits; change the device profile to change them)",
                    "loosens_device", {"rule": rule, "bound": shown}))
    return problems


def torque_limits(config: SafetyConfig, effort_nm: np.ndarray) -> np.ndarray:
    """The supervisor's torque limit per joint: the session's, never above the device's
    effort limit (the URDF's)."""
    if config.torque_limit_nm is None:
        return np.array(effort_nm, dtype=float)
    return np.minimum(np.asarray(config.torque_limit_nm, dtype=float), effort_nm)


URGENT_FAULTS = frozenset({codes.NONFINITE_STATE, codes.RANGE_OF_MOTION, codes.SPEED,
                           codes.ACCELERATION, codes.NOT_AT_REST, codes.SIMULATION_UNSTABLE,
                           codes.REST_NOT_CONFIRMED})
"""Faults that get the emergency deceleration: the arm is already where or how it must
not be."""


def buzz_warning(joint: int, rms_nm: float, config: SafetyConfig) -> str:
    """The warning of a sustained buzz on ``joint`` (its RMS so far, N·m)."""
    return (f"torque buzz on {JOINT_NAMES[joint]}: the command's alternating part at "
            f"{rms_nm:.2f} N·m RMS over {config.chattering_rms_window_s:g} s (warning above "
            f"{required(config.chattering_rms_warning_nm, 'chattering_rms_warning_nm')[joint]:g}"
            " N·m RMS)")


def fault_message(fault: np.void, config: SafetyConfig, dt_s: float) -> str:
    """The reason of a supervisor fault, in words with its numbers (degrees, N·m, s).

    Args:
        fault: A :data:`rehab_app.engine.kernels.safety.FAULT` record.
        config: The session's safety limits (for the configured values).
        dt_s: The loop step (window lengths are counted in steps).
    """
    code = int(fault["code"])
    joint = JOINT_NAMES[int(fault["joint"])] if fault["joint"] >= 0 else ""
    value, limit, count = float(fault["value"]), float(fault["limit"]), int(fault["count"])
    deg = math.degrees
    if code == codes.NONFINITE_STATE:
        return "non-finite value in the joint state (NaN or inf)"
    if code == codes.NONFINITE_TORQUE:
        return "non-finite commanded torque from the controller"
    if code == codes.NONFINITE_ESTIMATES:
        return "non-finite adaptive estimates (NaN or inf)"
    if code == codes.ESTIMATE_BOUND:
        return (f"adaptive estimates norm {value:.0f} exceeds the bound {limit:g} "
                "(adaptation diverging)")
    if code == codes.RANGE_OF_MOTION:
        side = "above" if value > limit else "below"
        return (f"range of motion: {joint} at {deg(value):.1f}° is {side} the soft limit "
                f"{deg(limit):.1f}°")
    if code == codes.SPEED:
        return f"{joint} speed {deg(value):.1f}°/s exceeds the limit {deg(limit):.1f}°/s"
    if code == codes.ACCELERATION:
        return (f"{joint} acceleration {deg(value):.0f}°/s² exceeds the sanity bound "
                f"{config.acceleration_limit_deg_s2:.0f}°/s² (sensor fault?)")
    if code == codes.TRACKING_ERROR:
        return (f"tracking error {deg(value):.1f}° on {joint} for {count * dt_s:.2f} s "
                f"(limit {config.tracking_error_deg:g}° for {config.tracking_error_window_s:g} s)")
    if code == codes.CHATTERING:
        return (f"torque chattering on {joint}: the command alternated by more than "
                f"{limit:g} N·m on {value:.0%} of the last {config.chattering_window_s:g} s")
    if code == codes.CHATTERING_RMS:
        return (f"torque chattering on {joint}: the command's alternating part reached "
                f"{value:.3g} N·m RMS over the last {config.chattering_rms_window_s:g} s "
                f"(limit {limit:g} N·m RMS)")
    if code == codes.SATURATION:
        return f"torque saturated on {joint} (|u| ≥ {limit:.1f} N·m) for {count * dt_s:.2f} s"
    if code == codes.NOT_AT_REST:
        return (f"not brought to rest: {joint} still at {deg(value):.1f}°/s after the safe "
                f"stop's {config.safe_stop.max_duration_s:g} s (at rest below {deg(limit):g}°/s)")
    if code == codes.REST_NOT_CONFIRMED:
        return (f"not brought to rest: the simulated {joint} still moves at "
                f"{deg(value):.1f}°/s while its sensors read it at rest (below "
                f"{deg(limit):g}°/s): the sensors cannot be trusted")
    if code == codes.PAUSE_TOO_LONG:
        return (f"paused longer than the {limit:g} s allowed: the arm was brought to rest "
                "and the session ended")
    if code == codes.SIMULATION_UNSTABLE:
        return (f"simulation unstable: the {joint} diverged ({value:.3g} rad/s); the patient "
                "or plant parameters are beyond what the step can integrate")
    raise ValueError(f"not a supervisor fault: code {code}")
