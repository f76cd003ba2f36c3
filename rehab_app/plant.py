"""Options of the simulated plant (part of a session file): step, sensors, external torques.

The plant itself — the batched Pinocchio arms, RK4, friction, end stops, the sensor
model — is :mod:`rehab_app.engine.plant` and its kernels.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from rehab_app.engine.kernels.delay import MAX_DELAY_STEPS
from rehab_app.engine.kernels.human import MAX_EXTERNAL
from rehab_app.human import ExternalTorque

VelocityEstimator = Literal["kalman", "levant", "low-pass"]

MIN_RESOLUTION_DEG = 1e-6
"""The finest encoder step accepted, degrees (0 means no quantization)."""
MAX_RESOLUTION_DEG = 1.0
"""The coarsest, degrees."""


class Encoder(BaseModel):
    """Joint sensor imperfections (all zero: ideal sensors) and the velocity estimator.

    The measured angle is quantized to ``resolution_deg`` and gets white noise of
    ``noise_std_deg``. The measured speed is estimated from that angle by
    ``velocity_estimator`` (:mod:`rehab_app.engine.kernels.plant`):

    ``"kalman"`` (the default)
        A steady-state Kalman filter on a constant-acceleration model of each joint;
        its measurement variance is the encoder's own (``resolution²/12 + noise²``),
        its process noise a white jerk of spectral density ``kalman_jerk_density``.
    ``"levant"``
        Levant's robust exact differentiator of order 2, for a signal whose third
        derivative is bounded by ``levant_lipschitz_rad_s3``.
    ``"low-pass"``
        The angle's finite difference through a first-order low-pass at
        ``velocity_cutoff_hz``, as on a drive.

    With ideal sensors the true speed is used and the estimator plays no part.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    resolution_deg: float = Field(
        0.0, ge=0.0, le=MAX_RESOLUTION_DEG,
        description=f"Quantization step: 0 (none) or {MIN_RESOLUTION_DEG:g} to "
        f"{MAX_RESOLUTION_DEG:g}")
    noise_std_deg: float = Field(0.0, ge=0.0, le=1.0, description="White noise on the angle")
    velocity_estimator: VelocityEstimator = Field(
        "kalman", description="How the speed is estimated from the measured angle"
    )
    velocity_cutoff_hz: float = Field(
        50.0, ge=5.0, le=500.0, description="Low-pass on the differentiated angle"
    )
    kalman_jerk_density: float = Field(
        10.0, ge=1e-3, le=1e6,
        description="Kalman filter: spectral density of the joints' jerk, rad²/s⁵",
    )
    levant_lipschitz_rad_s3: float = Field(
        1000.0, ge=1e-2, le=1e6,
        description="Levant's differentiator: bound of the joints' third derivative",
    )

    model_input: bool = Field(
        True, description="Kalman filter, Levant's differentiator: predict with the applied "
        "torque on the device's model of the arm"
    )

    @field_validator("resolution_deg")
    @classmethod
    def _check_resolution(cls, resolution: float) -> float:
        if 0.0 < resolution < MIN_RESOLUTION_DEG:
            raise ValueError(
                f"must be 0 (no quantization) or from {MIN_RESOLUTION_DEG:g} to "
                f"{MAX_RESOLUTION_DEG:g} degrees (an encoder's step; finer than that is no "
                "encoder)")
        return resolution

    @property
    def ideal(self) -> bool:
        return self.resolution_deg == 0.0 and self.noise_std_deg == 0.0

    @property
    def variance_rad2(self) -> float:
        """Variance of one reading's error: uniform quantization plus the noise."""
        step, noise = math.radians(self.resolution_deg), math.radians(self.noise_std_deg)
        return step * step / 12.0 + noise * noise


class PlantOptions(BaseModel):
    """Options of the simulated plant (part of a session file).

    ``sensor_delay_steps`` and ``actuator_delay_steps``: transport delay in whole steps
    from the sensors to the controller (and the supervisor) and from the controller to
    the drives (:mod:`rehab_app.engine.kernels.delay`). 0 by default, the ideal loop; a
    drive on EtherCAT or CANopen adds one cycle each way (ETG.1000.4; CiA 301).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    dt_s: float = Field(0.001, ge=0.0002, le=0.005, description="Control and integration step")
    encoder: Encoder = Encoder()
    external: tuple[ExternalTorque, ...] = Field((), max_length=MAX_EXTERNAL)
    sensor_delay_steps: int = Field(
        0, ge=0, le=MAX_DELAY_STEPS, description="Steps from the sensors to the controller")
    actuator_delay_steps: int = Field(
        0, ge=0, le=MAX_DELAY_STEPS, description="Steps from the controller to the drives")
