"""The checks of a session that need more than its own fields (pydantic has done those):
the device profile's limits, the exoskeleton's joint limits and the reference
trajectory's peak speed and acceleration; and the range-of-motion window they give."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rehab_app.device import current, limits_of
from rehab_app.errors import InvalidInputError, Problem
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.safety import loosening, over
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
    limits = DEFAULT_EXOSKELETON.joints
    protocol = session.protocol
    posture = protocol.start_posture_deg
    for name, joint in zip(JOINT_NAMES, limits, strict=True):
        value = getattr(posture, name)
        if not joint.lower_deg <= value <= joint.upper_deg:
            problems.append(
                Problem(
                    f"protocol.start_posture_deg.{name}", value,
                    f"must be within the {name} joint limits [{joint.lower_deg:g}, "
                    f"{joint.upper_deg:g}] deg",
                )
            )
    for name, joint, motion in zip(JOINT_NAMES, limits, protocol.motions(), strict=True):
        if motion is None:
            continue
        for k, value in enumerate(motion.range_deg):
            if not joint.lower_deg <= value <= joint.upper_deg:
                problems.append(
                    Problem(
                        f"protocol.{name}.range_deg[{k}]", value,
                        f"must be within the {name} joint limits [{joint.lower_deg:g}, "
                        f"{joint.upper_deg:g}] deg",
                    )
                )
    if problems:
        raise InvalidInputError(problems)

    safety = over(device.safety, session.safety)
    peak = peaks(protocol)
    peak_speed = np.degrees(peak.speed_rad_s)
    peak_accel = np.degrees(peak.acceleration_rad_s2)
    for i, name in enumerate(JOINT_NAMES):
        if peak_speed[i] > safety.max_reference_speed_deg_s:
            problems.append(
                Problem(
                    f"protocol.{name}.period_s", getattr(protocol, name).period_s,
                    f"gives a peak speed of {peak_speed[i]:.1f}°/s; the limit "
                    f"(safety.max_reference_speed_deg_s) is "
                    f"{safety.max_reference_speed_deg_s:g}°/s: use a longer period, a "
                    "smaller range or a longer ramp",
                )
            )
        elif peak_accel[i] > safety.max_reference_accel_deg_s2:
            problems.append(
                Problem(
                    f"protocol.{name}.period_s", getattr(protocol, name).period_s,
                    f"gives a peak acceleration of {peak_accel[i]:.1f}°/s²; the limit "
                    f"(safety.max_reference_accel_deg_s2) is "
                    f"{safety.max_reference_accel_deg_s2:g}°/s²: use a longer period or ramp",
                )
            )
    if problems:
        raise InvalidInputError(problems)


def soft_limits_rad(session: Session) -> tuple[np.ndarray, np.ndarray]:
    """Range-of-motion window of a session: its range and start posture ± the margin."""
    margin = limits_of(session).soft_limit_margin_deg
    protocol = session.protocol
    lower, upper = [], []
    for name, motion in zip(JOINT_NAMES, protocol.motions(), strict=True):
        angles = [getattr(protocol.start_posture_deg, name)]
        if motion is not None:
            angles += list(motion.range_deg)
        lower.append(min(angles) - margin)
        upper.append(max(angles) + margin)
    return np.radians(lower), np.radians(upper)
