"""The checks of a session that need more than its own fields (pydantic has done those):
the device profile's limits, the exoskeleton's joint limits and the reference
trajectory's peak speed and acceleration; and the range-of-motion window they give."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rehab_app.device import current, limits_of
from rehab_app.errors import InvalidInputError, Problem
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.safety import loosening, over, required
from rehab_app.trajectory import peaks

if TYPE_CHECKING:
    from rehab_app.protocols import Session


def check_session(session: Session) -> None:
    """Checks that need the device and the trajectory (pydantic has done the rest).

    - the session's safety settings only tighten the device profile's;
    - the start posture and every range inside the device's hard joint limits;
    - peak reference speed and acceleration under the session's safety limits.
    """
    device = current()
    problems: list[Problem] = loosening(device.safety, session.safety)
    if problems:
        raise InvalidInputError(problems)
    protocol = session.protocol
    for name, joint, motion in zip(JOINT_NAMES, DEFAULT_EXOSKELETON.joints,
                                   protocol.motions(), strict=True):
        angles = {f"protocol.start_posture_deg.{name}": getattr(protocol.start_posture_deg, name)}
        if motion is not None:
            angles |= {f"protocol.{name}.range_deg[{k}]": v for k, v in enumerate(motion.range_deg)}
        problems += [
            Problem(field, value, f"must be within the {name} joint limits "
                    f"[{joint.lower_deg:g}, {joint.upper_deg:g}] deg", "joint_limits",
                    {"joint": name, "low_deg": joint.lower_deg, "high_deg": joint.upper_deg})
            for field, value in angles.items() if not joint.lower_deg <= value <= joint.upper_deg
        ]
    if problems:
        raise InvalidInputError(problems)

    safety = over(device.safety, session.safety)
    peak = peaks(protocol)
    checks = (  # (peak, limit, its field, what it is, unit, how to lower it), per joint
        (np.degrees(peak.speed_rad_s), safety.max_reference_speed_deg_s,
         "max_reference_speed_deg_s", "speed", "°/s",
         "use a longer period, a smaller range or a longer ramp"),
        (np.degrees(peak.acceleration_rad_s2), safety.max_reference_accel_deg_s2,
         "max_reference_accel_deg_s2", "acceleration", "°/s²", "use a longer period or ramp"),
    )
    for i, name in enumerate(JOINT_NAMES):
        for values, limit, field, what, unit, advice in checks:
            if values[i] > limit:  # the first limit exceeded: both have the same remedy
                problems.append(Problem(
                    f"protocol.{name}.period_s", getattr(protocol, name).period_s,
                    f"gives a peak {what} of {values[i]:.1f}{unit}; the limit "
                    f"(safety.{field}) is {limit:g}{unit}: {advice}", f"peak_{what}",
                    {"joint": name, "peak": float(values[i]), "limit": limit,
                     "unit": unit, "advice": advice}))
                break
    if problems:
        raise InvalidInputError(problems)


def soft_limits_rad(session: Session) -> tuple[np.ndarray, np.ndarray]:
    """Range-of-motion window of a session: its range and start posture ± the margin."""
    margin = required(limits_of(session).soft_limit_margin_deg, "soft_limit_margin_deg")
    protocol = session.protocol
    lower, upper = [], []
    for name, motion in zip(JOINT_NAMES, protocol.motions(), strict=True):
        angles = [getattr(protocol.start_posture_deg, name)]
        if motion is not None:
            angles += list(motion.range_deg)
        lower.append(min(angles) - margin)
        upper.append(max(angles) + margin)
    return np.radians(lower), np.radians(upper)
