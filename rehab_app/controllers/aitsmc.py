"""Adaptive integral terminal sliding-mode control (AITSMC), paper section 3.3: its gains
and adaptation laws (the maths is in :mod:`rehab_app.engine.kernels.controllers`).

Control, eqs. (34)–(35) with the boundary layer of section 4:
``u = M̂ q̈_r + Ĉ q̇_r + Ĥ + (θ̂ᵀφ)·s/(‖s‖ + ε)``. Adaptation, eq. (36):
``dM̂/dt = Γ_M s q̈_rᵀ`` (E3; printed with ``q̇_r``), ``dĈ/dt = Γ_C s q̇_rᵀ``,
``dĤ/dt = Γ_H s``, ``dθ̂/dt = Γ_θ φ ‖s‖`` with a 6×6 ``Γ_θ`` (E2).

Three adaptation laws are available (``adaptation``):

``"paper"`` (the default of ``aitsmc-paper``)
    Eq. (36) with erratum E3 corrected: the ``M̂`` law uses ``q̈_r``, which is what the
    Lyapunov proof (eqs. 39–40) needs to cancel ``sᵀM̃q̈_r``.
``"paper-literal"``
    Eq. (36) exactly as printed (``dM̂/dt = Γ_M s q̇_rᵀ``), to show the difference.
``"robust"`` (the only law of the ``aitsmc`` controller)
    Our design, for a sampled loop. With a boundary layer ``s`` never reaches zero, so the
    paper's laws integrate forever (gain drift), and inside the layer the switching term
    is a velocity feedback of gain ``k = θ̂ᵀφ/ε`` that a loop sampled at ``dt`` can only
    sustain while ``k·dt/λ_min(M) < 2``. The robust law therefore

    1. drives every adaptation law with the dead-zoned ``s_Δ = s·max(0, 1 − δ/‖s‖)``
       (Slotine & Li, *Applied Nonlinear Control*, §8.8), so adaptation stops once
       ``‖s‖ ≤ δ``;
    2. sizes the boundary layer from the sampling limit: ``ε_k = max(ε, θ̂ᵀφ·dt/(κ·m_min))``
       where ``m_min`` is the smallest reflected motor inertia (a datasheet value that
       lower-bounds ``λ_min(M)``, since ``M = M_arm + diag(armature)``) and ``κ = 0.5``
       keeps the loop gain four times below the limit;
    3. projects the estimates onto a bounded set: ``θ̂ ∈ [0, θ_max]``, and ``M̂``, ``Ĉ``,
       ``Ĥ`` scaled back onto a Frobenius-norm ball (standard parameter projection).

Erratum E1: the paper prints ``p = 7, q = 9``; the defaults here are ``p = 9, q = 7``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from rehab_app.controllers.base import JointGain, PositiveGain
from rehab_app.controllers.itsm import SurfaceGains

Adaptation = Literal["robust", "paper", "paper-literal"]


class AitsmcGains(SurfaceGains):
    """Gains of the AITSMC, with the values of the paper's section 4 as defaults."""

    gamma_M: JointGain = 10.0
    gamma_C: JointGain = 10.0
    gamma_H: JointGain = 10.0
    gamma_theta: PositiveGain | tuple[PositiveGain, ...] = Field(
        10.0, description="Diagonal of the 6×6 Γ_θ (erratum E2), one value or six"
    )
    adaptation: Adaptation = "robust"
    dead_zone: PositiveGain = Field(
        0.1, le=100.0, description="Robust law: width δ of the adaptation dead zone on ‖s‖"
    )
    theta_max: PositiveGain = Field(
        50.0, description="Robust law: upper bound of each θ̂ entry (projection)"
    )
    estimate_max: PositiveGain = Field(
        100.0, description="Robust law: bound of ‖M̂‖, ‖Ĉ‖, ‖Ĥ‖ (projection)"
    )

    @field_validator("gamma_theta")
    @classmethod
    def _six(cls, value):
        if isinstance(value, tuple) and len(value) != 6:
            raise ValueError(f"must be one value or six (φ has 6 entries), got {len(value)}")
        return value


class PaperAitsmcGains(AitsmcGains):
    """The AITSMC with the paper's own adaptation law, whatever else is configured."""

    adaptation: Literal["paper", "paper-literal"] = "paper"
