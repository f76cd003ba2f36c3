"""The integral terminal sliding surface (paper section 3.1) and the non-adaptive ITSM
controller of Theorem 1 (section 3.2): their gains.

Sliding variable, eq. (10): ``s = ė + α∫sig(ė)^{q/p}dt + β∫sig(e)^{q/(2p−q)}dt + η`` with
``η = −ė(0)``; the control is ``u = M̄q̈_r + C̄q̇_r + H̄ + θᵀφ·s/(‖s‖ + ε)`` with a known bound
``θ`` (eq. 17) and the nominal model (``H̄ = Ḡ + F̄``), the practitioner's reading of the
paper's constant ``M̄, C̄, H̄``. The maths is in :mod:`rehab_app.engine.kernels.controllers`.
"""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from rehab_app.controllers.base import Gains, JointGain, NonNegativeGain


class SurfaceGains(Gains):
    """Parameters of the sliding surface (eq. 10) and of the boundary layer."""

    p: int = Field(9, ge=1, le=999, description="Odd integer, p > q (erratum E1: p = 9)")
    q: int = Field(7, ge=1, le=999, description="Odd integer, 0 < q < p (erratum E1: q = 7)")
    alpha: JointGain = 3.0
    beta: JointGain = 1.0
    epsilon: float = Field(0.1, gt=0.0, le=100.0, description="Boundary-layer width ε")

    @field_validator("p", "q")
    @classmethod
    def _odd(cls, value: int) -> int:
        if value % 2 == 0:
            raise ValueError(
                f"must be an odd integer (got {value}): sig(x)^(q/p) is the real x^(q/p) "
                "only for odd p and q"
            )
        return value

    @model_validator(mode="after")
    def _p_greater_than_q(self):
        if not self.p > self.q:
            raise ValueError(
                f"p must be greater than q (got p={self.p}, q={self.q}): the exponents "
                "q/p and q/(2p−q) must lie in (0, 1) for finite-time convergence; the "
                "paper's 'p = 7, q = 9' is a known erratum, use p = 9, q = 7"
            )
        return self


class ItsmGains(SurfaceGains):
    """Theorem 1 with a known bound ``θ`` (eq. 17) and a nominal model."""

    theta: tuple[NonNegativeGain, ...] = Field(
        (3.0, 1.0, 0.5, 1.0, 0.5, 0.5), description="The six entries of θ, eq. (19)"
    )

    @field_validator("theta")
    @classmethod
    def _six(cls, value):
        if len(value) != 6:
            raise ValueError(f"must have six entries (φ has 6), got {len(value)}")
        return value
