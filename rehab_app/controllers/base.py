"""What every controller's configuration shares: immutable, validated gains.

The laws themselves are compiled kernels (:mod:`rehab_app.engine.kernels.controllers`);
these pydantic models are their public configuration (session files, the dashboard).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

PositiveGain = Annotated[float, Field(gt=0.0, le=1e6)]
NonNegativeGain = Annotated[float, Field(ge=0.0, le=1e6)]
JointGain = PositiveGain | tuple[PositiveGain, PositiveGain]
"""One gain for both joints, or ``[shoulder, elbow]``."""


class Gains(BaseModel):
    """Base of every controller's gains: immutable, no unknown fields, no NaN/inf."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)
