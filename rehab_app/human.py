"""Torques on the arm that do not come from the robot: the patient (``τ_hum``) and the
outside world (``τ_ext``), eq. (1).

A *condition* describes the patient:

``relaxed``
    Passive joint tissue only: a weak linear stiffness about a rest angle, viscous
    damping, and a stiff end of range that grows exponentially past the anatomical
    range of motion (double-exponential passive moment, as in Riener & Edrich 1999).
``spastic``
    Relaxed plus a velocity-dependent resistance to stretch above a threshold speed
    (Lance's definition of spasticity), by default against elbow extension.
``rigid``
    Relaxed with higher tone plus a velocity-independent resistance to motion in both
    directions ("lead-pipe" rigidity).
``resisting``
    Relaxed plus voluntary resistance bursts: at random (seeded) times the patient
    pushes against the motion for about a second.

Numbers are illustrative values of the right order of magnitude, not patient data;
``severity`` scales the pathological part. External torques (``pulse``, ``constant``)
model bumps, a therapist's hand, or inject faults in tests.

The models are compiled kernels (:mod:`rehab_app.engine.kernels.human`), evaluated once
per control step (zero-order hold, like ``u``): their bandwidth is far below the 1 kHz
loop rate. These pydantic models are their configuration.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.validation import refusal

# Anatomical range of motion (AAOS normal active ROM): shoulder extension 60° to
# flexion 180°, elbow 0° to 150° flexion.
ANATOMICAL_ROM_DEG: dict[str, tuple[float, float]] = {
    "shoulder": (-60.0, 180.0),
    "elbow": (0.0, 150.0),
}


TorqueNm = Annotated[float, Field(ge=-500.0, le=500.0)]


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


# Bounds of the patient's parameters. Beyond being plausible, they keep the simulation
# finite: the stiffest and most damped patient (severity included) stays well inside what
# RK4 integrates at the longest step (5 ms) on the lightest joint (the 0.2 kg·m² reflected
# inertia): damping b·dt/m ≤ (20 + 3·20)·0.005/0.2 = 2 < 2.78, stiffness k·dt²/m ≤ 0.025.
MAX_STIFFNESS_NM_PER_RAD = 200.0
MAX_DAMPING_NMS_PER_RAD = 20.0
MAX_TORQUE_NM = 20.0
MAX_END_RANGE_RATE_PER_RAD = 50.0
MAX_REFLEX_THRESHOLD_DEG_S = 360.0


class PerJoint(_Frozen):
    """One non-negative number per joint (subclasses bound it)."""

    shoulder: float = Field(ge=0.0, le=1e4)
    elbow: float = Field(ge=0.0, le=1e4)

    def array(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in JOINT_NAMES])


class Stiffness(PerJoint):
    """N·m/rad per joint."""

    shoulder: float = Field(ge=0.0, le=MAX_STIFFNESS_NM_PER_RAD)
    elbow: float = Field(ge=0.0, le=MAX_STIFFNESS_NM_PER_RAD)


class Damping(PerJoint):
    """N·m·s/rad per joint."""

    shoulder: float = Field(ge=0.0, le=MAX_DAMPING_NMS_PER_RAD)
    elbow: float = Field(ge=0.0, le=MAX_DAMPING_NMS_PER_RAD)


class Torque(PerJoint):
    """N·m per joint."""

    shoulder: float = Field(ge=0.0, le=MAX_TORQUE_NM)
    elbow: float = Field(ge=0.0, le=MAX_TORQUE_NM)


class Rate(PerJoint):
    """1/rad per joint."""

    shoulder: float = Field(ge=0.0, le=MAX_END_RANGE_RATE_PER_RAD)
    elbow: float = Field(ge=0.0, le=MAX_END_RANGE_RATE_PER_RAD)


class Speed(PerJoint):
    """°/s per joint."""

    shoulder: float = Field(ge=0.0, le=MAX_REFLEX_THRESHOLD_DEG_S)
    elbow: float = Field(ge=0.0, le=MAX_REFLEX_THRESHOLD_DEG_S)


class RestAngle(PerJoint):
    """Degrees per joint, inside the anatomical range of motion."""

    shoulder: float = Field(ge=ANATOMICAL_ROM_DEG["shoulder"][0],
                            le=ANATOMICAL_ROM_DEG["shoulder"][1])
    elbow: float = Field(ge=ANATOMICAL_ROM_DEG["elbow"][0], le=ANATOMICAL_ROM_DEG["elbow"][1])


class PassiveTissue(_Frozen):
    """Passive joint moment of a relaxed limb (shared by every condition)."""

    stiffness_nm_per_rad: Stiffness = Stiffness(shoulder=0.5, elbow=0.3)
    damping_nms_per_rad: Damping = Damping(shoulder=0.2, elbow=0.1)
    rest_angle_deg: RestAngle = RestAngle(shoulder=0.0, elbow=10.0)
    end_range_torque_nm: Torque = Field(
        Torque(shoulder=0.5, elbow=0.5), description="Passive torque at the anatomical limit"
    )
    end_range_rate_per_rad: Rate = Field(
        Rate(shoulder=10.0, elbow=10.0),
        description="Exponential growth rate past the anatomical limit",
    )


class Relaxed(_Frozen):
    """A relaxed, passive limb."""

    kind: Literal["relaxed"] = "relaxed"
    passive: PassiveTissue = PassiveTissue()

    def summary(self) -> str:
        return "relaxed"


class Spastic(_Frozen):
    """Velocity-dependent resistance to stretch (spasticity)."""

    kind: Literal["spastic"] = "spastic"
    passive: PassiveTissue = PassiveTissue()
    severity: float = Field(1.0, ge=0.0, le=3.0)
    gain_nms_per_rad: Damping = Damping(shoulder=1.0, elbow=3.0)
    threshold_deg_s: Speed = Speed(shoulder=30.0, elbow=20.0)
    resists: Literal["extension", "flexion", "both"] = "extension"

    def summary(self) -> str:
        return f"spastic (severity {self.severity:g}, resists {self.resists})"


class Rigid(_Frozen):
    """Lead-pipe rigidity: resistance to motion independent of speed, higher tone."""

    kind: Literal["rigid"] = "rigid"
    passive: PassiveTissue = PassiveTissue(
        stiffness_nm_per_rad=Stiffness(shoulder=2.0, elbow=1.5),
        damping_nms_per_rad=Damping(shoulder=0.6, elbow=0.4),
    )
    severity: float = Field(1.0, ge=0.0, le=3.0)
    resistance_nm: Torque = Torque(shoulder=3.0, elbow=2.0)
    smoothing_deg_s: float = Field(3.0, gt=0.0, le=90.0)

    def summary(self) -> str:
        return f"rigid (severity {self.severity:g})"


class Resisting(_Frozen):
    """Voluntary resistance bursts against the motion at random (seeded) times."""

    kind: Literal["resisting"] = "resisting"
    passive: PassiveTissue = PassiveTissue()
    severity: float = Field(1.0, ge=0.0, le=3.0)
    peak_torque_nm: Torque = Torque(shoulder=6.0, elbow=4.0)
    mean_interval_s: float = Field(6.0, gt=0.1, le=600.0)
    duration_s: tuple[Annotated[float, Field(ge=0.05, le=60.0)],
                      Annotated[float, Field(ge=0.05, le=60.0)]] = Field(
        (0.5, 1.5), description="Burst length range [min, max], s")

    @field_validator("duration_s")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise refusal("unordered", f"must be [min, max] with min <= max, got {list(value)}",
                          low=value[0], high=value[1])
        return value

    def summary(self) -> str:
        return f"resisting (severity {self.severity:g}, every ~{self.mean_interval_s:g} s)"


Condition = Annotated[Relaxed | Spastic | Rigid | Resisting, Field(discriminator="kind")]
CONDITION_KINDS: tuple[str, ...] = ("relaxed", "spastic", "rigid", "resisting")


def condition_from_kind(kind: str, **fields) -> Relaxed | Spastic | Rigid | Resisting:
    """The default condition of one kind (``fields`` override its parameters)."""
    classes = {"relaxed": Relaxed, "spastic": Spastic, "rigid": Rigid, "resisting": Resisting}
    if kind not in classes:
        from rehab_app.errors import UnknownNameError

        raise UnknownNameError("condition.kind", kind, classes)
    return classes[kind](**fields)


# -- external torques ------------------------------------------------------------------------


class Pulse(_Frozen):
    """A rectangular torque pulse on the joints (a bump, a push, a fault injection)."""

    kind: Literal["pulse"] = "pulse"
    start_s: float = Field(ge=0.0, le=86_400.0)
    duration_s: float = Field(gt=0.0, le=86_400.0)
    torque_nm: tuple[TorqueNm, TorqueNm] = Field(description="Per joint, shoulder then elbow")


class Constant(_Frozen):
    """A constant torque from ``start_s`` on (e.g. an unmodelled load in the hand)."""

    kind: Literal["constant"] = "constant"
    start_s: float = Field(0.0, ge=0.0, le=86_400.0)
    torque_nm: tuple[TorqueNm, TorqueNm]


ExternalTorque = Annotated[Pulse | Constant, Field(discriminator="kind")]
