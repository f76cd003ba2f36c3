"""Options of the simulated plant (part of a session file): step, sensors, external torques.

The plant itself — the batched Pinocchio arms, RK4, friction, end stops, the sensor
model — is :mod:`rehab_app.engine.plant` and its kernels.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rehab_app.engine.kernels.human import MAX_EXTERNAL
from rehab_app.human import ExternalTorque


class Encoder(BaseModel):
    """Joint sensor imperfections (all zero: ideal sensors).

    The measured angle is quantized to ``resolution_deg`` and gets white noise of
    ``noise_std_deg``; the measured speed is its finite difference through a first-order
    low-pass at ``velocity_cutoff_hz``, as on a drive.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    resolution_deg: float = Field(0.0, ge=0.0, le=1.0, description="Quantization step")
    noise_std_deg: float = Field(0.0, ge=0.0, le=1.0, description="White noise on the angle")
    velocity_cutoff_hz: float = Field(
        50.0, ge=5.0, le=500.0, description="Low-pass on the differentiated angle"
    )

    @property
    def ideal(self) -> bool:
        return self.resolution_deg == 0.0 and self.noise_std_deg == 0.0


class PlantOptions(BaseModel):
    """Options of the simulated plant (part of a session file)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    dt_s: float = Field(0.001, ge=0.0002, le=0.005, description="Control and integration step")
    encoder: Encoder = Encoder()
    external: tuple[ExternalTorque, ...] = Field((), max_length=MAX_EXTERNAL)
