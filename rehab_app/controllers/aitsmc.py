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
    Our design, for a sampled loop with real sensors. With a boundary layer ``s`` never
    reaches zero, so the paper's laws integrate forever (gain drift), and inside the
    layer the switching term is a velocity feedback of gain ``k = θ̂ᵀφ/ε`` that a loop
    sampled at ``dt`` can only sustain while ``k·dt/λ_min(M) < 2``. The robust law

    1. sizes the boundary layer from the sampling limit:
       ``ε_k = max(ε, θ̂ᵀφ·dt/(κ·m_min))``, where ``m_min`` is the smallest reflected
       motor inertia (a datasheet value that lower-bounds ``λ_min(M)``, since
       ``M = M_arm + diag(armature)``). Inside the layer the switching term is the
       linear feedback ``κ·m_min/dt·s``: κ (``sampling_margin``) sets the precision.
       The default κ = 1.8 keeps the loop gain 10 % below the limit for any arm;
    2. adapts ``θ̂`` only while ``‖s‖`` is outside that layer — there the switching
       term is saturated at ``θ̂ᵀφ``, the bound it has to raise — on
       ``‖s‖ − max(δ, ε_k)``, and clips ``θ̂`` to ``[0, θ_max]``. Inside the layer
       ``θ̂`` is constant, so it cannot creep on noise or on the residual error
       (Slotine & Li, *Applied Nonlinear Control*, §8.8: no adaptation inside the
       boundary layer);
    3. drives ``M̂, Ĉ, Ĥ`` with the dead-zoned ``s_Δ = s·max(0, 1 − δ/‖s‖)`` — ``δ``
       (``dead_zone``) a few times the noise of ``s``, so that they keep learning the
       feedforward from real errors but not from sensor noise — and projects them onto
       Frobenius-norm balls of radius ``estimate_max`` (standard parameter projection:
       bounded whatever the noise).

    ``ε`` is then only the smallest layer (default 0.01: the layer is sized from the
    sampling limit as soon as ``θ̂ᵀφ`` exceeds ``ε·κ·m_min/dt`` ≈ 3.6 N·m).

Erratum E1: the paper prints ``p = 7, q = 9``; the defaults here are ``p = 9, q = 7``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from rehab_app.controllers.base import JointGain, PositiveGain
from rehab_app.controllers.itsm import SurfaceGains

Adaptation = Literal["robust", "paper", "paper-literal"]


class AitsmcGains(SurfaceGains):
    """Gains of the AITSMC: the paper's section 4 values (p, q, α, β, Γ) and the robust
    law's own (ε, κ, δ and the projection bounds), measured in the README's precision
    table."""

    gamma_M: JointGain = 10.0
    gamma_C: JointGain = 10.0
    gamma_H: JointGain = 10.0
    gamma_theta: PositiveGain | tuple[PositiveGain, ...] = Field(
        10.0, description="Diagonal of the 6×6 Γ_θ (erratum E2), one value or six"
    )
    adaptation: Adaptation = "robust"
    alpha: JointGain = 10.0
    beta: JointGain = 25.0
    epsilon: float = Field(
        0.01, gt=0.0, le=100.0,
        description="Boundary-layer width ε (robust law: the smallest layer; it widens "
        "with the switching gain)",
    )
    sampling_margin: float = Field(
        1.5, gt=0.0, le=2.0,
        description="Robust law: κ, the sampled loop gain θ̂ᵀφ·dt/(ε·m_min) is kept at most κ "
        "(the loop is unstable near 2)",
    )
    dead_zone: float = Field(
        0.01, gt=0.0, le=100.0,
        description="Robust law: width δ of the adaptation dead zone on ‖s‖, rad/s",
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
    alpha: JointGain = 3.0
    beta: JointGain = 1.0
    epsilon: float = Field(0.1, gt=0.0, le=100.0, description="Boundary-layer width ε")
