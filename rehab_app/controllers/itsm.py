"""The integral terminal sliding surface (paper section 3.1) and the non-adaptive ITSM
controller of Theorem 1 (section 3.2): their gains.

Sliding variable, eq. (10): ``s = ė + α∫sig(ė)^{q/p}dt + β∫sig(e)^{q/(2p−q)}dt + η`` with
``η = −ė(0)``; the control is ``u = M̄q̈_r + C̄q̇_r + H̄ + θᵀφ·s/(‖s‖ + ε)`` with a known bound
``θ`` (eq. 17) and the nominal model (``H̄ = Ḡ + F̄``), the practitioner's reading of the
paper's constant ``M̄, C̄, H̄``. The maths is in :mod:`rehab_app.engine.kernels.controllers`.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import field_validator, model_validator

from rehab_app.controllers.base import Gains, JointGain, NonNegativeGain, gain, per_joint
from rehab_app.validation import refusal

Alpha = Annotated[JointGain, gain("α", step=0.1,
                                  description="Weight of ∫sig(ė)^(q/p) in s, eq. (10)")]
Beta = Annotated[JointGain, gain("β", step=0.1,
                                 description="Weight of ∫sig(e)^(q/(2p−q)) in s, eq. (10)")]
Epsilon = Annotated[float, gain(
    "ε boundary layer", unit="rad/s", step=0.001, gt=0.0, le=100.0,
    description="Width of the boundary layer of the switching term s/(‖s‖ + ε)")]
"""Gains the AITSMC shares with the surface, with defaults of its own."""


class SurfaceGains(Gains):
    """Parameters of the sliding surface (eq. 10) and of the boundary layer.

    ``p`` and ``q`` are odd integers with ``0 < q < p`` (erratum E1: ``p = 9, q = 7``).
    """

    p: Annotated[int, gain(
        "p (odd, > q)", step=2, ge=1, le=999,
        description="Exponents q/p and q/(2p−q) of the sliding surface, eq. (10)")] = 9
    q: Annotated[int, gain("q (odd, < p)", step=2, ge=1, le=999)] = 7
    alpha: Alpha = 3.0
    beta: Beta = 1.0
    epsilon: Epsilon = 0.1

    @field_validator("p", "q")
    @classmethod
    def _odd(cls, value: int) -> int:
        if value % 2 == 0:
            raise refusal(
                "odd_integer", f"must be an odd integer (got {value}): sig(x)^(q/p) is the "
                "real x^(q/p) only for odd p and q", value=value)
        return value

    @model_validator(mode="after")
    def _p_greater_than_q(self):
        if not self.p > self.q:
            raise refusal(
                "p_not_above_q", f"p must be greater than q (got p={self.p}, q={self.q}): the "
                "exponents q/p and q/(2p−q) must lie in (0, 1) for finite-time convergence; "
                "the paper's 'p = 7, q = 9' is a known erratum, use p = 9, q = 7",
                p=self.p, q=self.q, erratum="p = 7, q = 9", use="p = 9, q = 7")
        return self

    def write_record(self, rec: np.void, dt_s: float) -> None:
        """The surface's exponents and weights, and the boundary layer."""
        rec["a_de"] = self.q / self.p
        rec["a_e"] = self.q / (2 * self.p - self.q)
        rec["alpha"] = per_joint(self.alpha)
        rec["beta"] = per_joint(self.beta)
        rec["epsilon"] = self.epsilon


class ItsmGains(SurfaceGains):
    """Theorem 1 with a known bound ``θ`` (eq. 17) and a nominal model."""

    theta: Annotated[tuple[NonNegativeGain, ...], gain(
        "θ (six values)",
        description="The known bound θ of eq. (19): six values separated by ';'",
    )] = (3.0, 1.0, 0.5, 1.0, 0.5, 0.5)

    @field_validator("theta")
    @classmethod
    def _six(cls, value):
        if len(value) != 6:
            raise refusal("entries", f"must have six entries (φ has 6), got {len(value)}",
                          want="six", n=len(value))
        return value

    def write_record(self, rec: np.void, dt_s: float) -> None:
        super().write_record(rec, dt_s)
        rec["theta"] = np.asarray(self.theta, dtype=float)
